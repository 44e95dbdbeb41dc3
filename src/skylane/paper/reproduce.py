"""The paper's experiments (Figs. 3, 4 and 5; docs/MODEL.md section 9) as cells and panels, and ``reproduce``.

- Fig. 3: 15 BSs, v in {10, 20} m/s, BDQN and BDDQN: training curves of (a) the transport return, (b) the
  communication return per episode, (c) BDDQN's HO rate.
- Fig. 4: v = 10 m/s, 15 BSs: BDQN, BDDQN, DDQN and SDB, (a) transport, (b) communication return, (c) HO rate
  of the greedy policy on evaluation episodes.
- Fig. 5: v = 10 m/s, n_bs in {5, 10, 15, 20, 25}: BDQN, BDDQN and SDB, (a) transport and (b) communication
  return (evaluation); (c) BDDQN's HO rate during training with 5 and 15 BSs.
- Bounds (not in the paper): A3 and A3@vmax (the strongest rule at the learned agents' speed) beside SDB at v = 10
  and every BS count (A3@vmax also at v = 20), so that every policy's comm_optimality (its comm return over
  skylane.oracle's optimum on its own trajectories) and HO-rate floor can be drawn: (a) comm_optimality and (b) HO
  rate with its floor, against the number of BSs. They tell a claim the model rules out from one the learner
  misses (REPORT.md's feasibility lines).

The cells of the three figures overlap (BDDQN at v = 10 with 15 BSs is in all of them) and run once.
"""

from __future__ import annotations

import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from skylane.config import SkylaneConfig
from skylane.experiments.executors import Executor
from skylane.experiments.grid import Cell, unique_cells
from skylane.experiments.runner import RunCell, train_and_evaluate
from skylane.experiments.store import ResultStore
from skylane.experiments.sweep import SweepReport, recorded_sweep, run_sweep
from skylane.files import read_json, write_json
from skylane.paper.budget import BUDGETS, Budget
from skylane.paper.panels import (
    COMM,
    HO,
    NAMES,
    OPTIMALITY,
    TRANSPORT,
    YLABEL,
    Experiment,
    Panel,
    Series,
)
from skylane.paper.provenance import cell_commits, compute_seconds, machine, provenance

__all__ = [
    "Experiment",
    "Panel",
    "Series",
    "experiments",
    "reproduce",
    "reproduce_cells",
]


def experiments(budget: Budget) -> list[Experiment]:
    """Figs. 3, 4 and 5 of the paper as cells to run and panels to draw."""
    fig3_series = tuple(Series(f"{NAMES[a]} v={v:g}", a, v) for a in ("bdqn", "bddqn") for v in (10.0, 20.0))
    fig3 = Experiment(
        "fig3",
        "15 BSs, v in {10, 20} m/s: training curves",
        ("bdqn", "bddqn"),
        (10.0, 20.0),
        (15,),
        (
            Panel(
                "fig3a",
                "Fig. 3(a) transport return (training)",
                "curve",
                TRANSPORT,
                YLABEL[TRANSPORT],
                fig3_series,
            ),
            Panel(
                "fig3b", "Fig. 3(b) communication return (training)", "curve", COMM, YLABEL[COMM], fig3_series
            ),
            Panel(
                "fig3c",
                "Fig. 3(c) HO rate of BDDQN (training)",
                "curve",
                HO,
                YLABEL[HO],
                tuple(s for s in fig3_series if s.algo == "bddqn"),
                hline=0.01,
            ),
        ),
    )
    fig4_series = tuple(Series(NAMES[a], a, 10.0) for a in ("bdqn", "bddqn", "ddqn", "sdb"))
    fig4 = Experiment(
        "fig4",
        "15 BSs, v = 10 m/s: greedy policies on evaluation episodes",
        ("bdqn", "bddqn", "ddqn", "sdb"),
        (10.0,),
        (15,),
        tuple(
            Panel(f"fig4{p}", f"Fig. 4({p}) {title} (evaluation)", "bars", m, YLABEL[m], fig4_series)
            for p, title, m in (
                ("a", "transport return", TRANSPORT),
                ("b", "communication return", COMM),
                ("c", "HO rate", HO),
            )
        ),
    )
    fig5_series = tuple(Series(NAMES[a], a, 10.0, 0) for a in ("bdqn", "bddqn", "sdb"))
    fig5 = Experiment(
        "fig5",
        f"v = 10 m/s, n_bs in {set(budget.n_bs_values)}",
        ("bdqn", "bddqn", "sdb"),
        (10.0,),
        budget.n_bs_values,
        (
            Panel(
                "fig5a",
                "Fig. 5(a) transport return vs BSs (evaluation)",
                "by_n_bs",
                TRANSPORT,
                YLABEL[TRANSPORT],
                fig5_series,
            ),
            Panel(
                "fig5b",
                "Fig. 5(b) communication return vs BSs (evaluation)",
                "by_n_bs",
                COMM,
                YLABEL[COMM],
                fig5_series,
            ),
            Panel(
                "fig5c",
                "Fig. 5(c) HO rate of BDDQN, 5 vs 15 BSs (training)",
                "curve",
                HO,
                YLABEL[HO],
                (Series("BDDQN 5 BSs", "bddqn", 10.0, 5), Series("BDDQN 15 BSs", "bddqn", 10.0, 15)),
            ),
        ),
    )
    bound_series = tuple(
        Series(NAMES[a], a, 10.0, 0) for a in ("bdqn", "bddqn", "ddqn", "sdb", "a3", "a3@vmax")
    )
    bounds = Experiment(
        "bounds",
        f"v = 10 m/s, n_bs in {set(budget.n_bs_values)}: every policy against skylane.oracle's bounds",
        ("a3", "a3@vmax"),
        (10.0,),
        budget.n_bs_values,
        (
            Panel(
                "bounds_a",
                "comm optimality vs BSs (evaluation; oracle = 1)",
                "by_n_bs",
                OPTIMALITY,
                YLABEL[OPTIMALITY],
                bound_series,
                hline=1.0,
                hline_label="the oracle: the best association",
            ),
            Panel(
                "bounds_b",
                "HO rate vs BSs, with its floor (evaluation)",
                "by_n_bs",
                HO,
                YLABEL[HO],
                bound_series,
                floor_metric="min_ho_rate",
            ),
        ),
    )
    # claim 1's bound at v = 20 (its HO-rate floor at the learned agents' speed); no panel of its own
    claim1 = Experiment("claim1_bound", "v = 20 m/s, 15 BSs: A3@vmax", ("a3@vmax",), (20.0,), (15,), ())
    return [fig3, fig4, fig5, bounds, claim1]


def reproduce_cells(budget: Budget, base: SkylaneConfig | None = None) -> list[Cell]:
    """Every cell the three figures and the bounds need, each once."""
    base = base or SkylaneConfig()
    cells = (
        Cell(algo, v, n_bs, seed, budget.episodes, budget.eval_episodes, base)
        for exp in experiments(budget)
        for algo in exp.algos
        for v in exp.target_speeds
        for n_bs in exp.n_bs
        for seed in range(budget.seeds)
    )
    return unique_cells(cells)


def reproduce(
    out_dir: str | Path,
    budget: Budget = BUDGETS["reproduce"]["quick"],
    executor: Executor | None = None,
    run_cell: RunCell = train_and_evaluate,
    progress: bool = True,
    command: str | None = None,
    base: SkylaneConfig | None = None,
    retry_failed: bool = False,
    report_only: bool = False,
    reevaluate: bool = False,
    population: bool = False,
    stacked: bool | None = None,
) -> tuple[SweepReport, Path]:
    """Run (or resume) the Fig. 3-5 cells under ``out_dir``, then write the figures and ``REPORT.md``.

    ``report_only``: run nothing; draw the figures and the report from the cells finished so far (a look at a
    long run while it is still going, or after it was stopped). The report then says how many cells it
    covers, and a claim whose groups have fewer than 3 seeds is inconclusive.

    ``reevaluate``: evaluate again every finished cell whose evaluation predates skylane.oracle's bounds and can be
    (rule cells; learned cells with their policy file), checking that its recorded metrics come out again
    (:func:`~skylane.experiments.runner.reevaluate_cell`), so that an old run gains the bounds without retraining.

    ``population``, ``stacked``: train the learned cells as populations (:func:`~skylane.experiments.sweep.run_sweep`).
    """
    if budget.smooth_window is None:  # a study's budget: it draws no learning curves
        raise ValueError(
            f"budget {budget.name!r} has no smooth_window: the reproduction's learning curves need one"
        )
    with ResultStore(out_dir).writing(report_only and not reevaluate):
        return _reproduce(
            out_dir,
            budget,
            executor,
            run_cell,
            progress,
            command,
            base,
            retry_failed,
            report_only,
            reevaluate,
            population,
            stacked,
        )


def _reproduce(
    out_dir,
    budget,
    executor,
    run_cell,
    progress,
    command,
    base,
    retry_failed,
    report_only,
    reevaluate,
    population,
    stacked,
) -> tuple[SweepReport, Path]:
    from skylane.experiments.results import Results
    from skylane.paper.figures import write_figures
    from skylane.paper.report import write_report

    start = time.perf_counter()
    out_dir = Path(out_dir)
    cells = reproduce_cells(budget, base)
    if report_only:
        sweep = recorded_sweep(cells, out_dir)
    else:
        started, sweep = time.time(), None
        done_before = _done(out_dir, cells)
        try:
            sweep = run_sweep(
                cells,
                out_dir,
                run_cell=run_cell,
                executor=executor,
                retry_failed=retry_failed,
                progress=progress,
                population=population,
                stacked=stacked,
            )
        finally:  # an interrupted invocation (Ctrl-C, SIGTERM) is logged too: its time counts in the total
            _log_invocation(out_dir, started, sweep, _done(out_dir, cells) - done_before)
    reevaluated = _reevaluate(out_dir, cells, progress) if reevaluate else None
    if reevaluated and reevaluated["cells"]:
        sweep.tables = ResultStore(out_dir).consolidate(cells)
    invocations = _invocations(out_dir)
    results = Results.from_dir(out_dir)
    figures = write_figures(results, experiments(budget), out_dir / "figures", budget.smooth_window)
    meta = {
        **provenance(command or " ".join(["skylane", *sys.argv[1:]]), out_dir),
        "budget": budget.record(),
        "cells": len(cells),
        "cells_done": len(sweep.ran) + len(sweep.skipped),
        "cells_failed": len(sweep.failed),
        "cells_damaged": sweep.damaged,
        "cell_commits": cell_commits(out_dir, cells),
        "sweep_wall_s": sweep.wall_s,
        "invocations": len(invocations),
        "sweep_wall_total_s": sum(float(i["wall_s"]) for i in invocations),
        "wall_s": time.perf_counter() - start,
        "cell_compute_s": compute_seconds(out_dir, cells),
        "failed_cells": [c.label for c in cells if c.key in set(sweep.failed)],
        **({"reevaluated": reevaluated} if reevaluated else {}),
    }
    config_dict = (base or SkylaneConfig()).to_dict()
    report = write_report(out_dir, results, budget, figures, meta, config_dict)
    meta["wall_s"] = time.perf_counter() - start  # figures and report included
    write_json(out_dir / "reproduce.json", meta)
    return sweep, report


def _reevaluate(out_dir: Path, cells: list[Cell], progress: bool) -> dict[str, Any]:
    """Re-evaluate the finished cells whose evaluation has no bounds yet (see :func:`reproduce`)."""
    from skylane.experiments.runner import reevaluate_cell

    store = ResultStore(out_dir)
    stale = [
        c for c in cells if store.is_done(c) and "comm_oracle" not in (store.cell_rows(c, "eval") or [{}])[0]
    ]
    done, skipped, worst = [], [], 0.0
    for i, cell in enumerate(stale):
        if progress:
            print(f"re-evaluating {i + 1}/{len(stale)}: {cell.label}", file=sys.stderr, flush=True)
        out = reevaluate_cell(cell, store.cell_dir(cell))
        if out is None:
            skipped.append(cell.label)
            continue
        rows, diff = out
        note = {
            "utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "machine": machine(),
            "max_abs_diff": diff,
        }
        from skylane.agents.evaluation import summarise

        store.rewrite_evaluation(cell, rows, summarise(rows), note)
        done.append(cell.label)
        worst = max(worst, diff)
    return {"cells": len(done), "max_abs_diff": worst, "without_policy": len(skipped)}


INVOCATIONS_FILE = "invocations.json"


def _invocations(out_dir: Path) -> list[dict[str, Any]]:
    """The sweeps that ran this reproduction so far, oldest first (one entry per `skylane reproduce` call that
    ran cells, interrupted ones included)."""
    path = out_dir / INVOCATIONS_FILE
    return read_json(path) if path.is_file() else []


def _done(out_dir: Path, cells: list[Cell]) -> int:
    store = ResultStore(out_dir)
    return sum(store.is_done(c) for c in cells)


def _log_invocation(out_dir: Path, started: float, sweep: SweepReport | None, finished: int) -> None:
    """Append this invocation to ``invocations.json``; ``finished``: the cells it completed (also when it was
    interrupted, when ``sweep`` is None)."""
    entry = {
        "started_utc": datetime.fromtimestamp(started, timezone.utc).isoformat(timespec="seconds"),
        "wall_s": time.time() - started,
        "interrupted": sweep is None,
        "cells_ran": finished,
        "cells_failed": None if sweep is None else len(sweep.failed),
        "machine": machine(),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / INVOCATIONS_FILE, [*_invocations(out_dir), entry])
