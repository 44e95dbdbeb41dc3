"""The ``skylane sweep``, ``skylane reproduce`` and ``skylane study ablations`` commands (typer; registered by
skylane.cli). Heavy modules are imported inside the functions, so that ``skylane --help`` stays fast."""

from __future__ import annotations

import json
import shlex
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from skylane.cli.common import MAX_EPISODES, _fail, load_scenario
from skylane.paper.budget import BUDGETS, PAPER, Budget
from skylane.registry import LEARNERS, POLICIES, TRANSPORTS

__all__ = ["reproduce_command", "study_ablations_command", "sweep_command"]


def _sizes(budget: Budget) -> str:
    return f"{budget.episodes} episodes, {budget.seeds} seeds"


MAX_SEEDS = 1000  # more seeds than a CLI flag takes is a typo: a sweep of 29 cells per seed would never end


class _Backend(str, Enum):
    local = "local"
    ray = "ray"


class _TableFormat(str, Enum):
    csv = "csv"
    parquet = "parquet"


Backend = Annotated[_Backend, typer.Option(help="local (worker processes, one per core) or ray")]
AsJson = Annotated[
    bool, typer.Option("--json", help="print one JSON object at the end (the progress bar is off)")
]
Address = Annotated[
    str | None, typer.Option(help="Ray cluster address (default: RAY_ADDRESS, else a local Ray)")
]
Workers = Annotated[
    int | None,
    typer.Option(help="parallel cells (default: one per core; 0 = in this process, local only)"),
]
# a budget's overrides (reproduce, study): refused out of range by typer, never dropped
BudgetEpisodes = Annotated[
    int | None, typer.Option(min=1, max=MAX_EPISODES, help="override the budget's training episodes")
]
BudgetSeeds = Annotated[
    int | None, typer.Option(min=1, max=MAX_SEEDS, help="override the budget's number of seeds")
]
BudgetEvalEpisodes = Annotated[
    int | None, typer.Option(min=1, max=MAX_EPISODES, help="override the budget's evaluation episodes")
]
Population = Annotated[
    bool,
    typer.Option(
        "--population",
        help="train learned cells that share a network and a scenario shape as populations, one per worker, in "
        "lockstep in one process (bit-identical on the CPU to each cell alone; batched on a GPU)",
    ),
]
Stacked = Annotated[
    bool | None,
    typer.Option(
        "--stacked/--member-by-member",
        help="with --population: the members' gradient steps as one batched network (default: on a GPU only; on "
        "the CPU faster, equal to each cell alone to float rounding only)",
    ),
]


@contextmanager
def _resumable(out: Path) -> Iterator[None]:
    """Ctrl-C, or SIGTERM (which the sweep turns into KeyboardInterrupt): say what is kept and how to go on; a
    folder another sweep holds, or one that cannot be written, is a runtime error (exit code 1), not a traceback."""
    from skylane.experiments.store import FolderLocked
    from skylane.experiments.sweep import sigterm_as_interrupt
    from skylane.files import DamagedFile
    from skylane.folders import FolderNotOwned

    _check_out(out)
    try:
        with sigterm_as_interrupt():  # also while the tables, figures and report are written, after the cells
            yield
    except FolderLocked as err:
        _fail(str(err), code=1)
    except FolderNotOwned as err:
        _fail(str(err))
    except DamagedFile as err:  # a results file edited or truncated by hand: named, not a JSONDecodeError
        _fail(str(err), code=1)
    except ValueError as err:  # a bad value found once the sweep starts (a table format, a name)
        _fail(str(err))
    except OSError as err:  # a read-only file system, no space, no permission
        _fail(f"cannot write the results under {out}: {err}", code=1)
    except KeyboardInterrupt:
        typer.secho(
            f"interrupted: the finished cells are recorded in {out}; run the same command again to resume "
            "(the cells that were in flight continue from their last checkpoint)",
            fg=typer.colors.YELLOW,
            err=True,
        )
        raise typer.Exit(130) from None


def _check_out(out: Path) -> None:
    """``out`` a folder skylane may write its results into (new, empty, or skylane's: skylane.folders), checked
    before any worker starts."""
    from skylane.folders import FolderNotOwned, check_owned, is_results_folder

    try:
        check_owned(out, is_results_folder)
    except FolderNotOwned as err:
        _fail(f"{err} (a new folder, or a results folder to resume)" if out.is_file() else str(err))


def _command_line() -> str:
    return shlex.join(["skylane", *sys.argv[1:]])


def sweep_command(
    out: Annotated[Path, typer.Option(help="results folder (re-running resumes it)")],
    grid: Annotated[
        Path | None, typer.Option(help="a grid TOML file (\\[grid] and \\[config] tables)")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="base skylane config TOML (default: skylane's defaults)")
    ] = None,
    algo: Annotated[
        list[str] | None,
        typer.Option(
            help=f"algorithm (repeatable): {', '.join((*LEARNERS, *POLICIES))}; a baseline may name its transport rule "
            f"({'|'.join(TRANSPORTS)}), e.g. a3@vmax (the autopilot at v_max)"
        ),
    ] = None,
    speed: Annotated[list[float] | None, typer.Option(help="target speed v in m/s (repeatable)")] = None,
    n_bs: Annotated[list[int] | None, typer.Option("--n-bs", help="number of BSs (repeatable)")] = None,
    seeds: Annotated[int | None, typer.Option(min=1, max=MAX_SEEDS, help="seeds 0..N-1")] = None,
    episodes: Annotated[
        int | None, typer.Option(min=1, max=MAX_EPISODES, help="training episodes per learned cell")
    ] = None,
    eval_episodes: Annotated[
        int | None, typer.Option(min=1, max=MAX_EPISODES, help="evaluation episodes per cell")
    ] = None,
    backend: Backend = "local",
    address: Address = None,
    workers: Workers = None,
    population: Population = False,
    stacked: Stacked = None,
    retry_failed: Annotated[bool, typer.Option(help="re-run cells recorded as failed")] = False,
    table_format: Annotated[
        _TableFormat, typer.Option("--format", help="tidy tables: csv or parquet (needs pyarrow)")
    ] = "csv",
    dry_run: Annotated[bool, typer.Option(help="list the cells and their status, run nothing")] = False,
    progress: Annotated[bool, typer.Option(help="show a progress bar over cells")] = True,
    as_json: AsJson = False,
):
    """Run a grid of train-then-evaluate cells (algorithm x target speed x BSs x seed), resumably.

    CLI flags override the grid file's values. Finished cells are skipped; a failing cell is recorded with its
    traceback and the others go on. Results: OUT/cells/*, OUT/train_episodes.csv, OUT/eval_episodes.csv.
    """
    from skylane.config import ConfigError
    from skylane.experiments.grid import GridSpec, load_grid, seeds_from
    from skylane.experiments.store import ResultStore
    from skylane.experiments.sweep import run_sweep
    from skylane.folders import BadName

    try:
        spec = load_grid(grid) if grid else GridSpec()
        if config:
            spec = spec.replace(base=load_scenario(config, {}))
        spec = spec.replace(
            algos=algo or None,
            target_speeds=speed or None,
            n_bs=n_bs or None,
            seeds=seeds_from(seeds),
            episodes=episodes,
            eval_episodes=eval_episodes,
        )
        cells = spec.cells()
    except (ConfigError, ValueError, OSError) as err:
        _fail(str(err))
    store = ResultStore(out)
    try:  # a cell folder that leads out of --out (a link put there by hand) is named, not a traceback
        if dry_run:
            for cell in cells:
                status = "done" if store.is_done(cell) else "failed" if store.is_failed(cell) else "pending"
                typer.echo(f"{cell.key}  {cell.label:<28} {status}")
            return
        todo = store.pending(cells, retry_failed)
    except BadName as err:
        _fail(str(err))
    _check_out(out)
    if table_format == "parquet" or getattr(table_format, "value", None) == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            _fail("--format parquet needs pyarrow (pip install pyarrow); use --format csv instead")
    executor = _executor(backend, workers, address) if todo else None
    with _resumable(out):
        try:
            report = run_sweep(
                cells,
                out,
                executor=executor,
                retry_failed=retry_failed,
                progress=progress and not as_json,
                table_format=_TableFormat(table_format).value,
                population=population,
                stacked=stacked,
            )
        finally:
            if executor is not None:
                executor.close()
    if as_json:
        summary = {
            "ran": len(report.ran),
            "skipped": len(report.skipped),
            "failed": [c.label for c in cells if c.key in set(report.failed)],
            "wall_s": report.wall_s,
            "tables": {k: str(v) for k, v in report.tables.items()},
        }
        typer.echo(json.dumps(summary))
    else:
        typer.echo(
            f"{len(report.ran)} cells run, {len(report.skipped)} already done, {len(report.failed)} failed "
            f"({report.wall_s:.1f} s); tables: {', '.join(str(p) for p in report.tables.values())}"
        )
    if report.failed:
        typer.echo(f"failed cells are recorded in {out}/cells/*/failed.json; re-run them with --retry-failed")
        raise typer.Exit(1)


def reproduce_command(
    out: Annotated[Path | None, typer.Option(help="results folder (default: results/<budget>)")] = None,
    quick: Annotated[
        bool, typer.Option("--quick", help="the reduced budget (< 10 min on 2 cores); default")
    ] = False,
    full: Annotated[bool, typer.Option("--full", help=f"the paper's budget: {_sizes(PAPER)}")] = False,
    episodes: BudgetEpisodes = None,
    seeds: BudgetSeeds = None,
    eval_episodes: BudgetEvalEpisodes = None,
    backend: Backend = "local",
    address: Address = None,
    workers: Workers = None,
    population: Population = False,
    stacked: Stacked = None,
    retry_failed: Annotated[bool, typer.Option(help="re-run cells recorded as failed")] = False,
    progress: Annotated[bool, typer.Option(help="show a progress bar over cells")] = True,
    report_only: Annotated[
        bool,
        typer.Option(help="run nothing: draw the figures and REPORT.md from the cells finished so far"),
    ] = False,
    reevaluate: Annotated[
        bool,
        typer.Option(
            help="evaluate finished cells again where their evaluation predates the oracle's bounds (rule cells, "
            "and learned cells with their policy file), checking that their metrics come out again"
        ),
    ] = False,
    variant: Annotated[
        str | None,
        typer.Option(
            help="run the paper's experiments under a variant of `skylane study ablations` (its overrides)"
        ),
    ] = None,
    variants: Annotated[
        Path | None, typer.Option(help="a TOML file of variants beside skylane's own (see `skylane study`)")
    ] = None,
    as_json: AsJson = False,
):
    """Re-run the paper's Fig. 3, 4 and 5 experiments, draw every panel and write OUT/REPORT.md, which says
    claim by claim (docs/MODEL.md section 9) whether it holds. Re-running the same command resumes it;
    --report-only looks at a run in progress."""
    from skylane.paper.reproduce import reproduce

    if quick and full:
        _fail("choose one of --quick and --full")
    budget = BUDGETS["reproduce"]["full" if full else "quick"]
    budget = budget.changed(episodes=episodes, seeds=seeds, eval_episodes=eval_episodes)
    base = None
    if variant is not None or variants is not None:
        from skylane.paper.study import load_variants

        try:
            known = load_variants(variants)
        except (ValueError, OSError) as err:
            _fail(str(err))
        if variant not in known:
            _fail(f"--variant {variant!r} is unknown: allowed {', '.join(known)}")
        base = known[variant].config()
    if out is None:
        from skylane.folders import inside

        out = inside(
            "results", Path("results") / "-".join([budget.name.split()[0], *([variant] if variant else [])])
        )
    if report_only and not (out / "cells").is_dir():
        _fail(f"{out} holds no reproduction to report on (no {out / 'cells'} folder)")
    _check_out(out)
    executor = None if report_only else _executor(backend, workers, address)
    from skylane.experiments.runner import ReevaluationError

    with _resumable(out):
        try:
            sweep, report = reproduce(
                out,
                budget,
                executor=executor,
                progress=progress and not as_json,
                command=_command_line(),
                retry_failed=retry_failed,
                report_only=report_only,
                reevaluate=reevaluate,
                base=base,
                population=population,
                stacked=stacked,
            )
        except ReevaluationError as err:
            _fail(str(err), code=1)
        finally:
            if executor is not None:
                executor.close()
    from skylane.experiments.results import Results
    from skylane.paper.report import evaluate_claims

    claims = evaluate_claims(Results.from_dir(out), budget.n_bs_values)
    figures = out / "figures"
    if as_json:
        summary = {
            "report": str(report),
            "figures": str(figures),
            "claims": [{"number": c.number, "claim": c.text, "verdict": c.verdict} for c in claims],
            "sweep_wall_s": sweep.wall_s,
            "failed": len(sweep.failed),
        }
        typer.echo(json.dumps(summary))
    else:
        for claim in claims:
            typer.echo(f"claim {claim.number} ({claim.figure}): {claim.verdict:<28} {claim.text}")
        typer.echo(
            f"report: {report}; figures: {figures} ({sweep.wall_s:.0f} s sweep, {len(sweep.failed)} failed cells)"
        )
    if sweep.failed:
        typer.echo(f"failed cells are recorded in {out}/cells/*/failed.json; re-run them with --retry-failed")
        raise typer.Exit(1)


def study_ablations_command(
    out: Annotated[Path, typer.Option(help="results folder (re-running resumes it)")],
    quick: Annotated[
        bool,
        typer.Option("--quick", help=f"the screening budget: {_sizes(BUDGETS['study']['quick'])} (default)"),
    ] = False,
    full: Annotated[bool, typer.Option("--full", help=f"the paper's budget: {_sizes(PAPER)}")] = False,
    variants: Annotated[
        Path | None,
        typer.Option(help="a TOML file of variants beside skylane's own (same names replace them)"),
    ] = None,
    only: Annotated[
        list[str] | None, typer.Option("--variant", help="run only these variants (repeatable; default: all)")
    ] = None,
    bdqn: Annotated[
        list[str] | None, typer.Option("--bdqn", help="also train BDQN under this variant (repeatable)")
    ] = None,
    episodes: BudgetEpisodes = None,
    seeds: BudgetSeeds = None,
    eval_episodes: BudgetEvalEpisodes = None,
    n_bs: Annotated[
        list[int] | None,
        typer.Option(
            "--n-bs",
            help=f"BS counts (repeatable; default {', '.join(map(str, BUDGETS['study']['quick'].n_bs_values))})",
        ),
    ] = None,
    backend: Backend = "local",
    address: Address = None,
    workers: Workers = None,
    population: Population = False,
    stacked: Stacked = None,
    retry_failed: Annotated[bool, typer.Option(help="re-run cells recorded as failed")] = False,
    progress: Annotated[bool, typer.Option(help="show a progress bar over cells")] = True,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="the base scenario of every cell, a TOML config (variants on top, rules under it; default: the "
            "paper's), e.g. the spatially consistent channel",
        ),
    ] = None,
    list_variants: Annotated[bool, typer.Option("--list", help="list the variants and exit")] = False,
    report_only: Annotated[
        bool,
        typer.Option(help="run nothing: REPORT.md, figures and summary.json from the cells finished so far"),
    ] = False,
):
    """Train BDDQN under each variant (a named set of config overrides: skylane's own, and --variants FILE) and
    measure it against the oracle's bounds beside SDB, A3 and A3@vmax: OUT/REPORT.md, OUT/summary.json, figures."""
    from skylane.paper.study import load_variants, run_study

    if quick and full:
        _fail("choose one of --quick and --full")
    try:
        known = load_variants(variants)
    except (ValueError, OSError) as err:
        _fail(str(err))
    if list_variants:
        for v in known.values():
            typer.echo(f"{v.name:<20} {v.doc}\n{'':<20} {v.describe()}")
        return
    unknown = set(only or ()) - set(known)
    if unknown:
        _fail(f"--variant {sorted(unknown)} unknown: allowed {', '.join(known)}")
    chosen = [known[name] for name in only] if only else list(known.values())
    budget = BUDGETS["study"]["full" if full else "quick"].changed(
        episodes=episodes, seeds=seeds, eval_episodes=eval_episodes, n_bs_values=tuple(n_bs) if n_bs else None
    )
    base = load_scenario(config, {}) if config else None  # a bad file fails here, before any worker starts
    try:
        if report_only and not (out / "cells").is_dir():
            _fail(f"{out} holds no study to report on (no {out / 'cells'} folder)")
        _check_out(out)
        executor = None if report_only else _executor(backend, workers, address)
        with _resumable(out):
            try:
                sweep, report = run_study(
                    out,
                    chosen,
                    budget,
                    bdqn=bdqn or (),
                    executor=executor,
                    progress=progress,
                    command=_command_line(),
                    retry_failed=retry_failed,
                    report_only=report_only,
                    population=population,
                    stacked=stacked,
                    base=base,
                )
            finally:
                if executor is not None:
                    executor.close()
    except ValueError as err:
        _fail(str(err))
    typer.echo(f"report: {report}; summary: {out / 'summary.json'} ({len(sweep.failed)} failed cells)")
    if sweep.failed:
        typer.echo(f"failed cells are recorded in {out}/cells/*/failed.json; re-run them with --retry-failed")
        raise typer.Exit(1)


def _executor(backend: str, workers: int | None, address: str | None):
    """The sweep's executor, or a clear error (a bad backend, Ray missing or unreachable)."""
    from skylane.experiments.executors import make_executor

    if workers == 0 and getattr(backend, "value", backend) == "ray":  # Ray would take 0 as "every core"
        _fail(
            "--workers 0 (the cells in this process) is for --backend local only: with ray, give a CPU count"
        )
    try:
        return make_executor(getattr(backend, "value", backend), workers=workers, address=address)
    except (RuntimeError, ValueError) as err:
        _fail(str(err))
