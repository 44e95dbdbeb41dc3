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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

from skylane.experiments.grid import Cell
from skylane.experiments.store import LEGACY_POLICY_FILE, POLICY_FILE, CellOutcome, read_rows
from skylane.folders import mark

__all__ = [
    "LEGACY_POLICY_FILE",
    "POLICY_FILE",
    "CellRun",
    "Job",
    "PopulationJob",
    "ReevaluationError",
    "RunCell",
    "RunPopulation",
    "execute_cell",
    "execute_job",
    "job_cells",
    "policy_file",
    "reevaluate_cell",
    "single_thread",
    "train_and_evaluate",
    "train_and_evaluate_population",
]

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


class CellRun(NamedTuple):
    """The data of one finished cell: per-episode training rows, per-episode evaluation rows, a summary, and
    files to keep beside them (name -> bytes: a learned cell's greedy policy, ``POLICY_FILE``)."""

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
    try:
        mark(work_dir, "cell's learner files")  # skylane's: inside a cell's folder
        train_rows, eval_rows, summary, files = run_cell(cell, Path(work_dir))
    except Exception:
        error = traceback.format_exc() + _disk_note(Path(work_dir))
        return CellOutcome(cell.key, False, time.perf_counter() - start, error=error, host=_host())
    return _finished(cell, CellRun(train_rows, eval_rows, summary, files), time.perf_counter() - start)


DISK_FULL_BYTES = 1 << 20


def _disk_note(folder: Path) -> str:
    """A line saying the disk is full where it is (torch reports a failed write as "unexpected pos", not ENOSPC)."""
    import shutil

    try:
        free = shutil.disk_usage(folder if folder.exists() else folder.parent).free
    except OSError:
        return ""
    if free >= DISK_FULL_BYTES:
        return ""
    return f"OSError: [Errno 28] No space left on device: {free} bytes free under {folder} (ENOSPC)\n"


def _host() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _finished(cell: Cell, run: CellRun, wall: float) -> CellOutcome:
    """The outcome of a cell that ran to the end."""
    return CellOutcome(
        cell.key, True, wall, list(run.train_rows), list(run.eval_rows), dict(run.summary), host=_host(),
        files=dict(run.files),
    )  # fmt: skip


def train_and_evaluate(cell: Cell, work_dir: Path) -> CellRun:
    """The real cell: ``skylane.agents.train`` (resumed from its checkpoint if the cell was interrupted), then
    ``skylane.agents.evaluate`` of the greedy policy, whose weights the cell keeps (``POLICY_FILE``); a baseline
    (SDB, ...) is only evaluated."""
    from skylane import agents
    from skylane.baselines import make_policy

    config = cell.config()
    if not cell.learned:
        policy = make_policy(cell.algo, config, seed=cell.eval_seed)
        evaluation = agents.evaluate(config, policy, cell.eval_episodes, seed=cell.eval_seed)
        return CellRun([], list(evaluation.rows), dict(evaluation.summary))
    summary: dict[str, Any] = {}
    # the tidy tables carry every per-episode metric, so the TensorBoard logs would only cost time and disk
    try:
        result = agents.train(config, cell.episodes, work_dir, resume=True, progress=False, tensorboard=False)
    except agents.CheckpointError as err:
        # a damaged checkpoint would fail every retry the same way: keep it aside for inspection and train the
        # cell afresh (its history is in the moved files too)
        aside = _move_aside(work_dir)
        summary["restarted"] = f"{err}; moved to {aside}"
        result = agents.train(config, cell.episodes, work_dir, resume=True, progress=False, tensorboard=False)
    return _evaluate_trained(cell, work_dir, result, summary)


def _evaluate_trained(cell: Cell, work_dir: Path, result: Any, summary: dict[str, Any]) -> CellRun:
    """A trained cell's data: its training rows, the evaluation of its greedy policy, whose weights it keeps."""
    from skylane import agents

    train_rows = read_rows(Path(result.metrics_csv))
    policy = agents.load_policy(result.checkpoint)
    summary["train_wall_s"] = float(result.wall_s)
    files = {POLICY_FILE: agents.save_policy(policy, work_dir / POLICY_FILE).read_bytes()}
    evaluation = agents.evaluate(cell.config(), policy, cell.eval_episodes, seed=cell.eval_seed)
    summary.update(evaluation.summary)
    return CellRun(train_rows, list(evaluation.rows), summary, files)


RunPopulation = Callable[[Sequence[Cell], Sequence[Path]], list[CellRun]]


def train_and_evaluate_population(
    cells: Sequence[Cell], work_dirs: Sequence[Path], stacked: bool | None = None
) -> list[CellRun]:
    """:func:`train_and_evaluate` for learned cells that train as one population (skylane.agents.population:
    lockstep in this process; member by member, each cell bit-identical on the CPU to the cell trained alone, or
    ``stacked``, default on a GPU), resumed from their checkpoints. Each cell's summary records the population:
    ``population`` (its size), ``population_stacked``; ``train_wall_s`` is the population's."""
    from skylane.agents.population import train_population

    results = train_population(
        [cell.config() for cell in cells], cells[0].episodes, work_dirs, resume=True, progress=False,
        tensorboard=False, stacked=stacked,
    )  # fmt: skip
    return [
        _evaluate_trained(
            cell, work_dir, result, {"population": len(cells), "population_stacked": result.stacked}
        )
        for cell, work_dir, result in zip(cells, work_dirs, results, strict=True)
    ]


@dataclass(frozen=True)
class PopulationJob:
    """Cells a worker trains as one population; ``run_cell`` runs them one by one if the population fails."""

    cells: tuple[Cell, ...]
    work_dirs: tuple[str, ...]
    run_population: RunPopulation
    run_cell: RunCell


Job = tuple[Cell, str, RunCell] | PopulationJob  # what an executor runs: one cell, or a population of cells


def job_cells(job: Job) -> tuple[Cell, ...]:
    return job.cells if isinstance(job, PopulationJob) else (job[0],)


POPULATION_ERROR_FILE = "population_error.txt"


def execute_job(job: Job) -> list[CellOutcome]:
    """:func:`execute_cell` for one cell; for a population, one outcome per cell. A population that raises is run
    again cell by cell (each resuming from its checkpoint), so that a bad cell fails alone; each of its cells then
    records the population's error (``population_error`` in its summary, the traceback in
    ``POPULATION_ERROR_FILE`` beside its result)."""
    if not isinstance(job, PopulationJob):
        return [execute_cell(*job)]
    start = time.perf_counter()
    try:
        for work_dir in job.work_dirs:
            mark(work_dir, "cell's learner files")  # skylane's: inside a cell's folder
        runs = job.run_population(job.cells, [Path(d) for d in job.work_dirs])
    except Exception as err:
        # the cells run alone; each records why its population did not (the cause may be the population's, not
        # the cell's, so a cell that then succeeds must not hide it)
        error = traceback.format_exc()
        outcomes = [execute_cell(c, d, job.run_cell) for c, d in zip(job.cells, job.work_dirs, strict=True)]
        for outcome in outcomes:
            outcome.summary["population_error"] = f"{type(err).__name__}: {err}"
            outcome.files[POPULATION_ERROR_FILE] = error.encode()
        return outcomes
    wall = time.perf_counter() - start
    return [_finished(cell, run, wall) for cell, run in zip(job.cells, runs, strict=True)]


class ReevaluationError(RuntimeError):
    """A re-evaluation did not reproduce the cell's recorded metrics: the simulator changed since the cell ran."""


# the same CPU gives the same bits; another CPU's float rounding moves a metric by ~1e-15 (measured: at most 1.8e-15
# between the Intel host of the committed full run and an AMD one); 1e-9 flags any real change of the simulator
REEVALUATION_TOLERANCE = 1e-9


def policy_file(cell_dir: Path) -> Path | None:
    """A finished cell's policy file (safetensors first, then a torch file of an older cell); None if it has
    none."""
    return next((p for p in (cell_dir / n for n in (POLICY_FILE, LEGACY_POLICY_FILE)) if p.is_file()), None)


def reevaluate_cell(cell: Cell, cell_dir: Path) -> tuple[list[dict[str, Any]], float] | None:
    """Evaluate a finished cell again, with what the current evaluation records (skylane.oracle's bounds); None if
    it cannot be (a learned cell without its policy file, which cells finished before skylane kept it lack, and
    pruned or restored cells whose weights were not committed).

    The recorded metrics must come out again (to ``REEVALUATION_TOLERANCE``, absolute and relative): the episodes are
    the cell's own, so a difference means the simulator changed, and ReevaluationError names the metric. Returns the
    new rows and the largest difference seen.
    """
    from skylane import agents
    from skylane.baselines import make_policy
    from skylane.experiments.store import read_rows

    config = cell.config()
    if cell.learned:
        found = policy_file(cell_dir)
        if found is None:
            return None
        policy = agents.load_policy(found)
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
