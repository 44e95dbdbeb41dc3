"""Benchmark of the population trainer (skylane.agents.population) against the same cells trained one by one.

    python benchmarks/bench_population.py [--members N] [--episodes E] [--repeats R]

One thread, the default scenario and network (BDDQN), N members with seeds 0..N-1 and BS counts cycling through
5 / 15 / 25 (a reproduction's shape). Measured in one process, alternated R times: the N cells trained one after
the other (what one sweep worker does), the population member by member (the CPU default, bit-identical to the
cells alone: checked here on the metrics), and the stacked population (the GPU path, run on the CPU). On a CPU the
population's job is not to be slower than the cells alone; the stacked path's is to batch on a GPU. Prints one
JSON object: wall seconds (best of R) and member-episodes per second of each.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: single-threaded figures
os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch

from skylane.agents import train
from skylane.agents.checkpoint import load_checkpoint
from skylane.agents.population import train_population
from skylane.config import SkylaneConfig, with_overrides


def _members(n: int) -> list[SkylaneConfig]:
    return [
        with_overrides(SkylaneConfig(), {"seed": i, "bs.n_bs": (5, 15, 25)[i % 3], "agent.device": "cpu"})
        for i in range(n)
    ]


def _warm_up(configs: list[SkylaneConfig]) -> None:
    """Every path once, briefly (numba's cached kernels load, torch's first calls), before anything is timed."""
    quick = [with_overrides(c, {"agent.dqn.learning_starts": 32}) for c in configs[:2]]
    with tempfile.TemporaryDirectory() as tmp:
        train(quick[0], 1, Path(tmp) / "alone", progress=False, tensorboard=False)
        for stacked in (False, True):
            dirs = [Path(tmp) / f"{stacked}{i}" for i in range(len(quick))]
            train_population(quick, 1, dirs, progress=False, tensorboard=False, stacked=stacked)


def _same_run(a: Path, b: Path) -> bool:
    """metrics.csv byte-identical and the final online weights equal."""
    if not filecmp.cmp(a / "metrics.csv", b / "metrics.csv", shallow=False):
        return False
    one, two = (load_checkpoint(d / "checkpoint.pt")["learner"]["online"] for d in (a, b))
    return all(torch.equal(one[k], two[k]) for k in one)


def run(members: int = 4, episodes: int = 20, repeats: int = 2) -> dict[str, float]:
    configs = _members(members)
    _warm_up(configs)
    best = {"alone": float("inf"), "population": float("inf"), "stacked": float("inf")}
    identical = {"population": True, "stacked": True}  # the same episodes and weights as the cells alone
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp)
            start = time.perf_counter()
            for i, config in enumerate(configs):
                train(config, episodes, root / f"alone{i}", progress=False, tensorboard=False)
            best["alone"] = min(best["alone"], time.perf_counter() - start)
            for name, stacked in (("population", False), ("stacked", True)):
                dirs = [root / f"{name}{i}" for i in range(members)]
                start = time.perf_counter()
                train_population(configs, episodes, dirs, progress=False, tensorboard=False, stacked=stacked)
                best[name] = min(best[name], time.perf_counter() - start)
            for name in ("population", "stacked"):
                identical[name] &= all(
                    _same_run(root / f"alone{i}", root / f"{name}{i}") for i in range(members)
                )
    out: dict[str, float] = {"members": members, "episodes": episodes}
    out.update({f"{name}_bit_identical": same for name, same in identical.items()})
    for name, wall in best.items():
        out[f"{name}_wall_s"] = wall
        out[f"{name}_member_episodes_per_s"] = members * episodes / wall
    out["population_vs_alone"] = best["alone"] / best["population"]
    out["stacked_vs_alone"] = best["alone"] / best["stacked"]
    return out


if __name__ == "__main__":
    torch.set_num_threads(1)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(json.dumps(run(args.members, args.episodes, args.repeats), indent=1))
