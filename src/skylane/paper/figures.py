"""One figure per paper panel (PNG and PDF, matplotlib's Agg backend), plus an overview of all panels.

What each kind of panel shows (the statistic is always taken across seeds, the unit of replication):

- learning curves ("curve"): each seed's per-episode metric is smoothed with a trailing moving average of
  ``window`` episodes (entry t = mean of episodes t - window + 1 .. t); the line is the interquartile mean
  (IQM) across seeds of the smoothed curves and the shaded band its 95% percentile bootstrap interval;
- bar charts ("bars", "by_n_bs"): each seed contributes the mean over its evaluation episodes (greedy policy,
  unseen episodes); the bar is the IQM across seeds, the error bar its 95% percentile bootstrap interval, and
  the dots are the individual seeds (so a disagreement between seeds is visible, not only summarised).

The IQM equals the mean for fewer than 4 seeds; with 5 seeds it is the mean of the middle 3, which is robust
to a single diverged training run.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from skylane.experiments.results import BOUND_METRICS, Results
from skylane.experiments.stats import bootstrap_band, bootstrap_ci, moving_average
from skylane.paper.panels import Experiment, Panel

__all__ = ["draw_panel", "write_figures"]

STATISTIC = "iqm"
COLORS = {
    "bdqn": "tab:blue",
    "bddqn": "tab:orange",
    "ddqn": "tab:green",
    "sdb": "tab:gray",
    "a3": "tab:red",
    "a3@vmax": "tab:purple",
}
STYLES = {10.0: "-", 20.0: "--"}
SINGLE_ALGO_COLORS = ("tab:red", "tab:purple", "tab:brown", "tab:olive")
# for groups without a colour of their own (a study's variants): none of them is a rule's (gray, red, purple)
PALETTE = (
    "tab:blue", "tab:orange", "tab:green", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "navy", "gold", "teal",
    "lime", "maroon", "darkkhaki", "slateblue", "black", "salmon",
)  # fmt: skip


def _pyplot():
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _no_data(ax, text: str = "no data") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="gray")


def _curve_panel(ax, results: Results, panel: Panel, window: int) -> None:
    drawn = False
    for k, s in enumerate(panel.series):
        seeds, curves = results.curves(panel.metric, s.algo, s.target_speed, s.n_bs)
        if curves.size == 0:
            continue
        smooth = moving_average(curves, window, axis=1)
        point, lo, hi = bootstrap_band(smooth, STATISTIC)
        x = np.arange(1, smooth.shape[1] + 1)
        if len({p.algo for p in panel.series}) > 1:  # colour = algorithm, line style = target speed
            color, style = COLORS.get(s.algo, "tab:purple"), STYLES.get(s.target_speed, "-")
        else:  # one algorithm: colours outside the algorithm palette, so no line reads as another algorithm
            color, style = SINGLE_ALGO_COLORS[k % len(SINGLE_ALGO_COLORS)], "-"
        ax.plot(
            x,
            point,
            style,
            color=color,
            label=f"{s.label} ({len(seeds)} seed{'' if len(seeds) == 1 else 's'})",
        )
        ax.fill_between(x, lo, hi, color=color, alpha=0.2, linewidth=0)
        drawn = True
    _hline(ax, panel)
    ax.set_xlabel(f"training episode (moving average over {window})")
    if drawn:
        ax.legend(fontsize=7)
    else:
        _no_data(ax)


def _hline(ax, panel: Panel) -> None:
    if panel.hline is not None:
        ax.axhline(panel.hline, color="k", lw=0.8, ls=":", label=f"{panel.hline:g} ({panel.hline_label})")


def _bars(
    ax,
    groups: Sequence[tuple[str, str, np.ndarray]],
    positions: np.ndarray,
    width: float,
    floors: Sequence[np.ndarray] | None = None,
    color: str | None = None,
) -> bool:
    """Bars with CIs and per-seed dots; ``floors`` (per group, per seed): a bound drawn as a black tick; ``color``:
    every bar's (default: the algorithm's)."""
    drawn = False
    for k, ((label, algo, values), x) in enumerate(zip(groups, positions, strict=True)):
        if floors is not None and floors[k].size:
            floor = bootstrap_ci(floors[k], STATISTIC).point
            ax.plot([x - width / 2, x + width / 2], [floor, floor], "k-", lw=2, zorder=3)
        if values.size == 0:
            continue
        ci = bootstrap_ci(values, STATISTIC)
        err = np.array([[ci.point - ci.lo], [ci.hi - ci.point]])
        ax.bar(x, ci.point, width, color=color or COLORS.get(algo, "tab:purple"), alpha=0.8, label=label)
        ax.errorbar(x, ci.point, yerr=err, color="k", capsize=3, lw=1)
        jitter = np.linspace(-width / 4, width / 4, values.size) if values.size > 1 else np.zeros(1)
        ax.plot(x + jitter, values, "k.", ms=3, alpha=0.6)
        drawn = True
    return drawn


def _bar_panel(ax, results: Results, panel: Panel) -> None:
    groups = [
        (s.label, s.algo, results.eval_values(panel.metric, s.algo, s.target_speed, s.n_bs).values)
        for s in panel.series
    ]
    x = np.arange(len(groups))
    if not _bars(ax, groups, x, 0.7):
        _no_data(ax)
    ax.set_xticks(x, [g[0] for g in groups])


def _values(results: Results, metric: str, s, n_bs: int) -> tuple[np.ndarray, str]:
    """Per-seed values of a series at ``n_bs``, and whose trajectories a bound was taken on ("own" otherwise)."""
    if metric in BOUND_METRICS:
        seed_values, source = results.bound_values(metric, s.algo, s.target_speed, n_bs)
        return seed_values.values, source
    return results.eval_values(metric, s.algo, s.target_speed, n_bs).values, "own"


def _by_n_bs_panel(ax, results: Results, panel: Panel, n_bs_values: Sequence[int]) -> None:
    width = 0.8 / len(panel.series)
    drawn = False
    borrowed: set[str] = set()
    for k, s in enumerate(panel.series):
        values, sources = zip(*(_values(results, panel.metric, s, n) for n in n_bs_values), strict=True)
        floors = None
        if panel.floor_metric:
            floors, floor_sources = zip(
                *(_values(results, panel.floor_metric, s, n) for n in n_bs_values), strict=True
            )
            sources += floor_sources
        borrowed |= {src for src in sources if src != "own"}
        label = s.label + (" †" if any(src != "own" for src in sources) else "")
        # one legend entry per series, on its first BS count with data (a partial run may lack the others)
        first = next((i for i, v in enumerate(values) if v.size), -1)
        groups = [(label if i == first else "_", s.algo, v) for i, v in enumerate(values)]
        x = np.arange(len(n_bs_values)) + (k - (len(panel.series) - 1) / 2) * width
        # an algorithm has its colour; other groups (a study's variants) take the palette's in series order
        color = COLORS.get(s.algo) or PALETTE[k % len(PALETTE)]
        drawn |= _bars(ax, groups, x, width, floors, color)
    if panel.floor_metric:
        ax.plot([], [], "k-", lw=2, label=f"{panel.floor_metric} (the floor on the same trajectories)")
    if borrowed:
        ax.plot([], [], " ", label=f"† bound on {', '.join(sorted(borrowed))} trajectories (same episodes)")
    _hline(ax, panel)
    ax.set_xticks(np.arange(len(n_bs_values)), [str(n) for n in n_bs_values])
    ax.set_xlabel("number of BSs")
    if drawn and len(panel.series) > 3:  # many series: the legend below the axes, where it hides no bar
        ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=2)
    elif drawn:
        ax.legend(fontsize=7)
    else:
        _no_data(ax)


def draw_panel(ax, results: Results, panel: Panel, window: int, n_bs_values: Sequence[int]) -> None:
    """Draw ``panel`` on the matplotlib axes ``ax``."""
    if panel.kind == "curve":
        _curve_panel(ax, results, panel, window)
    elif panel.kind == "bars":
        _bar_panel(ax, results, panel)
    elif panel.kind == "by_n_bs":
        _by_n_bs_panel(ax, results, panel, n_bs_values)
    else:
        raise ValueError(f"panel kind {panel.kind!r} is unknown: allowed curve, bars, by_n_bs")
    ax.set_title(panel.title, fontsize=9)
    ax.set_ylabel(panel.ylabel, fontsize=8)
    ax.grid(alpha=0.3)


def write_panels(
    results: Results,
    panels: Sequence[Panel],
    out_dir: str | Path,
    n_bs_values: Sequence[int],
    window: int = 1,
) -> list[Path]:
    """One PNG and one PDF per panel (no overview), ``n_bs_values`` for every "by_n_bs" panel."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for panel in panels:
        width = 3.0 + 0.45 * len(n_bs_values) * max(1, len(panel.series)) ** 0.5
        fig, ax = plt.subplots(figsize=(max(5.0, width), 4.0))
        draw_panel(ax, results, panel, window, n_bs_values)
        written += _save(fig, out_dir / panel.name)
        plt.close(fig)
    return written


def write_figures(
    results: Results, exps: Sequence[Experiment], out_dir: str | Path, window: int
) -> list[Path]:
    """One PNG and one PDF per panel, and ``overview.png`` / ``.pdf`` with every panel (3 per row)."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n_bs_of = {exp.name: exp.n_bs for exp in exps}
    written: list[Path] = []
    panels = [(exp.name, p) for exp in exps for p in exp.panels]
    for exp_name, panel in panels:
        fig, ax = plt.subplots(figsize=(5.0, 3.6))
        draw_panel(ax, results, panel, window, n_bs_of[exp_name])
        written += _save(fig, out_dir / panel.name)
        plt.close(fig)
    rows = (len(panels) + 2) // 3
    fig, axes = plt.subplots(rows, 3, figsize=(15, 3.8 * rows), squeeze=False)
    for ax, (exp_name, panel) in zip(axes.flat, panels, strict=False):  # the grid may have spare axes
        draw_panel(ax, results, panel, window, n_bs_of[exp_name])
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    written += _save(fig, out_dir / "overview")
    plt.close(fig)
    return written


def _save(fig, stem: Path) -> list[Path]:
    # one layout pass for both formats (constrained layout would redo it at every savefig)
    fig.tight_layout()
    paths = []
    for ext in ("png", "pdf"):
        path = stem.with_suffix(f".{ext}")
        tmp = path.with_name(f".{path.name}.tmp.{ext}")  # matplotlib picks the format from the suffix
        fig.savefig(tmp, dpi=130, bbox_inches="tight")  # "tight": a legend below the axes stays in the file
        tmp.replace(path)
        paths.append(path)
    return paths
