"""Resumable, fault-tolerant sweeps over a list of cells.

- Resumable: a cell whose ``result.json`` exists is skipped, and each cell is recorded the moment it finishes,
  so killing a sweep loses at most the cells in flight (and a learner resumes those from its last checkpoint).
- Fault-tolerant: a failing cell is recorded with its traceback (``failed.json``) and the others go on; a
  later sweep skips it unless ``retry_failed``.
- At the end the tidy tables (one row per cell x episode) are rebuilt over every finished cell.
"""

from __future__ import annotations

import functools
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path

from skylane.experiments.executors import Executor, make_executor
from skylane.experiments.grid import Cell, unique_cells
from skylane.experiments.runner import (
    Job,
    PopulationJob,
    RunCell,
    RunPopulation,
    train_and_evaluate,
    train_and_evaluate_population,
)
from skylane.experiments.store import ResultStore

__all__ = ["SweepReport", "recorded_sweep", "run_sweep", "sigterm_as_interrupt"]


@dataclass
class SweepReport:
    """What a sweep did: cells run now, skipped (done before), failed (now or before, not retried)."""

    total: int
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    tables: dict[str, Path] = field(default_factory=dict)
    damaged: list[str] = field(default_factory=list)  # "label: why", cells whose files were found damaged

    @property
    def ok(self) -> bool:
        return not self.failed


def recorded_sweep(cells: Sequence[Cell], out_dir: str | Path) -> SweepReport:
    """What ``out_dir`` holds of ``cells``, running nothing (a report drawn with ``--report-only``): the done cells
    as skipped, the failed ones (recorded as failed and not done since: ResultStore.is_failed), the damaged ones;
    the tidy tables rebuilt over the done cells."""
    store = ResultStore(out_dir)
    sweep = SweepReport(
        total=len(cells),
        skipped=[c.key for c in cells if store.is_done(c)],
        failed=[c.key for c in cells if store.is_failed(c)],
        damaged=[f"{c.label}: {why}" for c, why in store.damaged(cells)],
    )
    sweep.tables = store.consolidate(cells)
    return sweep


def _progress(enabled: bool):
    if not enabled:
        return nullcontext(None)
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextmanager
def sigterm_as_interrupt():
    """SIGTERM (``kill``, a batch scheduler's time limit) unwinds like Ctrl-C: finished cells stay recorded and
    the workers of the cells in flight are stopped."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_sweep(
    cells: Sequence[Cell],
    out_dir: str | Path,
    run_cell: RunCell = train_and_evaluate,
    executor: Executor | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    table_format: str = "csv",
    population: bool = False,
    run_population: RunPopulation | None = None,
    stacked: bool | None = None,
) -> SweepReport:
    """Run every unfinished cell of ``cells`` under ``out_dir`` (see the module docstring).

    ``executor`` defaults to local worker processes, one per core; it is closed here only if created here. The
    folder is locked for the sweep's duration (ResultStore.locked): a second sweep on it fails at once.
    ``population``: learned cells that can train together (skylane.agents.population.population_key, the same
    number of episodes) run as populations, one per worker (``run_population``; each cell's results are those it
    would have alone, bit for bit on the CPU); ``stacked``: their gradient steps as one batched network (default: on a
    GPU only; on the CPU faster, but equal to the cells alone to float rounding only, so their episodes drift apart).
    """
    if not population:
        run_population = None
    elif run_population is None:
        run_population = functools.partial(train_and_evaluate_population, stacked=stacked)
    with ResultStore(out_dir).locked():
        return _run_sweep(
            cells, out_dir, run_cell, executor, retry_failed, progress, table_format, run_population
        )


def _jobs(
    order: list[Cell], store: ResultStore, run_cell: RunCell, population: RunPopulation | None, workers: int
) -> list[Job]:
    """One job per cell, or with ``population`` one per worker and group of learned cells that can train together
    (first, in ``order``'s order), cells alone after them."""
    if population is None:
        return [(c, str(store.work_dir(c)), run_cell) for c in order]
    from skylane.agents.population import population_key

    groups: dict[tuple[str, int], list[Cell]] = {}
    for cell in order:
        if cell.learned:
            groups.setdefault((population_key(cell.config()), cell.episodes), []).append(cell)
    jobs: list[Job] = []
    together: set[str] = set()
    for group in groups.values():
        n = min(workers, len(group))
        for part in (group[i::n] for i in range(n)):
            if len(part) > 1:
                dirs = tuple(str(store.work_dir(c)) for c in part)
                jobs.append(PopulationJob(tuple(part), dirs, population, run_cell))
                together.update(c.key for c in part)
    return jobs + [(c, str(store.work_dir(c)), run_cell) for c in order if c.key not in together]


def _run_sweep(
    cells, out_dir, run_cell, executor, retry_failed, progress, table_format, run_population
) -> SweepReport:
    start = time.perf_counter()
    cells = unique_cells(cells)
    store = ResultStore(out_dir)
    if table_format not in ("csv", "parquet"):  # before any cell runs, not after all of them
        raise ValueError(f"table format {table_format!r} is unknown: allowed csv, parquet")
    if table_format == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ValueError(
                "Parquet tables need pyarrow (pip install pyarrow); use the csv format instead"
            ) from None
    report = SweepReport(total=len(cells))
    report.damaged = [f"{c.label}: {why}" for c, why in store.damaged(cells)]
    for line in report.damaged:  # named, then run again like a cell that never finished
        print(f"cell {line}; running it again", file=sys.stderr, flush=True)
    pending = store.pending(cells, retry_failed)
    pending_keys = {c.key for c in pending}
    report.skipped = [c.key for c in cells if store.is_done(c)]
    previously_failed = [c.key for c in cells if c.key not in pending_keys and not store.is_done(c)]
    by_key = {c.key: c for c in pending}
    for cell in pending:
        store.write_spec(cell)

    own = executor is None and bool(pending)
    if own:
        executor = make_executor("local", workers=min(len(pending), os.cpu_count() or 1))
    try:
        with sigterm_as_interrupt(), _progress(progress) as bar:
            task = None
            if bar is not None:
                task = bar.add_task("cells", total=len(cells), completed=len(report.skipped), status="")
            # seed-major, so that a sweep stopped part-way (or looked at with `reproduce --report-only`) holds the
            # first seeds of every configuration, baselines included, rather than every seed of the first ones;
            # within a seed longest first (training episodes as the cost), so the cells that finish last are short
            # ones and the workers run out of work at nearly the same time
            order = sorted(pending, key=lambda c: (c.seed, -c.episodes))
            workers = executor.workers if executor is not None else 1
            jobs = _jobs(order, store, run_cell, run_population, workers)
            for outcome in executor.run(jobs) if pending else ():
                cell = by_key[outcome.key]
                store.write_outcome(cell, outcome)
                (report.ran if outcome.ok else report.failed).append(cell.key)
                if bar is not None:
                    if not outcome.ok:
                        last = outcome.error.strip().splitlines()[-1] if outcome.error.strip() else "?"
                        bar.console.log(f"[red]cell {cell.label} failed[/red]: {last}")
                    status = f"{len(report.failed)} failed" if report.failed else ""
                    bar.update(task, advance=1, status=status)
    finally:
        if own:
            executor.close()
    report.failed += previously_failed
    report.tables = store.consolidate(cells, table_format)
    report.wall_s = time.perf_counter() - start
    return report
