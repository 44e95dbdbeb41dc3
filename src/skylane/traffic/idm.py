"""IDM and lane neighbours (highway-env 1.12 ``IDMVehicle``, ``Road.neighbour_vehicles``).

Vehicles are addressed by their index in one environment copy (``fe`` float64 [N_FLOAT, V], ``be`` bool
[N_BOOL, V]); index -1 means "no vehicle" (highway-env's ``None``). Only active vehicles are neighbours.
"""

from __future__ import annotations

import numpy as np

from .jit import kernel
from .kinematics import lane_center_y, not_zero
from .layout import B_ACTIVE, F_DELTA, F_SPEED, F_TARGET_SPEED, F_X, F_Y
from .params import (
    P_COMFORT_ACC_MAX,
    P_COMFORT_ACC_MIN,
    P_DISTANCE_WANTED,
    P_LANE_VEHICLE_LENGTH,
    P_LANE_WIDTH,
    P_ROAD_LENGTH,
    P_SPEED_LIMIT,
    P_TIME_WANTED,
)


@kernel
def neighbour_vehicles(fe: np.ndarray, be: np.ndarray, me: int, lane: int, p: np.ndarray) -> tuple[int, int]:
    """Preceding and following vehicle of ``me`` on ``lane`` (``Road.neighbour_vehicles``).

    A vehicle is on the lane when its lateral offset is within half a lane width plus a 1 m margin and its
    longitudinal coordinate lies on the lane (``AbstractLane.on_lane`` with margin 1). Ties follow
    highway-env's scan: the last of equally placed vehicles ahead wins, the first of those behind.
    """
    s = fe[F_X, me]
    center = lane_center_y(lane, p)
    half_width = p[P_LANE_WIDTH] / 2 + 1
    s_min = -p[P_LANE_VEHICLE_LENGTH]
    s_max = p[P_ROAD_LENGTH] + p[P_LANE_VEHICLE_LENGTH]
    front = -1
    rear = -1
    s_front = 0.0
    s_rear = 0.0
    for v in range(fe.shape[1]):
        if v == me or not be[B_ACTIVE, v]:
            continue
        s_v = fe[F_X, v]
        if not (abs(fe[F_Y, v] - center) <= half_width and s_min <= s_v < s_max):
            continue
        if s <= s_v:
            if front < 0 or s_v <= s_front:
                s_front = s_v
                front = v
        elif rear < 0 or s_v > s_rear:
            s_rear = s_v
            rear = v
    return front, rear


@kernel
def desired_gap(
    fe: np.ndarray, cos_h: np.ndarray, sin_h: np.ndarray, ego: int, front: int, p: np.ndarray
) -> float:
    """IDM desired gap d* = d0 + v T + v dv / (2 sqrt(a b)) (``IDMVehicle.desired_gap``, projected dv).

    dv is the closing speed projected on the ego's heading, with velocities speed * (cos psi, sin psi).
    """
    d0 = p[P_DISTANCE_WANTED]
    tau = p[P_TIME_WANTED]
    ab = -p[P_COMFORT_ACC_MAX] * p[P_COMFORT_ACC_MIN]
    ego_speed = fe[F_SPEED, ego]
    front_speed = fe[F_SPEED, front]
    dvx = ego_speed * cos_h[ego] - front_speed * cos_h[front]
    dvy = ego_speed * sin_h[ego] - front_speed * sin_h[front]
    dv = dvx * cos_h[ego] + dvy * sin_h[ego]
    return d0 + ego_speed * tau + ego_speed * dv / (2 * np.sqrt(ab))


@kernel
def free_road_acceleration(fe: np.ndarray, ego: int, delta: float, p: np.ndarray) -> float:
    """IDM free-road term a_c (1 - (max(v, 0) / v0)^delta), v0 = target speed clipped to [0, speed limit]."""
    comfort = p[P_COMFORT_ACC_MAX]
    ego_target_speed = min(max(fe[F_TARGET_SPEED, ego], 0.0), p[P_SPEED_LIMIT])
    return comfort * (1 - (max(fe[F_SPEED, ego], 0.0) / abs(not_zero(ego_target_speed))) ** delta)


@kernel
def idm_acceleration(
    fe: np.ndarray, cos_h: np.ndarray, sin_h: np.ndarray, ego: int, front: int, free: float, p: np.ndarray
) -> float:
    """IDM acceleration of ``ego`` behind ``front`` (``IDMVehicle.acceleration``).

    a = a_c (1 - (max(v, 0) / v0)^delta) - a_c (d* / d)^2 with a_c = COMFORT_ACC_MAX and d the longitudinal
    gap. ``free`` is the first term (:func:`free_road_acceleration`, computed once per vehicle and substep
    by the caller); no ego (-1) gives 0 and no front vehicle drops the interaction term.
    """
    if ego < 0:
        return 0.0
    acceleration = free
    if front >= 0:
        d = fe[F_X, front] - fe[F_X, ego]
        ratio = desired_gap(fe, cos_h, sin_h, ego, front, p) / not_zero(d)
        acceleration -= p[P_COMFORT_ACC_MAX] * (ratio * ratio)
    return acceleration


@kernel
def cached_free_road_acceleration(
    fe: np.ndarray, free_cache: np.ndarray, ego: int, delta: float, p: np.ndarray
) -> float:
    """:func:`free_road_acceleration` of ``ego`` with exponent ``delta``, memoised per substep.

    The memo (``free_cache[ego]``, NaN = not yet computed) holds the value for the ego's own exponent, the
    common case; neighbours judged with another vehicle's exponent (MOBIL) are computed afresh. Speeds and
    target speeds do not change while vehicles decide, so the memo is exact.
    """
    if ego < 0:
        return 0.0
    if delta != fe[F_DELTA, ego]:
        return free_road_acceleration(fe, ego, delta, p)
    value = free_cache[ego]
    if np.isnan(value):
        value = free_road_acceleration(fe, ego, delta, p)
        free_cache[ego] = value
    return value
