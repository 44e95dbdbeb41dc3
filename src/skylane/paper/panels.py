"""What a figure of an experiment is made of: :class:`Series` (an algorithm at a speed and BS count), :class:`Panel`
(one plot of a metric over series) and :class:`Experiment` (the cells to run and the panels to draw), with the metric
names, their axis labels and the algorithms' display names.

A leaf of skylane.experiments: :mod:`.reproduce` and :mod:`.study` define their experiments with these, and
:mod:`.figures` draws them.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["COMM", "HO", "NAMES", "OPTIMALITY", "TRANSPORT", "YLABEL", "Experiment", "Panel", "Series"]


@dataclass(frozen=True)
class Series:
    """One line or bar group of a panel: an algorithm at a speed and BS count (``n_bs = 0``: the panel's
    axis)."""

    label: str
    algo: str
    target_speed: float
    n_bs: int = 15


@dataclass(frozen=True)
class Panel:
    """One figure panel. ``kind``: "curve" (training curves), "bars" (one bar per series, evaluation) or
    "by_n_bs" (grouped bars over the budget's BS counts, evaluation)."""

    name: str
    title: str
    kind: str
    metric: str
    ylabel: str
    series: tuple[Series, ...]
    hline: float | None = None
    hline_label: str = "the paper's bound"
    floor_metric: str | None = None  # "by_n_bs": each bar's floor (e.g. min_ho_rate), drawn as a tick


@dataclass(frozen=True)
class Experiment:
    name: str
    caption: str
    algos: tuple[str, ...]
    target_speeds: tuple[float, ...]
    n_bs: tuple[int, ...]
    panels: tuple[Panel, ...]


TRANSPORT, COMM, HO, OPTIMALITY = "transport_return", "comm_return", "ho_rate", "comm_optimality"
YLABEL = {
    TRANSPORT: "transport return per UAV (sum of r_tran)",
    COMM: "communication return per UAV (sum of r_comm)",
    HO: "HO rate (handovers per UAV per slot)",
    OPTIMALITY: "comm return / oracle's (same trajectories)",
}
NAMES = {"bdqn": "BDQN", "bddqn": "BDDQN", "ddqn": "DDQN", "sdb": "SDB", "a3": "A3", "a3@vmax": "A3@vmax"}
