"""``DIR/REPORT.md``: the scenario, the budget and provenance, then one row per claim of the paper (docs/MODEL.md
section 9) with the paper's figure, skylane's measurement with its 95% bootstrap interval, and a verdict.

The verdict rules are ``VERDICT_RULES`` (printed in every report).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from skylane.experiments.results import BOUND_METRICS, BOUND_PROXY, Results
from skylane.experiments.stats import Interval, derived_interval
from skylane.files import atomic_write_text
from skylane.paper.budget import N_BS

__all__ = [
    "FAILS",
    "HOLDS",
    "INCONCLUSIVE",
    "METRICS",
    "ORACLE_NOTE",
    "Claim",
    "Comparison",
    "changed_from_defaults",
    "combine",
    "commits_note",
    "damaged_note",
    "derived_interval",
    "evaluate_claims",
    "fmt_seconds",
    "md_cell",
    "metric_cell",
    "metric_header",
    "oracle_mark",
    "verdict_below",
    "verdict_matches",
    "verdict_positive",
    "verdict_within",
    "write_report",
]

HOLDS, FAILS, INCONCLUSIVE = "holds", "does not hold", "inconclusive at this budget"
MIN_SEEDS = 3
FLAT_BAND = 0.05  # "stays the same": within +-5% relative change over the BS range

VERDICT_RULES = """\
Every quantity is a function of across-seed aggregates (the interquartile mean, IQM, of per-seed values; the
mean for fewer than 4 seeds); its 95% interval is the percentile interval of the same function over 4000
bootstrap resamples of the seeds (paired across groups whose seeds line up: every algorithm with seed s is
evaluated on the same episodes). The verdict depends on the interval alone:

- direction ("A beats B", "falls", "peaks": a quantity claimed > 0): **holds** if the whole interval is > 0,
  **does not hold** if it is <= 0, otherwise inconclusive;
- bound ("below 1%"): holds if the interval's upper end is below the bound, does not hold if its lower end
  is at or above it, otherwise inconclusive;
- "stays" (no trend): holds if the interval lies inside +-{flat:.0%} relative change over the BS range, does
  not hold if it lies wholly outside, otherwise inconclusive;
- magnitude (the paper's "+16.7%"): holds if the paper's value is inside the interval and the interval
  excludes 0, does not hold if the paper's value is outside the interval, otherwise inconclusive;
- fewer than {min_seeds} seeds in a group: inconclusive (a percentile bootstrap over 1-2 seeds cannot be
  wider than their range);
- a claim made of several comparisons holds if all of them hold, does not hold if any does not, otherwise it
  is inconclusive."""


def _enough(ci: Interval) -> bool:
    return ci.n >= MIN_SEEDS and bool(np.isfinite([ci.point, ci.lo, ci.hi]).all())


def verdict_positive(ci: Interval) -> str:
    """The claimed quantity is > 0."""
    if not _enough(ci):
        return INCONCLUSIVE
    if ci.lo > 0:
        return HOLDS
    if ci.hi <= 0:
        return FAILS
    return INCONCLUSIVE


def verdict_below(ci: Interval, bound: float) -> str:
    """The claimed quantity is below ``bound``."""
    if not _enough(ci):
        return INCONCLUSIVE
    if ci.hi < bound:
        return HOLDS
    if ci.lo >= bound:
        return FAILS
    return INCONCLUSIVE


def verdict_within(ci: Interval, lo: float, hi: float) -> str:
    """The claimed quantity lies in [lo, hi] ("stays the same")."""
    if not _enough(ci):
        return INCONCLUSIVE
    if lo <= ci.lo and ci.hi <= hi:
        return HOLDS
    if ci.hi < lo or ci.lo > hi:
        return FAILS
    return INCONCLUSIVE


def verdict_matches(ci: Interval, paper: float) -> str:
    """The quantity equals the paper's value ``paper`` (a relative improvement, so its sign must be
    established)."""
    if not _enough(ci):
        return INCONCLUSIVE
    if not ci.lo <= paper <= ci.hi:
        return FAILS
    if ci.lo > 0 or ci.hi < 0:
        return HOLDS
    return INCONCLUSIVE


def combine(verdicts: Sequence[str]) -> str:
    if verdicts and all(v == HOLDS for v in verdicts):
        return HOLDS
    if any(v == FAILS for v in verdicts):
        return FAILS
    return INCONCLUSIVE


@dataclass(frozen=True)
class Comparison:
    label: str
    interval: Interval
    verdict: str
    scale: float = 1.0  # display: 100 for percentages
    unit: str = ""

    @property
    def measured(self) -> str:
        return self.interval.format(self.scale, 3, self.unit)


@dataclass(frozen=True)
class Claim:
    number: int
    text: str
    figure: str
    paper: str
    measure: str  # what skylane measures, in words
    comparisons: tuple[Comparison, ...]

    @property
    def verdict(self) -> str:
        return combine([c.verdict for c in self.comparisons])


def _relative(a, b):
    return (a - b) / np.abs(b)


def _relative_drop(a, b):
    """How much lower ``a`` is than ``b``, relative to ``b`` (the paper's "10.9% lower HO rate")."""
    return (b - a) / np.abs(b)


def _slope_change(x: np.ndarray) -> Callable[..., np.ndarray]:
    """Relative change across the BS range by least squares: slope * (x_max - x_min) / mean(y)."""
    xc = x - x.mean()

    def fn(*ys):
        y = np.stack(ys, axis=-1)
        slope = (y * xc).sum(axis=-1) / (xc**2).sum()
        return slope * (x.max() - x.min()) / np.abs(y.mean(axis=-1))

    return fn


def evaluate_claims(results: Results, n_bs_values: Sequence[int] = N_BS) -> list[Claim]:
    """The paper's claims (docs/MODEL.md section 9), each measured on ``results`` and given a verdict."""
    ev, late = results.eval_values, results.late_train_values
    claims: list[Claim] = []

    comps = []
    for v in (10.0, 20.0):
        ci = derived_interval(lambda a: a, [late("ho_rate", "bddqn", v, 15)])
        comps.append(Comparison(f"BDDQN v={v:g}", ci, verdict_below(ci, 0.01), 100, "%"))
    claims.append(
        Claim(
            1,
            "BDDQN's HO rate converges below 1% after about 1000 episodes",
            "Fig. 3(c)",
            "< 1% after ~1000 of 2000 episodes",
            "HO rate over the second half of training (IQM over seeds). Training acts epsilon-greedily with an "
            "independent epsilon per branch (eps_end = 0.05): a random candidate BS in 5% of the slots, most of "
            "them a handover and the greedy choice one slot later often another, so exploration alone keeps this "
            "curve at several percent; compare Fig. 4(c), the greedy policy's HO rate",
            tuple(comps),
        )
    )

    comps = []
    for algo, name in (("bdqn", "BDQN"), ("bddqn", "BDDQN")):
        ci = derived_interval(np.subtract, [late("transport_return", algo, v, 15) for v in (10.0, 20.0)])
        comps.append(Comparison(f"{name}: v=10 minus v=20", ci, verdict_positive(ci)))
    claims.append(
        Claim(
            2,
            "The transport reward falls as the target speed rises",
            "Fig. 3(a)",
            "lower at v = 20 than at v = 10",
            "transport return over the second half of training, v=10 minus v=20",
            tuple(comps),
        )
    )

    comps = []
    for algo, name in (("bdqn", "BDQN"), ("bddqn", "BDDQN")):
        for other, oname in (("ddqn", "DDQN"), ("sdb", "SDB")):
            for metric, short, fn in (
                ("transport_return", "transport", _relative),
                ("comm_return", "comm", _relative),
                ("ho_rate", "HO rate lower", _relative_drop),
            ):
                ci = derived_interval(fn, [ev(metric, algo, 10.0, 15), ev(metric, other, 10.0, 15)])
                comps.append(Comparison(f"{name} vs {oname}: {short}", ci, verdict_positive(ci), 100, "%"))
    claims.append(
        Claim(
            3,
            "BDDQN and BDQN beat DDQN and SDB on all three metrics at v = 10",
            "Fig. 4",
            "better on transport, communication and HO rate",
            "relative improvement of the evaluation means (IQM over seeds)",
            tuple(comps),
        )
    )

    comps = []
    for metric, short, fn, paper in (
        ("transport_return", "transport", _relative, 0.167),
        ("comm_return", "comm", _relative, 0.234),
        ("ho_rate", "HO rate lower", _relative_drop, 0.109),
    ):
        ci = derived_interval(fn, [ev(metric, "bddqn", 10.0, 15), ev(metric, "sdb", 10.0, 15)])
        comps.append(
            Comparison(f"BDDQN vs SDB: {short} (paper {paper:.1%})", ci, verdict_matches(ci, paper), 100, "%")
        )
    claims.append(
        Claim(
            4,
            "BDDQN vs SDB at v = 10: +16.7% transport, +23.4% communication, 10.9% lower HO rate",
            "Fig. 4",
            "+16.7% / +23.4% / -10.9%",
            "relative difference of the evaluation means; the paper's value inside the 95% CI",
            tuple(comps),
        )
    )

    x = np.asarray(n_bs_values, dtype=np.float64)
    change = _slope_change(x)
    comps = []
    for algo, name in (("bdqn", "BDQN"), ("bddqn", "BDDQN")):
        ci = derived_interval(
            lambda *ys: -change(*ys), [ev("transport_return", algo, 10.0, n) for n in n_bs_values]
        )
        comps.append(
            Comparison(
                f"{name}: fall over {n_bs_values[0]}-{n_bs_values[-1]} BSs",
                ci,
                verdict_positive(ci),
                100,
                "%",
            )
        )
    ci = derived_interval(change, [ev("transport_return", "sdb", 10.0, n) for n in n_bs_values])
    comps.append(
        Comparison(
            f"SDB: change over {n_bs_values[0]}-{n_bs_values[-1]} BSs (within +-5%)",
            ci,
            verdict_within(ci, -FLAT_BAND, FLAT_BAND),
            100,
            "%",
        )
    )
    claims.append(
        Claim(
            5,
            "With more BSs the learned transport reward falls while SDB's stays",
            "Fig. 5(a)",
            "BDQN/BDDQN fall, SDB flat",
            "least-squares relative change of the evaluation transport return across the BS counts",
            tuple(comps),
        )
    )

    comps = []
    others = [n for n in n_bs_values if n != 15]
    if 15 in n_bs_values and others:
        for algo, name in (("bdqn", "BDQN"), ("bddqn", "BDDQN")):
            groups = [ev("comm_return", algo, 10.0, 15)] + [ev("comm_return", algo, 10.0, n) for n in others]
            ci = derived_interval(lambda y15, *ys: y15 - np.max(np.stack(ys), axis=0), groups)
            comps.append(Comparison(f"{name}: 15 BSs minus the best other", ci, verdict_positive(ci)))
    claims.append(
        Claim(
            6,
            "The communication reward peaks at 15 BSs",
            "Fig. 5(b)",
            "maximum at 15 BSs",
            "evaluation communication return at 15 BSs minus the highest at another BS count",
            tuple(comps),
        )
    )

    ci = derived_interval(np.subtract, [late("ho_rate", "bddqn", 10.0, n) for n in (5, 15)])
    claims.append(
        Claim(
            7,
            "BDDQN's HO rate with 5 BSs is above that with 15",
            "Fig. 5(c)",
            "higher with 5 BSs",
            "HO rate over the second half of training, 5 BSs minus 15 BSs",
            (Comparison("BDDQN: 5 minus 15 BSs", ci, verdict_positive(ci), 100, " pp"),),
        )
    )
    return claims


def md_cell(text: str) -> str:
    return text.replace("|", "\\|")


def fmt_seconds(seconds: float) -> str:
    seconds = float(seconds or 0.0)
    return f"{seconds:.0f} s ({seconds / 60:.1f} min)" if seconds < 7200 else f"{seconds / 3600:.2f} h"


# How each metric reads in the reports' tables (the reproduction's and the study's): its column name, the scale and
# the unit it is shown in. Every share (of the optimum, of UAV-slots, of UAVs) is in percent.
METRICS: dict[str, tuple[str, float, str]] = {
    "transport_return": ("transport return", 1.0, ""),
    "comm_return": ("comm return", 1.0, ""),
    "comm_optimality": ("comm optimality", 100.0, "%"),
    "comm_optimality_episode": ("comm opt. (episode)", 100.0, "%"),
    "ho_rate": ("HO rate", 100.0, "%"),
    "min_ho_rate": ("HO floor", 100.0, "%"),
    "collision_rate": ("collisions / UAV", 100.0, "%"),
    "outage": ("outage", 100.0, "%"),
}
# the columns of the reproduction's table of measured values
VALUE_COLUMNS = (
    "transport_return",
    "comm_return",
    "comm_optimality",
    "ho_rate",
    "min_ho_rate",
    "collision_rate",
    "outage",
)


def metric_header(columns: Sequence[str]) -> str:
    """The column names of ``columns`` (METRICS), as the cells of a Markdown header row."""
    return " | ".join(METRICS[m][0] for m in columns)


def metric_cell(ci: Interval, metric: str) -> str:
    """``ci`` of ``metric`` as a table shows it (METRICS: scale, unit; three significant digits)."""
    _, scale, unit = METRICS[metric]
    return ci.format(scale, 3, unit)


def oracle_mark(exactness: str) -> str:
    """Beside a comm optimality: whether its oracle is exact (results.Results.oracle_exactness)."""
    return f" ({exactness})" if exactness else ""


ORACLE_NOTE = (
    "Beside each comm optimality, (exact) or (not exact): whether skylane.oracle's optimum is exact in every "
    "episode (`oracle_exact`). Not exact where a BS can overflow its quota: comm optimality is then taken against "
    "skylane.oracle.comm_bracket's certified upper bound (`comm_upper`, the gap to its feasible lower bound in "
    "`comm_gap`); and under association.exit_hysteresis_db > 0 the optimum is neither a bound nor exact (the "
    "candidate sets then depend on the policy's own serving history), so a share above 100% is possible."
)


def values_table(results: Results) -> list[str]:
    """Markdown rows: every (algorithm, v, BSs) evaluated, with the IQM over seeds and 95% CI of each metric (a bound
    taken on another policy's trajectories is marked with a dagger, see results.Results.bound_values)."""
    table = results.eval
    if not table:
        return []
    groups = sorted(
        {
            (str(a), float(v), int(n))
            for a, v, n in zip(table["algo"], table["target_speed"], table["n_bs"], strict=True)
        }
    )
    header = "| algorithm | v (m/s) | BSs | seeds | " + metric_header(VALUE_COLUMNS) + " |"
    lines = [header, "|---" * (4 + len(VALUE_COLUMNS)) + "|"]
    for algo, v, n in groups:
        cells = []
        seeds = 0
        for metric in VALUE_COLUMNS:
            source = "own"
            if metric in BOUND_METRICS:
                values, source = results.bound_values(metric, algo, v, n)
            else:
                values = results.eval_values(metric, algo, v, n)
            ci = derived_interval(lambda a: a, [values])
            seeds = max(seeds, ci.n if metric not in BOUND_METRICS else 0)
            cells.append(metric_cell(ci, metric) + (" †" if source != "own" and ci.n else ""))
            if metric == "comm_optimality" and ci.n:
                cells[-1] += oracle_mark(results.oracle_exactness(algo, v, n))
        lines.append(f"| {algo} | {v:g} | {n} | {seeds} | " + " | ".join(cells) + " |")
    return lines


def render_report(
    claims: Sequence[Claim],
    meta: dict[str, Any],
    scenario: dict[str, Any],
    figures: Sequence[str],
    values: Sequence[str] = (),
    feasible: Sequence[Any] = (),
) -> str:
    """The Markdown text of REPORT.md (``values``: the rows of :func:`values_table`; ``feasible``: one
    skylane.paper.feasibility.Feasibility per claim)."""
    budget = meta.get("budget", {})
    lines = [
        "# skylane reproduction of Yan et al. 2023 (Figs. 3-5)",
        "",
        f"Command: `{meta.get('command', '')}`  ",
        f"skylane {meta.get('skylane', '')}, commit `{meta.get('commit', 'unknown')}`  ",
        f"Machine: {meta.get('machine', '')}, Python {meta.get('python', '')}  ",
        "Bit-identical results hold on the same CPU model only: the learner's floating-point rounding (PyTorch's CPU "
        "kernels) differs between CPU models and vendors, so another machine reproduces the statistics, not the "
        "bits; a verdict whose interval touches its bound can flip (the quick budget's claims 2 and 5 did, between "
        "an Intel and an AMD host).  ",
        f"Wall time: {fmt_seconds(meta.get('wall_s', 0.0))} for this invocation "
        f"(sweep {fmt_seconds(meta.get('sweep_wall_s'))}){_total_wall(meta)}; the cells' own compute time adds "
        f"up to {fmt_seconds(meta.get('cell_compute_s', 0.0))}.",
        "",
        *_partial_banner(meta),
        "## Scenario and budget",
        "",
        "| | |",
        "|---|---|",
    ]
    for key, value in scenario.items():
        lines.append(f"| {key} | {value} |")
    lines += [
        f"| budget | `{budget.get('name', '')}`: {budget.get('episodes')} training episodes per learned "
        f"cell, {budget.get('seeds')} seeds, {budget.get('eval_episodes')} evaluation episodes per cell "
        f"(greedy policy, seeds never used in training), curves smoothed over {budget.get('smooth_window')} "
        "episodes; Fig. 5 at {} BSs |".format(", ".join(str(n) for n in budget.get("n_bs_values", ()))),
        f"| cells | {_cells_line(meta)}{commits_note(meta)} |",
        "",
        "## Claims",
        "",
        "| # | claim | paper | skylane (IQM over seeds, 95% bootstrap CI) | verdict |",
        "|---|---|---|---|---|",
    ]
    for c in claims:
        measured = "<br>".join(f"{x.label}: {x.measured} — {x.verdict}" for x in c.comparisons) or "no data"
        lines.append(
            f"| {c.number} | {md_cell(c.text)} ({c.figure}) | {md_cell(c.paper)} | {md_cell(measured)} | "
            f"**{c.verdict}** |"
        )
    lines += ["", "What each claim measures:", ""]
    lines += [f"{c.number}. {c.measure}." for c in claims]
    if feasible:
        text = {c.number: c.text for c in claims}
        lines += [
            "",
            "## What the model allows (skylane.oracle's bounds)",
            "",
            "A claim can fail because no policy could show it in this model, or because the learner falls short of "
            "what the model allows. skylane.oracle solves the association part exactly on the trajectories each "
            "policy flew (no BS can overflow with 5 UAVs and a quota of 5): `comm_oracle` is the best comm return "
            "of any association, `comm_optimality` a policy's share of it, `min_ho_rate` the fewest handovers that "
            "keep every UAV served whenever it has a candidate.",
            "",
            "| # | claim | in this model | why (IQM over seeds, 95% CI) |",
            "|---|---|---|---|",
        ]
        for f in feasible:
            lines.append(
                f"| {f.number} | {md_cell(text.get(f.number, ''))} | **{f.verdict}** | {md_cell(f.why)} |"
            )
    if values:
        lines += [
            "",
            "## Measured values (greedy policies on evaluation episodes; IQM over seeds, 95% CI)",
            "",
            f"comm optimality and HO floor are skylane.oracle's bounds; † marks a bound taken on {BOUND_PROXY}'s "
            "trajectories in the same episodes (the learned agents' speed), for cells evaluated before the bounds "
            "existed. " + ORACLE_NOTE,
            "",
        ]
        lines += list(values)
    lines += [
        "",
        "## Verdict rules",
        "",
        *VERDICT_RULES.format(flat=FLAT_BAND, min_seeds=MIN_SEEDS).splitlines(),
        "",
        "A claim that does not hold is a finding about this simulator and budget, not a bug tuned away.",
        "",
        "## Figures",
        "",
        "Learning curves (Figs. 3 and 5(c)): each seed's per-episode metric smoothed by a trailing moving average "
        f"of {budget.get('smooth_window')} episodes; the line is the IQM across seeds, the band its 95% "
        "bootstrap interval. Bars (Figs. 4, 5(a), 5(b)): per seed, the mean over its evaluation episodes; the bar "
        "is the IQM across seeds, the error bar its 95% bootstrap interval, the dots the individual seeds.",
        "",
    ]
    for path in figures:
        if path.endswith(".png") and not path.endswith("overview.png"):
            lines.append(f"- [{Path(path).stem}]({path}) ([pdf]({path[:-4]}.pdf))")
    if any(p.endswith("overview.png") for p in figures):
        lines += ["", "![all panels](figures/overview.png)"]
    failed = meta.get("failed_cells") or []
    if failed:
        lines += ["", "## Failed cells", ""] + [f"- `{f}`" for f in failed]
    return "\n".join(lines) + "\n"


def changed_from_defaults(config_dict: dict[str, Any]) -> str:
    """The base config's values that differ from skylane's defaults (a ``--variant``'s overrides), in words; "" for
    the paper-faithful defaults, whose reports keep their rows."""
    from skylane.config import SkylaneConfig, flat_table, from_dict
    from skylane.experiments.grid import joint_learner_base

    default = flat_table(SkylaneConfig().to_dict())
    changed = {k: v for k, v in flat_table(config_dict).items() if k in default and default[k] != v}
    text = ", ".join(f"{k} = {v}" for k, v in changed.items())
    base = from_dict(SkylaneConfig, config_dict)
    if joint_learner_base(base) is not base:  # DDQN's cells take another base (see there)
        text += (
            "; DDQN, which has no branches, learns the summed reward with one value and reward.comm_scale = 1"
        )
    return text


def _scenario(config_dict: dict[str, Any]) -> dict[str, Any]:
    c = config_dict
    area = f"{c['area']['width_m']:g} m x {c['area']['height_m']:g} m"
    changed = changed_from_defaults(c)
    return {
        **({"changed from the defaults": changed} if changed else {}),
        "area": f"{area}, BSs re-drawn uniformly at every reset" if c["bs"]["layout"] == "random" else area,
        "UAVs": f"{c['uavs']['n_uavs']} controlled on {c['highway']['lanes_count']} lanes at "
        f"{c['highway']['altitude_m']:g} m, target speeds {c['uavs']['target_speeds']} m/s",
        "channel": f"3GPP TR 36.777 {c['radio']['scenario']}, {c['radio']['fc_ghz']:g} GHz, path loss "
        f"'{c['radio']['pathloss']}', P_T {c['radio']['tx_power_dbm']:g} dBm, "
        f"h_BS {c['radio']['h_bs_m']:g} m",
        "association": f"n_rf {c['association']['n_rf']}, quota {c['association']['quota']}, "
        f"gamma_th {c['association']['gamma_th_db']:g} dB, HO penalty {c['association']['ho_penalty']:g}",
        "episode": f"{c['episode']['duration']} slots of 1/{c['episode']['policy_frequency']} s",
        "learner": ", ".join(
            f"{k} {c['agent'].get('dqn', c['agent'])[k]}"  # [agent.dqn], or the flat layout of older reports
            for k in (
                "lr",
                "gamma",
                "batch_size",
                "buffer_size",
                "learning_starts",
                "target_update",
                "dueling",
            )
        ),
    }


def _total_wall(meta: dict[str, Any]) -> str:
    """The sweeps' wall time over every invocation, where the run was resumed (or looked at part-way)."""
    n = meta.get("invocations", 0)
    if n <= 1 and meta.get("sweep_wall_total_s", 0.0) <= meta.get("sweep_wall_s", 0.0) + 1.0:
        return ""
    total = fmt_seconds(meta.get("sweep_wall_total_s"))
    runs = "the sweep that ran it" if n == 1 else f"the sweeps of all {n} invocations that ran it"
    return f"; {runs} took {total} (`invocations.json`: each, with its machine)"


def _partial_banner(meta: dict[str, Any]) -> list[str]:
    total, done = meta.get("cells"), meta.get("cells_done", meta.get("cells"))
    if done == total:
        return []
    return [
        f"> **Partial report**: {done} of {total} cells are done; the others have not run yet (or failed). "
        f"Every number below is over the finished cells only, and a claim whose groups have fewer than "
        f"{MIN_SEEDS} seeds is inconclusive. Re-running the reproduction (without `--report-only`; with "
        "`--retry-failed` for failed cells) goes on from where it stopped.",
        "",
    ]


def _cells_line(meta: dict[str, Any]) -> str:
    total, failed = meta.get("cells"), meta.get("cells_failed", 0)
    done = meta.get("cells_done", total)
    if done == total:
        return f"{total} ({failed} failed)"
    return (
        f"{total}, of which {done} done and {failed} failed: **a partial report**, the other "
        f"{total - done - failed} cells have not run yet"
    ) + damaged_note(meta)


def commits_note(meta: dict[str, Any]) -> str:
    """Which commits of skylane the finished cells come from (their result.json's ``commit``; cells written before
    skylane recorded it count as "not recorded"); empty where no cell records one, as in every older folder."""
    commits = meta.get("cell_commits") or {}
    if set(commits) <= {""}:
        return ""
    parts = [
        f"`{c[:12]}{' (with uncommitted changes)' if 'uncommitted' in c else ''}` ({n})"
        if c
        else f"not recorded ({n})"
        for c, n in sorted(commits.items(), key=lambda kv: -kv[1])
    ]
    return f"; the cells come from commit{'s' if len(parts) > 1 else ''} {', '.join(parts)}"


def damaged_note(meta: dict[str, Any]) -> str:
    """The cells found damaged (files missing or not matching their checksums), counted as not done."""
    damaged = meta.get("cells_damaged") or []
    if not damaged:
        return ""
    return f" ({len(damaged)} of them damaged, reported as missing: {'; '.join(map(md_cell, damaged))})"


def write_report(
    out_dir: str | Path,
    results: Results,
    budget: Any,
    figures: Sequence[Path],
    meta: dict[str, Any],
    config_dict: dict[str, Any] | None = None,
) -> Path:
    """Evaluate the claims on ``results`` and write ``out_dir/REPORT.md`` (figure links relative to it)."""
    from skylane.config import SkylaneConfig

    out_dir = Path(out_dir)
    from skylane.paper.feasibility import feasibility

    claims = evaluate_claims(results, budget.n_bs_values)
    rel = [str(Path(p).resolve().relative_to(out_dir.resolve())) for p in figures]
    scenario = _scenario(config_dict or SkylaneConfig().to_dict())
    text = render_report(
        claims, meta, scenario, rel, values_table(results), feasibility(results, budget.n_bs_values)
    )
    return atomic_write_text(out_dir / "REPORT.md", text)
