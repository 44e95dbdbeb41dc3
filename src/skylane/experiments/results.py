"""The tidy tables of a sweep as NumPy columns, and the per-seed reductions the figures and the claims use.

Reductions (one number or one curve per seed, the unit the bootstrap resamples):

- ``eval_values``: the mean of a metric over a cell's evaluation episodes (greedy policy, unseen episodes);
- ``late_train_values``: the mean over the last ``fraction`` of its training episodes (default: the second
  half, the paper's "after about 1000 episodes" of 2000);
- ``curves``: the per-episode training metric, one row per seed, cut to the shortest run.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from skylane.experiments.store import ResultStore

__all__ = ["Results", "SeedValues"]

LATE_FRACTION = 0.5


class SeedValues(tuple):
    """``(seeds, values)``: the seeds in increasing order and their values (``values`` [n_seeds] or [n_seeds,
    T])."""

    __slots__ = ()

    def __new__(cls, seeds: np.ndarray, values: np.ndarray):
        return super().__new__(cls, (seeds, values))

    @property
    def seeds(self) -> np.ndarray:
        return self[0]

    @property
    def values(self) -> np.ndarray:
        return self[1]


def _columns(rows: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    if not rows:
        return {}
    keys = list(dict.fromkeys(k for row in rows for k in row))
    out = {}
    for k in keys:
        col = [row.get(k, np.nan) for row in rows]
        try:
            out[k] = np.asarray(col, dtype=np.float64)
        except (TypeError, ValueError):
            out[k] = np.asarray([str(v) for v in col])
    return out


class Results:
    """Training and evaluation rows of many cells (columns: cell, algo, target_speed, n_bs, seed, episode,
    ...)."""

    def __init__(self, train_rows: Sequence[dict[str, Any]], eval_rows: Sequence[dict[str, Any]]):
        self.train = _columns(train_rows)
        self.eval = _columns(eval_rows)

    @classmethod
    def from_dir(cls, out_dir: str | Path) -> Results:
        store = ResultStore(out_dir)
        return cls(store.table("train"), store.table("eval"))

    @staticmethod
    def _select(table: dict[str, np.ndarray], algo: str, target_speed: float, n_bs: int) -> np.ndarray:
        if not table:
            return np.zeros(0, dtype=bool)
        return (
            (table["algo"] == algo)
            & np.isclose(table["target_speed"], target_speed)
            & (table["n_bs"] == n_bs)
        )

    def _per_seed_mean(self, table, keep: np.ndarray, metric: str) -> SeedValues:
        if not keep.any() or metric not in table:
            return SeedValues(np.zeros(0, dtype=int), np.zeros(0))
        seeds = table["seed"][keep]
        values = table[metric][keep]
        uniq = np.unique(seeds)
        means = np.array([np.nanmean(values[seeds == s]) for s in uniq]) if len(uniq) else np.zeros(0)
        return SeedValues(uniq.astype(int), means)

    def eval_values(self, metric: str, algo: str, target_speed: float, n_bs: int) -> SeedValues:
        """Per seed: the mean of ``metric`` over the evaluation episodes."""
        keep = self._select(self.eval, algo, target_speed, n_bs)
        return self._per_seed_mean(self.eval, keep, metric)

    def curves(self, metric: str, algo: str, target_speed: float, n_bs: int) -> SeedValues:
        """Per seed: ``metric`` of each training episode in episode order, [n_seeds, T] (T = the shortest
        run)."""
        keep = self._select(self.train, algo, target_speed, n_bs)
        if not keep.any() or metric not in self.train:
            return SeedValues(np.zeros(0, dtype=int), np.zeros((0, 0)))
        seeds = self.train["seed"][keep]
        episode = self.train["episode"][keep]
        values = self.train[metric][keep]
        uniq = np.unique(seeds)
        runs = [values[seeds == s][np.argsort(episode[seeds == s], kind="stable")] for s in uniq]
        length = min(len(r) for r in runs)
        return SeedValues(uniq.astype(int), np.stack([r[:length] for r in runs]))

    def late_train_values(
        self, metric: str, algo: str, target_speed: float, n_bs: int, fraction: float = LATE_FRACTION
    ) -> SeedValues:
        """Per seed: the mean of ``metric`` over the last ``fraction`` of the training episodes."""
        seeds, curves = self.curves(metric, algo, target_speed, n_bs)
        if curves.size == 0:
            return SeedValues(seeds, np.zeros(0))
        start = int(np.floor(curves.shape[1] * (1 - fraction)))
        return SeedValues(seeds, np.nanmean(curves[:, start:], axis=1))
