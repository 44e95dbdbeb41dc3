"""Quota-constrained resolution of the communication actions (docs/MODEL.md section 4)."""

from __future__ import annotations

import numba as nb
import numpy as np

from skylane.association.candidates import NO_BS


@nb.njit(cache=True)
def _serving_load(serving, n_bs, out):
    out[:] = 0
    for e in range(serving.shape[0]):
        for k in range(serving.shape[1]):
            if serving[e, k] != NO_BS:
                out[e, serving[e, k]] += 1


def serving_load(serving: np.ndarray, n_bs: int) -> np.ndarray:
    """n_i(t): how many UAVs each BS serves. serving [E, U] (-1 = disconnected) -> [E, n_bs] int64."""
    out = np.empty((serving.shape[0], n_bs), dtype=np.int64)
    _serving_load(serving, n_bs, out)
    return out


@nb.njit(cache=True)
def _resolve(choice, cand, wr, order, quota, n_bs, out):
    n_envs, n_uavs, n_rf = cand.shape
    taken = np.zeros(n_bs, dtype=np.int64)
    for e in range(n_envs):
        taken[:] = 0
        for r in range(n_uavs):
            k = order[e, r]
            out[e, k] = NO_BS
            a = choice[e, k]
            if a < 0:  # not flying: no action
                continue
            if a < n_rf and cand[e, k, a] != NO_BS and taken[cand[e, k, a]] < quota:
                out[e, k] = cand[e, k, a]
            else:  # full, or a masked index: the best-WR vacant candidate (the first of equals in list order)
                best = -np.inf
                for s in range(n_rf):
                    i = cand[e, k, s]
                    if i != NO_BS and taken[i] < quota and (out[e, k] == NO_BS or wr[e, k, s] > best):
                        out[e, k], best = i, wr[e, k, s]
            if out[e, k] != NO_BS:
                taken[out[e, k]] += 1


def resolve_association(
    choice: np.ndarray, cand: np.ndarray, wr: np.ndarray, order: np.ndarray, quota: int, n_bs: int
) -> np.ndarray:
    """The BS each UAV is served by after this slot's communication actions.

    All UAVs act at once; they are served one by one in ``order`` ([E, U], a permutation per env copy drawn each slot).
    A UAV whose chosen candidate (``choice`` [E, U], an index into its list ``cand`` [E, U, n_rf], of weighted rates
    ``wr``; -1 for a UAV that is not flying) is full, or whose index is masked, takes its best-WR vacant candidate;
    with none it is disconnected (-1, an outage). No BS ends with more than ``quota`` UAVs.
    """
    out = np.empty(choice.shape, dtype=np.int64)
    _resolve(choice, cand, wr, order, int(quota), int(n_bs), out)
    return out
