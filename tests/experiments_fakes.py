"""Fake cell runners for the experiment tests: docs/MODEL.md section 8 metrics with known trends, no learning.

Module-level functions, so that spawned worker processes and Ray tasks can import them by name (the tests
folder is on the driver's sys.path, which spawned children inherit).
"""

from __future__ import annotations

import os
import time
import zlib
from pathlib import Path

import numpy as np

from skylane.experiments.grid import Cell
from skylane.experiments.runner import CellRun

# evaluation levels: the learned agents beat DDQN and SDB, as the paper claims
LEVEL = {"bddqn": 1.0, "bdqn": 0.95, "ddqn": 0.7, "sdb": 0.8, "a3": 0.9, "a3@vmax": 0.85, "random": 0.2}
ORACLE = 9.0  # the comm optimum of every fake episode
FAIL_FLAG = "FAIL_DDQN"  # a file of this name in the results folder makes every ddqn cell raise


def _rng(cell: Cell) -> np.random.Generator:
    return np.random.default_rng(
        [cell.seed, zlib.crc32(cell.algo.encode()), cell.n_bs, int(cell.target_speed)]
    )


def _row(level: float, progress: float, rng: np.random.Generator, cell: Cell) -> dict[str, float]:
    speed_penalty = 0.1 * (cell.target_speed - 10.0) / 10.0  # transport falls with the target speed
    return {
        "transport_return": 10.0 * level * progress * (1.0 - speed_penalty) + rng.normal(0, 0.1),
        "comm_return": 8.0 * level * progress + rng.normal(0, 0.1),
        "ho_rate": max(0.0, 0.05 * (1.0 - progress) + 0.005 / level + rng.normal(0, 0.0002)),
        "handovers": 1,
        "collisions": 0,
        "length": 40,
    }


def fake_run(cell: Cell, work_dir: Path) -> CellRun:
    """Training curves rising to the algorithm's level; evaluation at that level, small noise per seed."""
    rng = _rng(cell)
    level = LEVEL.get(cell.algo, 0.5)
    train = [_row(level, 1.0 - np.exp(-(t + 1) / 5.0), rng, cell) for t in range(cell.episodes)]
    seed_offset = rng.normal(0, 0.01)
    evals = [_row(level + seed_offset, 1.0, rng, cell) for _ in range(cell.eval_episodes)]
    if (
        not cell.learned
    ):  # the bounds, for the rules only: learned cells as evaluated before the bounds existed
        for row in evals:
            row |= {
                "comm_oracle": ORACLE,
                "comm_optimality": row["comm_return"] / ORACLE,
                "min_ho_rate": 0.004,
            }
    (work_dir / "ran").write_text("1")
    return CellRun(train, evals, {"transport_return": float(np.mean([r["transport_return"] for r in evals]))})


def flaky_run(cell: Cell, work_dir: Path) -> CellRun:
    """``fake_run``, except that ddqn cells raise while the flag file exists in the results folder."""
    root = work_dir.parents[2]  # root/cells/<cell>/work
    if cell.algo == "ddqn" and (root / FAIL_FLAG).exists():
        raise RuntimeError("ddqn exploded on purpose")
    return fake_run(cell, work_dir)


def real_or_fail(cell: Cell, work_dir: Path) -> CellRun:
    """The real train-then-evaluate cell, except that ddqn cells raise (a failure inside a worker process)."""
    from skylane.experiments.runner import train_and_evaluate

    if cell.algo == "ddqn":
        raise RuntimeError("ddqn exploded on purpose")
    return train_and_evaluate(cell, work_dir)


def slow_run(cell: Cell, work_dir: Path) -> CellRun:
    """``fake_run`` after a second of sleep; writes its process id to ``work_dir/pid`` first."""
    (work_dir / "pid").write_text(str(os.getpid()))
    time.sleep(1.0)
    return fake_run(cell, work_dir)


def sleepy_run(cell: Cell, work_dir: Path) -> CellRun:
    """Writes its worker's pid to ``work_dir/pid`` and sleeps for a minute (a cell in flight)."""
    (work_dir / "pid").write_text(str(os.getpid()))
    time.sleep(60)
    return fake_run(cell, work_dir)


def slow_fake_run(cell: Cell, work_dir: Path) -> CellRun:
    """``fake_run`` after 0.2-0.5 s, noting its worker's pid in ``work_dir/pids`` (the fault-injection test kills
    sweeps part-way and then looks for orphans)."""
    with open(work_dir / "pids", "a") as fh:
        fh.write(f"{os.getpid()}\n")
    time.sleep(0.2 + 0.3 * (zlib.crc32(cell.key.encode()) % 100) / 100)
    return fake_run(cell, work_dir)
