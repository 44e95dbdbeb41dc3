"""Running one cell: train (learned agents) then evaluate the greedy policy on unseen episodes.

``execute_cell`` is what a worker process or Ray task runs: it wraps any ``run_cell(cell, work_dir) ->
CellRun`` callable (the real :func:`train_and_evaluate`, or a fake in tests), so that a failing cell comes
back as a :class:`~skylane.experiments.store.CellOutcome` with its traceback instead of killing the sweep.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from skylane.experiments.grid import Cell
from skylane.experiments.store import CellOutcome, read_rows

__all__ = ["CellRun", "RunCell", "execute_cell", "single_thread", "train_and_evaluate"]

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


class CellRun(NamedTuple):
    """The data of one finished cell: per-episode training rows, per-episode evaluation rows, a summary."""

    train_rows: list[dict[str, Any]]
    eval_rows: list[dict[str, Any]]
    summary: dict[str, Any]


RunCell = Callable[[Cell, Path], CellRun]


def single_thread() -> None:
    """One thread per worker: cells run in parallel, so intra-op threads would only fight over the cores."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency; a fake runner does not need it
        return
    torch.set_num_threads(1)
    if torch.get_num_interop_threads() != 1:
        with contextlib.suppress(RuntimeError):  # fixed for good once torch ran something in this process
            torch.set_num_interop_threads(1)


def execute_cell(cell: Cell, work_dir: str, run_cell: RunCell) -> CellOutcome:
    """Run ``run_cell`` for ``cell``; any exception becomes a failed outcome carrying the traceback."""
    start = time.perf_counter()
    host = f"{socket.gethostname()}:{os.getpid()}"
    try:
        Path(work_dir).mkdir(parents=True, exist_ok=True)
        train_rows, eval_rows, summary = run_cell(cell, Path(work_dir))
    except Exception:
        return CellOutcome(
            cell.key, False, time.perf_counter() - start, error=traceback.format_exc(), host=host
        )
    return CellOutcome(
        cell.key,
        True,
        time.perf_counter() - start,
        list(train_rows),
        list(eval_rows),
        dict(summary),
        host=host,
    )


def train_and_evaluate(cell: Cell, work_dir: Path) -> CellRun:
    """The real cell: ``skylane.agents.train`` (resumed from its checkpoint if the cell was interrupted), then
    ``skylane.agents.evaluate`` of the greedy policy; a baseline (SDB, ...) is only evaluated."""
    from skylane import agents
    from skylane.baselines import make_policy

    config = cell.config()
    train_rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {}
    if cell.learned:
        # the tidy tables carry every per-episode metric, so the TensorBoard logs would only cost time and
        # disk
        result = agents.train(config, cell.episodes, work_dir, resume=True, progress=False, tensorboard=False)
        train_rows = read_rows(Path(result.metrics_csv))
        policy = agents.load_policy(result.checkpoint)
        summary["train_wall_s"] = float(result.wall_s)
    else:
        policy = make_policy(cell.algo, config, seed=cell.eval_seed)
    evaluation = agents.evaluate(config, policy, cell.eval_episodes, seed=cell.eval_seed)
    summary.update(evaluation.summary)
    return CellRun(train_rows, list(evaluation.rows), summary)
