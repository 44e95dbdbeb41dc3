"""``skylane study ablations``: the design choices the paper leaves open, trained and measured against the oracle.

A *variant* is a named set of config overrides (``variants.toml`` beside this module, extended or replaced by name
with the user's own file). The study trains BDDQN under each variant at v = 10 m/s and each of the budget's BS
counts (and BDQN for the variants asked for), evaluates every greedy policy with skylane.oracle's bounds on its own
trajectories, and evaluates the rule baselines (SDB, A3, A3@vmax, under the paper's config) on the same evaluation
episodes. Every variant is measured the same way: comm return with the paper's Eq. 14 (cumulative xi), whatever the
variant trains on (skylane.env.core's metrics), the oracle on the candidate sets its UAVs observed, transport with
Eq. 13.

It is a sweep (skylane.experiments.sweep): resumable, one cell per (variant, algorithm, BSs, seed), local workers
or Ray. Outputs under DIR: ``cells/`` and the tidy tables, ``REPORT.md`` (per variant and BS count, IQM over seeds
with 95% bootstrap CIs, and the goal check), ``figures/``, ``summary.json`` (one row per variant x n_bs, IQMs over
seeds; rule rows named sdb, a3, a3@vmax) and ``study.json`` (provenance, budget, variants, the goal check).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skylane.config import ConfigError, SkylaneConfig, flat_table, from_dict, read_toml
from skylane.experiments.executors import Executor
from skylane.experiments.grid import Cell, merge_tables
from skylane.experiments.results import BOUND_METRICS, BOUND_PROXY, Results, SeedValues
from skylane.experiments.runner import RunCell, train_and_evaluate
from skylane.experiments.stats import derived_interval
from skylane.experiments.store import ResultStore
from skylane.experiments.sweep import SweepReport, recorded_sweep, run_sweep
from skylane.files import atomic_write_text, write_json
from skylane.folders import check_name
from skylane.paper.budget import BUDGETS, Budget
from skylane.paper.panels import HO, OPTIMALITY, YLABEL, Panel, Series
from skylane.paper.provenance import cell_commits, compute_seconds, provenance
from skylane.paper.report import (
    ORACLE_NOTE,
    changed_from_defaults,
    commits_note,
    damaged_note,
    fmt_seconds,
    md_cell,
    metric_cell,
    metric_header,
    oracle_mark,
)

__all__ = [
    "RULES",
    "Variant",
    "load_variants",
    "run_study",
    "study_cells",
]

VARIANTS_FILE = Path(__file__).with_name("variants.toml")
RULES = ("sdb", "a3", "a3@vmax")
TARGET_SPEED = 10.0

# The goal of the study: BDDQN at >= 95% of the oracle's comm return on its own trajectories at every BS count, with
# transport >= 39.5 of 40, collisions <= 1% of UAVs and a lower HO rate than A3@vmax (at equal transport)
GOAL_OPTIMALITY, GOAL_TRANSPORT, GOAL_COLLISIONS = 0.95, 39.5, 0.01
# the goal's thresholds, one per metric: (metric, name in a report, its format, whether a value meets it); the HO
# mark compares with A3@vmax instead (goal_check, seed_misses)
GOAL_MARKS: tuple[tuple[str, str, str, Callable[[float], bool]], ...] = (
    ("comm_optimality", "comm optimality", "{:.2%}", lambda v: v >= GOAL_OPTIMALITY),
    ("transport_return", "transport", "{:.2f}", lambda v: v >= GOAL_TRANSPORT),
    ("collision_rate", "collisions", "{:.2%}", lambda v: v <= GOAL_COLLISIONS),
)


@dataclass(frozen=True)
class Variant:
    """A named set of config overrides: ``overrides`` is a partial skylane config (nested tables)."""

    name: str
    doc: str = ""
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def config(self, base: SkylaneConfig | None = None) -> SkylaneConfig:
        """``base`` (default: the paper's) with this variant's overrides, validated."""
        try:
            return from_dict(SkylaneConfig, merge_tables((base or SkylaneConfig()).to_dict(), self.overrides))
        except ConfigError as err:
            raise ValueError(f"variant {self.name!r}: {err}") from None

    def describe(self) -> str:
        """The overrides as dotted assignments ("association.candidate_order = 'stable'")."""
        return ", ".join(f"{k} = {v!r}" for k, v in flat_table(self.overrides).items()) or "(the defaults)"


def _read_variants(path: Path) -> dict[str, Variant]:
    data = read_toml(path)
    variants = {}
    for name, table in data.items():
        check_name(name, f"{path}: variant")  # it names the cells' folders and the report's rows
        if not isinstance(table, Mapping) or set(table) - {"doc", "config"}:
            raise ValueError(f"{path}: variant [{name}] must be a table with 'doc' and 'config' only")
        if not isinstance(table.get("config", {}), Mapping):
            raise ValueError(f"{path}: variant [{name}]'s config must be a table of config overrides")
        variant = Variant(name, str(table.get("doc", "")), dict(table.get("config", {})))
        variant.config()  # a bad override fails here, naming the variant and the field
        variants[name] = variant
    return variants


def load_variants(path: str | Path | None = None) -> dict[str, Variant]:
    """skylane's variants, then those of ``path`` (a TOML file of the same form, which may replace them by name)."""
    variants = _read_variants(VARIANTS_FILE)
    if path is not None:
        variants |= _read_variants(Path(path))
    return variants


def study_cells(
    variants: Sequence[Variant],
    budget: Budget,
    bdqn: Sequence[str] = (),
    base: SkylaneConfig | None = None,
) -> list[Cell]:
    """BDDQN per variant (BDQN too for the variants named in ``bdqn``), and the rules under ``base``, at v = 10 and
    every BS count of the budget, for seeds 0..seeds-1 (every cell with seed s is evaluated on the same episodes)."""
    names = {v.name for v in variants}
    unknown = set(bdqn) - names
    if unknown:
        raise ValueError(f"--bdqn names variants that are not in the study: {sorted(unknown)}")
    cells = []
    for seed in range(budget.seeds):
        for n_bs in budget.n_bs_values:
            for variant in variants:
                config = variant.config(base)
                for algo in ("bddqn", "bdqn") if variant.name in bdqn else ("bddqn",):
                    cells.append(
                        Cell(
                            algo,
                            TARGET_SPEED,
                            n_bs,
                            seed,
                            budget.episodes,
                            budget.eval_episodes,
                            config,
                            variant.name,
                        )
                    )
            for rule in RULES:
                cells.append(
                    Cell(rule, TARGET_SPEED, n_bs, seed, 0, budget.eval_episodes, base or SkylaneConfig())
                )
    return cells


# ------------------------------------------------------------------------------------------------------- results
# the columns of the study's table of measured values (their names, scales and units: skylane.paper.report.METRICS)
COLUMNS = (
    "comm_optimality",
    "comm_optimality_episode",
    "comm_return",
    "ho_rate",
    "min_ho_rate",
    "transport_return",
    "collision_rate",
)


def _group(row: Mapping[str, Any]) -> str:
    """The study's name of a row's policy: the variant (BDDQN), "bdqn:<variant>", or the rule's name."""
    variant = row.get("variant")
    if not isinstance(variant, str) or not variant:
        return str(row["algo"])
    return variant if row["algo"] == "bddqn" else f"{row['algo']}:{variant}"


def study_results(out_dir: str | Path) -> Results:
    """The study's tidy tables with ``algo`` replaced by the group name (:func:`_group`), so that the per-seed
    reductions (and the figure panels) select a variant like an algorithm."""
    store = ResultStore(out_dir)
    rows = {kind: [{**r, "algo": _group(r)} for r in store.table(kind)] for kind in ("train", "eval")}
    return Results(rows["train"], rows["eval"])


def _seed_values(results: Results, metric: str, group: str, n_bs: int):
    """Per seed: ``metric`` of ``group`` at ``n_bs`` (a bound metric on the group's own trajectories;
    ``comm_optimality_episode`` over the optimum of A3@vmax's whole-episode trajectories, Results.episode_optimality)."""
    if metric == "comm_optimality_episode":
        if group in RULES and group != BOUND_PROXY:  # the rules at the target speed fly other trajectories
            return SeedValues(np.zeros(0, dtype=int), np.zeros(0))
        return results.episode_optimality(group, TARGET_SPEED, n_bs)
    if metric in BOUND_METRICS:
        return results.bound_values(metric, group, TARGET_SPEED, n_bs)[0]
    return results.eval_values(metric, group, TARGET_SPEED, n_bs)


def _ci(results: Results, metric: str, group: str, n_bs: int):
    return derived_interval(lambda a: a, [_seed_values(results, metric, group, n_bs)])


def summary_rows(results: Results, groups: Sequence[str], n_bs_values: Sequence[int]) -> list[dict[str, Any]]:
    """``summary.json``: one row per group x n_bs with the IQM over seeds of each metric."""
    rows = []
    for group in groups:
        for n_bs in n_bs_values:
            cis = {metric: _ci(results, metric, group, n_bs) for metric in COLUMNS}
            seeds = max(ci.n for ci in cis.values())
            if not seeds:
                continue
            rows.append(
                {
                    "variant": group,
                    "n_bs": n_bs,
                    "seeds": seeds,
                    **{
                        m: cis[m].point
                        for m in ("comm_optimality", "ho_rate", "transport_return", "collision_rate")
                    },
                    "comm_optimality_episode": cis["comm_optimality_episode"].point,
                    "comm_return": cis["comm_return"].point,
                    "min_ho_rate": cis["min_ho_rate"].point,
                }
            )
    return rows


def goal_check(
    rows: Sequence[Mapping[str, Any]],
    variant: str,
    n_bs_values: Sequence[int],
    misses: Mapping[tuple[int, int], Sequence[str]] | None = None,
) -> dict[str, Any]:
    """Whether ``variant`` reaches the study's goal at every BS count, and by how much: every mark met by the IQMs
    over seeds and, where ``misses`` (:func:`seed_misses`' cells that miss a mark) is given, by every cell, since
    an IQM over seeds can hide a seed that collides or falls short (``every_cell``)."""
    by = {(r["variant"], r["n_bs"]): r for r in rows}
    mine = [by.get((variant, n)) for n in n_bs_values]
    rule = [by.get(("a3@vmax", n)) for n in n_bs_values]
    if any(r is None for r in mine) or any(r is None for r in rule):
        return {"variant": variant, "complete": False}
    checks = {
        **{metric: all(ok(r[metric]) for r in mine) for metric, _, _, ok in GOAL_MARKS},
        "ho_below_a3_vmax": all(r["ho_rate"] < a["ho_rate"] for r, a in zip(mine, rule, strict=True)),
        **({} if misses is None else {"every_cell": not misses}),
    }
    return {
        "variant": variant,
        "complete": True,
        "reached": all(checks.values()),
        **checks,
        "worst_comm_optimality": min(r["comm_optimality"] for r in mine),
    }


def seed_misses(
    results: Results, variant: str, n_bs_values: Sequence[int]
) -> tuple[int, dict[tuple[int, int], list[str]]]:
    """The goal's marks cell by cell, which the IQMs over seeds can hide: each of ``variant``'s cells against
    ``GOAL_MARKS``, its HO rate against A3@vmax's with the same seed and BS count. Returns the number of cells
    checked and, for each cell that misses a mark, ``(n_bs, seed)`` -> what it misses (e.g. ``(15, 3)`` ->
    ``["collisions 7.50%"]``), cells in BS-count and seed order."""

    def by_seed(metric: str, group: str, n_bs: int) -> dict[int, float]:
        seeds, values = _seed_values(results, metric, group, n_bs)
        return dict(zip(seeds.tolist(), values.tolist(), strict=True))

    checked, misses = 0, {}
    for n_bs in n_bs_values:
        mine = {m: by_seed(m, variant, n_bs) for m in (*(m for m, *_ in GOAL_MARKS), "ho_rate")}
        rule_ho = by_seed("ho_rate", "a3@vmax", n_bs)
        for seed in sorted(mine["comm_optimality"]):
            checked += 1
            missed = []
            for metric, name, fmt, ok in GOAL_MARKS:
                value = mine[metric].get(seed)  # a cell without the metric fails it, as the IQM's NaN does
                if value is None or not ok(value):
                    missed.append(f"{name} {'n/a' if value is None else fmt.format(value)}")
            ho, rule = mine["ho_rate"][seed], rule_ho.get(seed)
            if rule is not None and ho >= rule:
                missed.append(f"HO rate {ho:.2%} (A3@vmax {rule:.2%})")
            if missed:
                misses[(n_bs, seed)] = missed
    return checked, misses


def _table(results: Results, groups: Sequence[str], n_bs_values: Sequence[int]) -> list[str]:
    lines = [
        "| variant | BSs | seeds | " + metric_header(COLUMNS) + " |",
        "|---" * (3 + len(COLUMNS)) + "|",
    ]
    for group in groups:
        for n_bs in n_bs_values:
            cis = [_ci(results, metric, group, n_bs) for metric in COLUMNS]
            seeds = max(ci.n for ci in cis)
            if seeds:
                cells = [metric_cell(ci, metric) for ci, metric in zip(cis, COLUMNS, strict=True)]
                cells[0] += oracle_mark(
                    results.oracle_exactness(group, TARGET_SPEED, n_bs)
                )  # comm optimality
                lines.append(f"| {group} | {n_bs} | {seeds} | " + " | ".join(cells) + " |")
    return lines


def write_study_report(
    out_dir: Path,
    results: Results,
    variants: Sequence[Variant],
    budget: Budget,
    meta: Mapping[str, Any],
    groups: Sequence[str],
    figures: Sequence[Path],
) -> tuple[Path, list[dict[str, Any]], list[dict[str, Any]]]:
    rows = summary_rows(results, groups, budget.n_bs_values)
    by_cell = {v.name: seed_misses(results, v.name, budget.n_bs_values) for v in variants}
    goals = [goal_check(rows, v.name, budget.n_bs_values, by_cell[v.name][1]) for v in variants]
    partial = meta.get("cells_done") != meta.get("cells")
    lines = [
        "# skylane ablation study: the design choices the paper leaves open, against the oracle",
        "",
        *(
            [
                f"> **Partial report**: {meta.get('cells_done')} of {meta.get('cells')} cells are done; every number is "
                "over the finished cells only (the study runs seed-major, so the first seeds of every variant come "
                "first). Re-running the same command goes on from where it stopped.",
                "",
            ]
            if partial
            else []
        ),
        f"Command: `{meta.get('command', '')}`  ",
        f"skylane {meta.get('skylane', '')}, commit `{meta.get('commit', 'unknown')}`  ",
        f"Machine: {meta.get('machine', '')}, Python {meta.get('python', '')}  ",
        f"Wall time: {fmt_seconds(meta.get('wall_s', 0.0))} for this invocation; the cells' own compute adds up to "
        f"{fmt_seconds(meta.get('cell_compute_s', 0.0))}. Cells: {meta.get('cells_done')} of {meta.get('cells')} done, "
        f"{meta.get('cells_failed', 0)} failed{damaged_note(meta)}{commits_note(meta)}.",
        "",
        f"Budget `{budget.name}`: BDDQN (BDQN where named) at v = {TARGET_SPEED:g} m/s, {budget.episodes} training "
        f"episodes per cell, {budget.seeds} seeds, {budget.eval_episodes} evaluation episodes per cell (greedy policy, "
        f"episodes never used in training, the same for every policy with the same seed), at "
        f"{', '.join(map(str, budget.n_bs_values))} BSs. "
        + (
            f"Every cell starts from a base config changed from skylane's defaults ({meta['base_changed']}): the "
            "variants' overrides go on top of it and the rules (SDB, A3, A3@vmax) run under it."
            if meta.get("base_changed")
            else "Rules (SDB, A3, A3@vmax) under the paper's config."
        ),
        "",
        "Every variant is measured the same way: comm return with the paper's Eq. 14 (cumulative xi), whatever it "
        "trains on; comm optimality = comm return / skylane.oracle's optimum on the candidate sets its own UAVs "
        "observed; comm opt. (episode) = comm return / the optimum on A3@vmax's trajectories in the same episode, which "
        "fly the whole episode at v_max as the learned agents do, so that the slots a collided UAV no longer flies "
        "count as lost (left out for the rules at the target speed, whose trajectories differ); HO floor = the "
        "fewest handovers that keep every UAV served; transport with Eq. 13. Numbers are "
        "IQMs over seeds with 95% bootstrap intervals.",
        "",
        "## Variants",
        "",
        "| variant | what it changes | overrides |",
        "|---|---|---|",
        *[f"| {v.name} | {md_cell(v.doc)} | `{md_cell(v.describe())}` |" for v in variants],
        "",
        "## The goal",
        "",
        f"BDDQN at >= {GOAL_OPTIMALITY:.0%} of the oracle's comm return at every BS count, transport >= "
        f"{GOAL_TRANSPORT:g} of 40, collisions <= {GOAL_COLLISIONS:.0%} of UAVs, and a lower HO rate than A3@vmax "
        "(the strongest rule at the learned agents' speed), by the IQMs over seeds and in every cell (seed):",
        "",
        "| variant | worst comm optimality | comm >= 95% | transport >= 39.5 | collisions <= 1% | HO < A3@vmax | "
        "every cell | goal |",
        "|---|---|---|---|---|---|---|---|",
    ]
    mark = {True: "yes", False: "no"}
    # two decimals: a variant at 94.98 % must not read as the 95 % it misses
    for g in goals:
        if not g["complete"]:
            lines.append(f"| {g['variant']} | (cells missing) | | | | | | |")
            continue
        lines.append(
            f"| {g['variant']} | {g['worst_comm_optimality']:.2%} | {mark[g['comm_optimality']]} | "
            f"{mark[g['transport_return']]} | {mark[g['collision_rate']]} | {mark[g['ho_below_a3_vmax']]} | "
            f"{mark[g['every_cell']]} | **{'reached' if g['reached'] else 'not reached'}** |"
        )
    per_seed = []
    for v in variants:
        checked, misses = by_cell[v.name]
        if checked:
            missed = "".join(f"; {n} BSs, seed {seed}: {', '.join(w)}" for (n, seed), w in misses.items())
            per_seed.append(f"- {v.name}: {checked - len(misses)} of {checked} cells meet every mark{missed}")
    if per_seed:
        lines += [
            "",
            "Cell by cell (the same marks per seed; the HO rate against A3@vmax's with the same seed):",
            "",
        ]
        lines += per_seed
    lines += [
        "",
        "## Measured values (evaluation; IQM over seeds, 95% CI)",
        "",
        ORACLE_NOTE,
        "",
        *_table(results, groups, budget.n_bs_values),
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{p.stem}](figures/{p.name})" for p in figures if p.suffix == ".png"]
    path = atomic_write_text(out_dir / "REPORT.md", "\n".join(lines) + "\n")
    return path, rows, goals


def _panels(groups: Sequence[str]) -> tuple[Panel, ...]:
    series = tuple(Series(g.replace("a3@vmax", "A3@vmax").replace("sdb", "SDB").replace("a3", "A3"), g,
                          TARGET_SPEED, 0) for g in groups)  # fmt: skip
    return (
        Panel(
            "study_comm_optimality",
            "comm optimality per variant (evaluation; oracle = 1)",
            "by_n_bs",
            OPTIMALITY,
            YLABEL[OPTIMALITY],
            series,
            hline=1.0,
            hline_label="the oracle: the best association",
        ),
        Panel(
            "study_ho_rate",
            "HO rate per variant, with its floor (evaluation)",
            "by_n_bs",
            HO,
            YLABEL[HO],
            series,
            floor_metric="min_ho_rate",
        ),
    )


def run_study(
    out_dir: str | Path,
    variants: Sequence[Variant],
    budget: Budget = BUDGETS["study"]["quick"],
    bdqn: Sequence[str] = (),
    executor: Executor | None = None,
    run_cell: RunCell = train_and_evaluate,
    progress: bool = True,
    command: str = "skylane study ablations",
    retry_failed: bool = False,
    report_only: bool = False,
    population: bool = False,
    stacked: bool | None = None,
    base: SkylaneConfig | None = None,
) -> tuple[SweepReport, Path]:
    """Run (or resume) the study's cells under ``out_dir``, then write REPORT.md, the figures and summary.json;
    ``report_only``: run nothing, report on the cells finished so far (REPORT.md then says how many);
    ``population``, ``stacked``: train the learned cells as populations (:func:`~skylane.experiments.sweep.run_sweep`);
    ``base``: the scenario every cell starts from, the variants' overrides on top and the rules under it (default:
    the paper's; e.g. the spatially consistent channel)."""
    start = time.perf_counter()
    out_dir = Path(out_dir)
    cells = study_cells(variants, budget, bdqn, base)
    changed = changed_from_defaults(base.to_dict()) if base is not None else ""
    with ResultStore(out_dir).writing(report_only):
        return _study(
            out_dir, cells, variants, budget, bdqn, executor, run_cell, progress, command, retry_failed, start,
            report_only, population, stacked, changed,
        )  # fmt: skip


def _study(
    out_dir,
    cells,
    variants,
    budget,
    bdqn,
    executor,
    run_cell,
    progress,
    command,
    retry_failed,
    start,
    report_only,
    population,
    stacked,
    changed,
):
    from skylane.paper.figures import write_panels

    if report_only:
        sweep = recorded_sweep(cells, out_dir)
    else:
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
    results = study_results(out_dir)
    groups = [v.name for v in variants] + [f"bdqn:{name}" for name in bdqn] + list(RULES)
    figures = write_panels(results, _panels(groups), out_dir / "figures", budget.n_bs_values)
    meta = {
        **provenance(command, out_dir),
        "budget": budget.record(),
        "variants": {v.name: {"doc": v.doc, "overrides": v.overrides} for v in variants},
        **(
            {"base_changed": changed} if changed else {}
        ),  # the paper-faithful studies' records stay as they were
        "cells": len(cells),
        "cells_done": len(sweep.ran) + len(sweep.skipped),
        "cells_failed": len(sweep.failed),
        "cells_damaged": sweep.damaged,
        "cell_commits": cell_commits(out_dir, cells),
        "cell_compute_s": compute_seconds(out_dir, cells),
        "wall_s": time.perf_counter() - start,
    }
    report, rows, goals = write_study_report(out_dir, results, variants, budget, meta, groups, figures)
    write_json(out_dir / "summary.json", rows)
    write_json(out_dir / "study.json", {**meta, "goal": goals})
    return sweep, report
