"""Across-seed statistics: the interquartile mean and 95% percentile bootstrap intervals (seeded, vectorised).

The unit of replication is the seed (one training run, or for a baseline one set of evaluation episodes): a
cell's per-episode rows are first reduced to one number per seed, and only those numbers are resampled, so an
interval says how much the result would move with other training runs, not with more evaluation episodes.

Statistics: ``"mean"`` or ``"iqm"``, the interquartile mean of Agarwal et al. 2021 ("Deep RL at the edge of
the statistical precipice"; ``scipy.stats.trim_mean(x, 0.25)``): sort, drop ``floor(n / 4)`` values at each
end, average the rest. It equals the mean for fewer than 4 seeds and ignores one diverged seed out of 4-7.

Bootstrap: percentile intervals (Efron & Tibshirani 1993, ch. 13) from ``n_boot`` resamples of the seeds drawn
by ``numpy.random.default_rng(seed)``; the same ``seed`` and sample size give the same resample indices, so
two groups whose seeds line up (every algorithm with seed s is evaluated on the same episodes) are resampled
in pairs. With few seeds the percentile interval is too narrow (it cannot be wider than the range of the
seeds); the verdict rules of the report therefore also demand a minimum number of seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from skylane.experiments.results import SeedValues

__all__ = [
    "Interval",
    "aggregate",
    "bootstrap_band",
    "bootstrap_ci",
    "bootstrap_replicates",
    "derived_interval",
    "iqm",
    "moving_average",
    "percentile_interval",
]

LEVEL = 0.95
N_BOOT = 4000
_CHUNK_ELEMENTS = 4_000_000  # resampled values held at once (32 MB of float64)
STATISTIC = "iqm"  # the across-seed statistic of the claims (skylane.paper.report) and their feasibility


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean along ``axis``: the mean after dropping ``floor(n / 4)`` sorted values at each
    end."""
    x = np.sort(np.asarray(x, dtype=np.float64), axis=axis)
    n = x.shape[axis]
    cut = n // 4
    return np.take(x, np.arange(cut, n - cut), axis=axis).mean(axis=axis)


_STATISTICS: dict[str, Callable[..., np.ndarray]] = {"mean": np.mean, "iqm": iqm}


def aggregate(x: np.ndarray, statistic: str = "iqm", axis: int = -1) -> np.ndarray:
    """``statistic`` ("mean" or "iqm") of ``x`` along ``axis``."""
    try:
        fn = _STATISTICS[statistic]
    except KeyError:
        raise ValueError(f"statistic {statistic!r} is unknown: allowed {', '.join(_STATISTICS)}") from None
    return fn(np.asarray(x, dtype=np.float64), axis=axis)


def bootstrap_replicates(
    x: np.ndarray, statistic: str = "iqm", n_boot: int = N_BOOT, seed: int = 0
) -> np.ndarray:
    """The statistic of ``n_boot`` resamples (with replacement) of the last axis of ``x`` [..., n] -> [n_boot,
    ...].

    All leading positions share the resample indices (a curve's episodes are resampled seed by seed,
    together).
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[-1]
    if n == 0:
        raise ValueError("cannot bootstrap an empty sample")
    idx = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
    chunk = max(1, _CHUNK_ELEMENTS // max(1, x.size))
    parts = [aggregate(x[..., idx[i : i + chunk]], statistic, axis=-1) for i in range(0, n_boot, chunk)]
    return np.moveaxis(np.concatenate(parts, axis=-1), -1, 0)


def percentile_interval(replicates: np.ndarray, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """The (1 - level) / 2 and (1 + level) / 2 percentiles of ``replicates`` along axis 0 (NaN replicates
    dropped)."""
    q = [(1 - level) / 2 * 100, (1 + level) / 2 * 100]
    lo, hi = np.nanpercentile(replicates, q, axis=0)
    return lo, hi


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap interval over ``n`` seeds."""

    point: float
    lo: float
    hi: float
    n: int

    def format(self, scale: float = 1.0, digits: int = 3, unit: str = "") -> str:
        p, lo, hi = (v * scale + 0.0 for v in (self.point, self.lo, self.hi))  # + 0.0: no "-0" in a report
        if not np.isfinite(p):
            return "n/a"
        return f"{p:.{digits}g}{unit} [{lo:.{digits}g}, {hi:.{digits}g}]"


def bootstrap_ci(
    x: np.ndarray, statistic: str = "iqm", level: float = LEVEL, n_boot: int = N_BOOT, seed: int = 0
) -> Interval:
    """Point ``statistic`` of the 1-D sample ``x`` with its ``level`` percentile bootstrap interval."""
    x = np.asarray(x, dtype=np.float64).ravel()
    point = float(aggregate(x, statistic))
    lo, hi = percentile_interval(bootstrap_replicates(x, statistic, n_boot, seed), level)
    return Interval(point, float(lo), float(hi), int(x.size))


def bootstrap_band(
    x: np.ndarray, statistic: str = "iqm", level: float = LEVEL, n_boot: int = N_BOOT, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pointwise statistic and interval of curves ``x`` [n_seeds, T] across seeds -> (point, lo, hi), each
    [T]."""
    x = np.asarray(x, dtype=np.float64)
    point = aggregate(x, statistic, axis=0)
    lo, hi = percentile_interval(bootstrap_replicates(x.T, statistic, n_boot, seed), level)
    return point, lo, hi


def derived_interval(fn: Callable[..., np.ndarray], groups: Sequence[SeedValues], seed: int = 0) -> Interval:
    """``fn`` of the groups' across-seed IQMs, with the percentile interval of ``fn`` over bootstrap
    replicates.

    The same bootstrap seed for every group: groups with the same seeds are resampled seed for seed (paired).
    """
    n = min((len(g.values) for g in groups), default=0)
    if n == 0:
        return Interval(np.nan, np.nan, np.nan, 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        point = float(fn(*(aggregate(g.values, STATISTIC) for g in groups)))
        reps = fn(*(bootstrap_replicates(g.values, STATISTIC, seed=seed) for g in groups))
    lo, hi = percentile_interval(np.where(np.isfinite(reps), reps, np.nan))
    return Interval(point, float(lo), float(hi), n)


def moving_average(x: np.ndarray, window: int, axis: int = -1) -> np.ndarray:
    """Trailing moving average: entry t is the mean of entries max(0, t - window + 1) .. t (fewer at the
    start, so the curve starts at the first episode's value instead of being pulled towards zero)."""
    if window < 1:
        raise ValueError(f"window = {window} is invalid: allowed >= 1")
    x = np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1)
    csum = np.cumsum(x, axis=-1)
    shifted = np.zeros_like(csum)
    shifted[..., window:] = csum[..., :-window]
    count = np.minimum(np.arange(1, x.shape[-1] + 1), window)
    return np.moveaxis((csum - shifted) / count, -1, axis)
