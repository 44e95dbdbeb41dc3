"""The per-UAV observation vector (docs/MODEL.md section 6), built for the whole batch in one compiled kernel.

Layout of one UAV's float32 vector (``obs_dim = 5 V + 5 n_rf + 3``):

- kinematics, V rows of [presence, x, y, vx, vy] in [-1, 1]: row 0 is the UAV itself with x = 0, its lateral offset
  from the highway's centre line and its own velocity; rows 1.. are the nearest other UAVs by longitudinal distance,
  relative to the ego (highway-env's Kinematics observation with ``absolute=False``, minus its saturating absolute
  ego x, highway-env issue #66); absent rows are zeros;
- communication, n_rf rows of [valid, SIR, Q_i / Q_max, n_i / Q_i, is_serving], in the WR order of the comm action;
  SIR maps ``sir_range_db`` to [-1, 1]; one quota for every BS, so Q_i / Q_max is 1 for a valid slot. With the
  option ``observation.sir_trend_db`` > 0 that constant entry carries the candidate's SIR change since the previous
  slot instead (+-sir_trend_db mapped to [-1, 1]; 0 in an episode's first slot), which tells a lasting gain from
  the antenna pattern's ripple; with ``observation.sir_forecast_s`` > 0 it is the change ahead instead: the SIR
  predicted that many seconds on at the UAV's present velocity (the mean channel, a radio map) minus the SIR now;
- [feasible BSs / n_rf, xi_k, connected].

A UAV that is not flying (collided, or its episode over) observes zeros.
"""

from __future__ import annotations

import numba as nb
import numpy as np

KINEMATIC_FEATURES = 5  # presence, x, y, vx, vy
CANDIDATE_FEATURES = 5  # valid, SIR, Q_i / Q_max, n_i / Q_i, is_serving
TAIL_FEATURES = 3  # feasible / n_rf, xi, connected


def observation_size(vehicles_count: int, n_rf: int) -> int:
    return KINEMATIC_FEATURES * vehicles_count + CANDIDATE_FEATURES * n_rf + TAIL_FEATURES


def observation_bounds(
    vehicles_count: int, n_rf: int, sir_trend: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Finite Box bounds of the vector: kinematics, SIR (and the SIR trend, where observed) in [-1, 1], every other
    feature in [0, 1]."""
    n = observation_size(vehicles_count, n_rf)
    low = np.zeros(n, dtype=np.float32)
    high = np.ones(n, dtype=np.float32)
    kin = KINEMATIC_FEATURES * vehicles_count
    low[:kin] = -1.0
    low[kin + 1 : kin + CANDIDATE_FEATURES * n_rf : CANDIDATE_FEATURES] = -1.0
    if sir_trend:
        low[kin + 2 : kin + CANDIDATE_FEATURES * n_rf : CANDIDATE_FEATURES] = -1.0
    return low, high


@nb.njit(cache=True)
def _clip1(v):
    return min(1.0, max(-1.0, v))


@nb.njit(cache=True)
def build_observations(
    x, y, vx, vy, active, flying, n_uavs, centre_y, y_scale, x_range, v_range,
    cand, sir_db, load, quota, serving, xi, sir_lo, sir_hi, vehicles_count, trend_db, sir_change, out,
):  # fmt: skip
    """Fill ``out`` [E, U, obs_dim] (see the module docstring). x..active cover all vehicles [E, n_vehicles].
    ``trend_db`` > 0: the SIR change ``sir_change`` [E, U, B] of each link, dB (since the previous slot, NaN in an
    episode's first slot, which observes no change; or to the forecast of ``observation.sir_forecast_s``)."""
    n_envs, n_veh = x.shape
    n_rf = cand.shape[2]
    kin = KINEMATIC_FEATURES * vehicles_count
    dist = np.empty(n_veh)
    for e in range(n_envs):
        for k in range(n_uavs):
            o = out[e, k]
            o[:] = 0.0
            if not flying[e, k]:
                continue
            o[0] = 1.0
            o[2] = _clip1((y[e, k] - centre_y) / y_scale)
            o[3] = _clip1(vx[e, k] / v_range)
            o[4] = _clip1(vy[e, k] / v_range)
            for j in range(n_veh):
                dist[j] = abs(x[e, j] - x[e, k]) if (active[e, j] and j != k) else np.inf
            order = np.argsort(dist, kind="mergesort")
            for r in range(1, vehicles_count):
                if r - 1 >= n_veh:
                    break
                j = order[r - 1]
                if dist[j] == np.inf:
                    break
                b = KINEMATIC_FEATURES * r
                o[b] = 1.0
                o[b + 1] = _clip1((x[e, j] - x[e, k]) / x_range)
                o[b + 2] = _clip1((y[e, j] - y[e, k]) / y_scale)
                o[b + 3] = _clip1((vx[e, j] - vx[e, k]) / v_range)
                o[b + 4] = _clip1((vy[e, j] - vy[e, k]) / v_range)
            feasible = 0
            for s in range(n_rf):
                i = cand[e, k, s]
                if i < 0:
                    continue
                feasible += 1
                b = kin + CANDIDATE_FEATURES * s
                o[b] = 1.0
                o[b + 1] = _clip1(2.0 * (sir_db[e, k, i] - sir_lo) / (sir_hi - sir_lo) - 1.0)
                if trend_db > 0.0:
                    change = sir_change[e, k, i]
                    o[b + 2] = 0.0 if np.isnan(change) else _clip1(change / trend_db)
                else:
                    o[b + 2] = 1.0
                o[b + 3] = min(1.0, load[e, i] / quota)
                o[b + 4] = 1.0 if serving[e, k] == i else 0.0
            t = kin + CANDIDATE_FEATURES * n_rf
            o[t] = feasible / n_rf
            o[t + 1] = min(1.0, xi[e, k])
            o[t + 2] = 1.0 if serving[e, k] >= 0 else 0.0
