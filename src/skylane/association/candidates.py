"""Candidate sets B_k(t) and the weighted rate of Eqs. 11-12 (docs/MODEL.md section 4)."""

from __future__ import annotations

import numba as nb
import numpy as np

NO_BS = -1  # padding of candidate lists and the serving BS of a disconnected UAV


@nb.njit(cache=True)
def _candidate_sets(d3d, sir_db, flying, n_rf, d_th, gamma_th, serving, exit_hysteresis, out):
    n_envs, n_uavs, n_bs = d3d.shape
    order = np.empty(n_bs, dtype=np.int64)
    for e in range(n_envs):
        for k in range(n_uavs):
            for s in range(n_rf):
                out[e, k, s] = NO_BS
            if not flying[e, k]:
                continue
            order[:] = np.argsort(d3d[e, k], kind="mergesort")  # nearest first; stable, so ties by BS index
            s = 0
            for j in range(n_bs):
                i = order[j]
                if s == n_rf:
                    break
                threshold = gamma_th - exit_hysteresis if i == serving[e, k] else gamma_th
                if d3d[e, k, i] <= d_th and sir_db[e, k, i] >= threshold:
                    out[e, k, s] = i
                    s += 1


def candidate_sets(
    d3d_m: np.ndarray,
    sir_db: np.ndarray,
    flying: np.ndarray,
    n_rf: int,
    d_th_m: float,
    gamma_th_db: float,
    serving: np.ndarray | None = None,
    exit_hysteresis_db: float = 0.0,
) -> np.ndarray:
    """B_k(t): the ``n_rf`` nearest BSs with d3D <= d_th and SIR >= gamma_th (paper section II-C), nearest first.

    Shapes: d3d_m, sir_db [E, U, B]; flying [E, U]. Returns BS indices [E, U, n_rf], padded with -1; a UAV that is not
    flying has no candidates. With ``exit_hysteresis_db`` (association.exit_hysteresis_db, not in the paper) the
    UAV's ``serving`` BS [E, U] stays a candidate down to gamma_th minus it, so that a link hovering at the threshold
    (the BS antenna's nulls) does not drop out and back in.
    """
    out = np.empty((*d3d_m.shape[:2], n_rf), dtype=np.int64)
    if serving is None:
        serving = np.full(d3d_m.shape[:2], NO_BS, dtype=np.int64)
    _candidate_sets(
        d3d_m,
        sir_db,
        flying,
        n_rf,
        float(d_th_m),
        float(gamma_th_db),
        serving,
        float(exit_hysteresis_db),
        out,
    )
    return out


@nb.njit(cache=True)
def _weighted_rate(rate, cand, serving, load, ho_penalty, out):
    n_envs, n_uavs, n_rf = cand.shape
    for e in range(n_envs):
        for k in range(n_uavs):
            for s in range(n_rf):
                i = cand[e, k, s]
                if i == NO_BS:
                    out[e, k, s] = -np.inf
                    continue
                on_i = serving[e, k] == i
                users = load[e, i] if on_i else load[e, i] + 1
                # The first attachment (and a re-connection) is no handover, so only a connected UAV pays mu.
                mu = ho_penalty if (serving[e, k] != NO_BS and not on_i) else 0.0
                out[e, k, s] = rate[e, k, i] / users * (1.0 - mu)


def weighted_rate(
    rate_bps: np.ndarray, cand: np.ndarray, serving: np.ndarray, load: np.ndarray, ho_penalty: float
) -> np.ndarray:
    """Eq. 11-12, weighted rate WR_ik = R_ik / load_ik * (1 - mu_ik) of each candidate slot.

    ``load_ik`` is the number of UAVs BS i would serve if k attached to it: n_i(t) + 1 if k is not on i, else n_i(t)
    (the paper's min(Q_i, n_i) is 0 for an empty BS, docs/MODEL.md section 4). ``mu_ik`` (Eq. 12) is ``ho_penalty`` when
    attaching to i would be a handover. Shapes: rate_bps [E, U, B], cand [E, U, n_rf], serving [E, U], load [E, B].
    Padding slots get -inf.
    """
    out = np.empty(cand.shape, dtype=np.float64)
    _weighted_rate(rate_bps, cand, serving, load, float(ho_penalty), out)
    return out


@nb.njit(cache=True)
def _rank(cand, wr):
    n_envs, n_uavs, n_rf = cand.shape
    for e in range(n_envs):
        for k in range(n_uavs):
            # insertion sort by WR descending; strict comparison keeps the nearest-first order among ties
            for a in range(1, n_rf):
                c, w = cand[e, k, a], wr[e, k, a]
                b = a - 1
                while b >= 0 and wr[e, k, b] < w:
                    cand[e, k, b + 1] = cand[e, k, b]
                    wr[e, k, b + 1] = wr[e, k, b]
                    b -= 1
                cand[e, k, b + 1] = c
                wr[e, k, b + 1] = w


def rank_candidates(cand: np.ndarray, wr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Order each candidate list by WR descending, ties by distance (docs/MODEL.md section 4): the comm action's index.

    ``cand`` must come nearest first (as from :func:`candidate_sets`); padding (-inf WR) sorts last. Returns new arrays.
    """
    cand, wr = cand.copy(), wr.copy()
    _rank(cand, wr)
    return cand, wr


CANDIDATE_ORDERS = ("wr", "serving_first", "stable")


@nb.njit(cache=True)
def _reorder(cand, wr, serving, previous, stable):
    n_envs, n_uavs, n_rf = cand.shape
    new_cand = np.empty(n_rf, dtype=np.int64)
    new_wr = np.empty(n_rf)
    placed = np.empty(n_rf, dtype=np.bool_)
    for e in range(n_envs):
        for k in range(n_uavs):
            new_cand[:] = NO_BS
            new_wr[:] = -np.inf
            placed[:] = False
            if stable:  # a candidate that stays keeps its index
                for j in range(n_rf):
                    for s in range(n_rf):
                        if previous[e, k, j] != NO_BS and cand[e, k, s] == previous[e, k, j]:
                            new_cand[j], new_wr[j], placed[s] = cand[e, k, s], wr[e, k, s], True
            else:  # serving first
                for s in range(n_rf):
                    if cand[e, k, s] != NO_BS and cand[e, k, s] == serving[e, k]:
                        new_cand[0], new_wr[0], placed[s] = cand[e, k, s], wr[e, k, s], True
            free = 0
            for s in range(n_rf):  # the others, in WR order, into the free indices from the lowest
                if placed[s] or cand[e, k, s] == NO_BS:
                    continue
                while new_cand[free] != NO_BS:
                    free += 1
                new_cand[free], new_wr[free] = cand[e, k, s], wr[e, k, s]
            cand[e, k, :] = new_cand
            wr[e, k, :] = new_wr


def order_candidates(
    cand: np.ndarray, wr: np.ndarray, serving: np.ndarray, previous: np.ndarray, order: str
) -> tuple[np.ndarray, np.ndarray]:
    """The comm action's index order (association.candidate_order), from the WR-ranked lists of
    :func:`rank_candidates`.

    - ``"wr"``: by WR (the paper): the serving BS's index moves whenever the WR of others passes it, so "stay" is no
      fixed action (load counts n_i for the serving BS but n_i + 1 for the others);
    - ``"serving_first"``: the serving BS at index 0 (when it is a candidate), the rest by WR;
    - ``"stable"``: a candidate keeps the index it had in ``previous`` (the last slot's lists; -1 rows for a new
      episode) while it stays a candidate; new candidates fill the free indices by WR, lowest first. The valid
      indices need not be a prefix then (the mask says which are).

    Shapes: cand, wr, previous [E, U, n_rf]; serving [E, U]. Returns new arrays.
    """
    if order not in CANDIDATE_ORDERS:
        raise ValueError(f"candidate order {order!r} is unknown: allowed {', '.join(CANDIDATE_ORDERS)}")
    cand, wr = cand.copy(), wr.copy()
    if order != "wr":
        _reorder(cand, wr, serving, previous, order == "stable")
    return cand, wr
