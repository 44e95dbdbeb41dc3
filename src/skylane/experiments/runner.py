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
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

from skylane.experiments.grid import Cell
from skylane.experiments.store import CellOutcome, read_rows

__all__ = [
    "POLICY_FILE",
    "CellRun",
    "ReevaluationError",
    "RunCell",
    "execute_cell",
    "reevaluate_cell",
    "single_thread",
    "train_and_evaluate",
]

POLICY_FILE = (
    "policy.pt"  # a learned cell's greedy policy (skylane.agents.save_policy), kept beside result.json
)

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


class CellRun(NamedTuple):
    """The data of one finished cell: per-episode training rows, per-episode evaluation rows, a summary, and
    files to keep beside them (name -> bytes: a learned cell's greedy policy, ``policy.pt``)."""

    train_rows: list[dict[str, Any]]
    eval_rows: list[dict[str, Any]]
    summary: dict[str, Any]
    files: Mapping[str, bytes] = MappingProxyType({})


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
        train_rows, eval_rows, summary, files = run_cell(cell, Path(work_dir))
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
        files=dict(files),
    )


def train_and_evaluate(cell: Cell, work_dir: Path) -> CellRun:
    """The real cell: ``skylane.agents.train`` (resumed from its checkpoint if the cell was interrupted), then
    ``skylane.agents.evaluate`` of the greedy policy, whose weights the cell keeps (``policy.pt``); a baseline
    (SDB, ...) is only evaluated."""
    from skylane import agents
    from skylane.baselines import make_policy

    config = cell.config()
    train_rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {}
    files: dict[str, bytes] = {}
    if cell.learned:
        # the tidy tables carry every per-episode metric, so the TensorBoard logs would only cost time and
        # disk
        try:
            result = agents.train(
                config, cell.episodes, work_dir, resume=True, progress=False, tensorboard=False
            )
        except agents.CheckpointError as err:
            # a damaged checkpoint would fail every retry the same way: keep it aside for inspection and train the
            # cell afresh (its history is in the moved files too)
            aside = _move_aside(work_dir)
            summary["restarted"] = f"{err}; moved to {aside}"
            result = agents.train(
                config, cell.episodes, work_dir, resume=True, progress=False, tensorboard=False
            )
        train_rows = read_rows(Path(result.metrics_csv))
        policy = agents.load_policy(result.checkpoint)
        summary["train_wall_s"] = float(result.wall_s)
        files[POLICY_FILE] = agents.save_policy(policy, work_dir / POLICY_FILE).read_bytes()
    else:
        policy = make_policy(cell.algo, config, seed=cell.eval_seed)
    evaluation = agents.evaluate(config, policy, cell.eval_episodes, seed=cell.eval_seed)
    summary.update(evaluation.summary)
    return CellRun(train_rows, list(evaluation.rows), summary, files)


class ReevaluationError(RuntimeError):
    """A re-evaluation did not reproduce the cell's recorded metrics: the simulator changed since the cell ran."""


# the same CPU gives the same bits; another CPU's float rounding moves a metric by ~1e-15 (measured: at most 1.8e-15
# between the Intel host of the committed full run and an AMD one); 1e-9 flags any real change of the simulator
REEVALUATION_TOLERANCE = 1e-9


def reevaluate_cell(cell: Cell, cell_dir: Path) -> tuple[list[dict[str, Any]], float] | None:
    """Evaluate a finished cell again, with what the current evaluation records (skylane.oracle's bounds); None if
    it cannot be (a learned cell without its ``policy.pt``, which cells finished before skylane kept it lack).

    The recorded metrics must come out again (to ``REEVALUATION_TOLERANCE``, absolute and relative): the episodes are
    the cell's own, so a difference means the simulator changed, and ReevaluationError names the metric. Returns the
    new rows and the largest difference seen.
    """
    from skylane import agents
    from skylane.baselines import make_policy
    from skylane.experiments.store import read_rows

    config = cell.config()
    if cell.learned:
        if not (cell_dir / POLICY_FILE).is_file():
            return None
        policy = agents.load_policy(cell_dir / POLICY_FILE)
    else:
        policy = make_policy(cell.algo, config, seed=cell.eval_seed)
    rows = agents.evaluate(config, policy, cell.eval_episodes, seed=cell.eval_seed).rows
    old = next((read_rows(p) for p in (cell_dir / "eval.csv.gz", cell_dir / "eval.csv") if p.is_file()), [])
    if len(old) != len(rows):
        raise ReevaluationError(
            f"cell {cell.label}: {len(old)} recorded evaluation episodes, {len(rows)} now"
        )
    worst = 0.0
    for i, (was, now) in enumerate(zip(old, rows, strict=True)):
        for key, value in now.items():
            before = was.get(key)
            if key in ("episode", "seed") or not isinstance(before, (int, float)) or isinstance(before, bool):
                continue
            if before != before and value != value:  # both NaN (a never-connected episode's mean SIR)
                continue
            diff = abs(float(value) - float(before))
            if diff > REEVALUATION_TOLERANCE * max(1.0, abs(float(before))):
                raise ReevaluationError(
                    f"cell {cell.label}, evaluation episode {i}: {key} was {before!r}, is {value!r} now: the "
                    "simulator changed since the cell ran, so its results cannot be extended; re-run it instead"
                )
            worst = max(worst, diff)
    return rows, worst


def _move_aside(work_dir: Path) -> Path:
    """Move a cell's learner files (checkpoint, metrics) into ``work_dir/damaged-<UTC time>/``; returns that folder."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    aside = work_dir / f"damaged-{stamp}"
    aside.mkdir(parents=True, exist_ok=True)
    for name in ("checkpoint.pt", "metrics.csv"):
        if (work_dir / name).exists():
            os.replace(work_dir / name, aside / name)
    return aside
