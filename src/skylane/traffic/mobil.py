"""MOBIL lane changes with highway-env's timer semantics (``IDMVehicle.change_lane_policy``, ``mobil``).

Kernels work on one environment copy (``fe``, ``ie``, ``be``: rows of :mod:`skylane.traffic.layout` over its
vehicles); ``cos_h`` / ``sin_h`` are the vehicles' heading directions and ``free_cache`` the memo of
:func:`skylane.traffic.idm.cached_free_road_acceleration`.
"""

from __future__ import annotations

import numpy as np

from .idm import cached_free_road_acceleration, desired_gap, idm_acceleration, neighbour_vehicles
from .jit import kernel
from .kinematics import is_reachable_from
from .layout import B_ACTIVE, F_DELTA, F_SPEED, F_TIMER, F_X, F_Y, I_LANE, I_TARGET_LANE
from .params import P_LANE_CHANGE_DELAY, P_MAX_BRAKING_IMPOSED, P_MIN_ACC_GAIN, P_POLITENESS


@kernel
def mobil(
    fe: np.ndarray,
    ie: np.ndarray,
    be: np.ndarray,
    cos_h: np.ndarray,
    sin_h: np.ndarray,
    free_cache: np.ndarray,
    me: int,
    lane: int,
    p: np.ndarray,
) -> bool:
    """Whether MOBIL recommends moving ``me`` to ``lane`` (``IDMVehicle.mobil``, no planned route).

    Safety: the new follower must not brake harder than LANE_CHANGE_MAX_BRAKING_IMPOSED. Incentive:
    a_me~ - a_me + politeness (a_new~ - a_new + a_old~ - a_old) >= LANE_CHANGE_MIN_ACC_GAIN. Every
    acceleration is judged with ``me``'s IDM exponent, as highway-env's ``self.acceleration(...)``.
    """
    delta = fe[F_DELTA, me]
    new_preceding, new_following = neighbour_vehicles(fe, be, me, lane, p)
    free_new_following = cached_free_road_acceleration(fe, free_cache, new_following, delta, p)
    new_following_a = idm_acceleration(fe, cos_h, sin_h, new_following, new_preceding, free_new_following, p)
    new_following_pred_a = idm_acceleration(fe, cos_h, sin_h, new_following, me, free_new_following, p)
    if new_following_pred_a < -p[P_MAX_BRAKING_IMPOSED]:
        return False
    old_preceding, old_following = neighbour_vehicles(fe, be, me, ie[I_LANE, me], p)
    free_me = cached_free_road_acceleration(fe, free_cache, me, delta, p)
    self_pred_a = idm_acceleration(fe, cos_h, sin_h, me, new_preceding, free_me, p)
    self_a = idm_acceleration(fe, cos_h, sin_h, me, old_preceding, free_me, p)
    free_old_following = cached_free_road_acceleration(fe, free_cache, old_following, delta, p)
    old_following_a = idm_acceleration(fe, cos_h, sin_h, old_following, me, free_old_following, p)
    old_following_pred_a = idm_acceleration(
        fe, cos_h, sin_h, old_following, old_preceding, free_old_following, p
    )
    jerk = (
        self_pred_a
        - self_a
        + p[P_POLITENESS] * (new_following_pred_a - new_following_a + old_following_pred_a - old_following_a)
    )
    return not (jerk < p[P_MIN_ACC_GAIN])


@kernel
def change_lane_policy(
    fe: np.ndarray,
    ie: np.ndarray,
    be: np.ndarray,
    cos_h: np.ndarray,
    sin_h: np.ndarray,
    free_cache: np.ndarray,
    me: int,
    p: np.ndarray,
    lanes_count: int,
) -> None:
    """Decide a lane change for ``me`` (``IDMVehicle.change_lane_policy``).

    While a change is under way, abort it when another vehicle, not yet in the target lane, is heading to the
    same lane within the desired gap ahead. Otherwise decide only when the timer exceeds LANE_CHANGE_DELAY
    (then reset it), trying the left then the right neighbour lane (the right wins if both qualify), only when
    the lane is reachable and |v| >= 1 m/s.
    """
    lane = ie[I_LANE, me]
    target = ie[I_TARGET_LANE, me]
    if lane != target:
        for v in range(fe.shape[1]):
            if v == me or not be[B_ACTIVE, v]:
                continue
            if ie[I_LANE, v] != target and ie[I_TARGET_LANE, v] == target:
                d = fe[F_X, v] - fe[F_X, me]
                d_star = desired_gap(fe, cos_h, sin_h, me, v, p)
                if 0 < d < d_star:
                    ie[I_TARGET_LANE, me] = lane
                    break
        return
    if not (p[P_LANE_CHANGE_DELAY] < fe[F_TIMER, me]):
        return
    fe[F_TIMER, me] = 0.0
    x = fe[F_X, me]
    y = fe[F_Y, me]
    for side in range(2):
        candidate = lane - 1 if side == 0 else lane + 1
        if candidate < 0 or candidate > lanes_count - 1:
            continue
        if not is_reachable_from(x, y, candidate, p):
            continue
        if abs(fe[F_SPEED, me]) < 1:
            continue
        if mobil(fe, ie, be, cos_h, sin_h, free_cache, me, candidate, p):
            ie[I_TARGET_LANE, me] = candidate
