"""Benchmark of skylane's learners: gradient steps per second (batch 32, the paper's network, one thread) for
BDDQN, BDQN and DDQN (the hand-written gradient and the autograd reference), and optionally the wall time of a default training run.

Run ``python benchmarks/bench_learner.py`` (``--quick`` for a smoke run; ``--train N`` also trains BDDQN for N
episodes of the default scenario on one thread and prints the wall time; the issue's target is 2 000 episodes
in under 5 minutes). ``skylane bench`` reports the BDDQN figure as ``learner_updates_per_s``.
"""

from __future__ import annotations

import os
import sys
import tempfile

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: single-threaded figures
os.environ.setdefault("OMP_NUM_THREADS", "1")

from skylane.bench.learner import measure_learner


def run(quick: bool = False) -> dict[str, float]:
    """Updates per second and the share of the GEMM peak of each learner, the hand-written gradient (skylane's
    default) and the autograd reference side by side."""
    updates = 100 if quick else 3000
    out = {}
    for algo in ("bddqn", "bdqn", "ddqn"):
        figures = measure_learner(algo, updates=updates)
        for key in ("learner_updates_per_s", "learner_gemm_fraction"):
            out[f"{key}[{algo}]"] = figures[key]
            out[f"{key}_autograd[{algo}]"] = figures[f"{key}_autograd"]
    return out


def train_wall_time(episodes: int) -> dict[str, float]:
    """Wall time of ``skylane.agents.train`` on the default scenario (BDDQN, one env copy)."""
    from skylane.agents import train
    from skylane.config import SkylaneConfig

    with tempfile.TemporaryDirectory() as out:
        result = train(SkylaneConfig(), episodes, out, progress=False, tensorboard=True)
    return {
        f"train_wall_s[{episodes} episodes]": result.wall_s,
        "train_env_steps_per_s": result.steps_per_s,
        "train_updates": float(result.updates),
    }


if __name__ == "__main__":
    results = run(quick="--quick" in sys.argv)
    if "--train" in sys.argv:
        results.update(train_wall_time(int(sys.argv[sys.argv.index("--train") + 1])))
    for key, value in results.items():
        print(f"{key:>42s}: {value:,.3f}")
