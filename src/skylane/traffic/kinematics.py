"""Kinematic bicycle model and lane geometry of the straight aerial highway (highway-env 1.12).

Follows ``highway_env.vehicle.kinematics.Vehicle.step`` / ``clip_actions`` and the ``StraightLane`` /
``RoadNetwork.get_closest_lane_index`` geometry in highway-env's arithmetic order, so that trajectories agree
with it to rounding. Kernels work on one environment copy: ``fe`` float64 [N_FLOAT, V], ``ie`` int64
[N_INT, V], ``be`` bool [N_BOOL, V] (rows of :mod:`skylane.traffic.layout`).
"""

from __future__ import annotations

import numpy as np

from .jit import inlined_kernel, kernel
from .layout import (
    B_CRASHED,
    B_HAS_IMPACT,
    F_ACCELERATION,
    F_HEADING,
    F_IMPACT_X,
    F_IMPACT_Y,
    F_SIN_BETA,
    F_SPEED,
    F_X,
    F_Y,
    I_LANE,
)
from .params import (
    P_DT,
    P_LANE0_Y,
    P_LANE_WIDTH,
    P_LENGTH,
    P_MAX_SPEED,
    P_MIN_SPEED,
    P_ROAD_LENGTH,
)

TWO_PI = 2 * np.pi


@kernel
def wrap_to_pi(x: float) -> float:
    """Wrap an angle to [-pi, pi) as highway-env's ``((x + pi) % (2 pi)) - pi``.

    For x + pi already in [0, 2 pi) the modulo is the identity, so it is skipped (same result, no fmod).
    """
    shifted = x + np.pi
    if 0.0 <= shifted < TWO_PI:
        return shifted - np.pi
    return (shifted % TWO_PI) - np.pi


@kernel
def not_zero(x: float) -> float:
    """Keep a divisor away from zero by 1e-2, keeping its sign (highway-env ``utils.not_zero``)."""
    eps = 1e-2
    if abs(x) > eps:
        return x
    elif x >= 0:
        return eps
    return -eps


@kernel
def lane_center_y(lane: int, p: np.ndarray) -> float:
    """Lateral position of a lane's centre line (``StraightLane.start[1]``)."""
    return p[P_LANE0_Y] + lane * p[P_LANE_WIDTH]


@kernel
def closest_lane(x: float, y: float, heading: float, hint: int, p: np.ndarray, lanes_count: int) -> int:
    """Index of the lane closest to a pose (``RoadNetwork.get_closest_lane_index`` with heading weight 1).

    The distance is ``AbstractLane.distance_with_heading``: |lateral| plus the longitudinal overshoot beyond
    the lane ends plus |heading - lane heading|; ties go to the lower index like ``numpy.argmin``. The terms
    other than |lateral| are common to all lanes, so on the road a vehicle clearly inside lane ``hint`` (its
    previous lane; |lateral| < w/2 - 1 nm, far more than the rounding of the sums) is in that lane; otherwise
    (or with ``hint`` < 0) every lane is scored.
    """
    overshoot = max(x - p[P_ROAD_LENGTH], 0.0)
    undershoot = max(0.0 - x, 0.0)
    if (
        hint >= 0
        and overshoot == 0.0
        and undershoot == 0.0
        and abs(y - lane_center_y(hint, p)) < 0.5 * p[P_LANE_WIDTH] - 1e-9
    ):
        return hint
    angle = 1.0 * abs(wrap_to_pi(heading - 0.0))
    best = 0
    best_d = np.inf
    for k in range(lanes_count):
        d = abs(y - lane_center_y(k, p)) + overshoot + undershoot + angle
        if d < best_d:
            best_d = d
            best = k
    return best


@kernel
def is_reachable_from(x: float, y: float, lane: int, p: np.ndarray) -> bool:
    """Whether a lane is close enough to be targeted (``AbstractLane.is_reachable_from``)."""
    lateral = y - lane_center_y(lane, p)
    return abs(lateral) <= 2 * p[P_LANE_WIDTH] and 0 <= x < p[P_ROAD_LENGTH] + p[P_LENGTH]


@inlined_kernel
def bicycle_step(
    fe: np.ndarray,
    ie: np.ndarray,
    be: np.ndarray,
    v: int,
    cos_h: np.ndarray,
    sin_h: np.ndarray,
    p: np.ndarray,
    lanes_count: int,
) -> None:
    """Propagate one vehicle by dt with the kinematic bicycle model (docs/MODEL.md section 5.1; ``Vehicle.step``).

    beta = atan(tan(delta) / 2); position += v [cos(psi + beta), sin(psi + beta)] dt;
    psi += v sin(beta) / (L / 2) dt; v += a dt. cos(psi + beta) and sin(psi + beta) are expanded with the
    cached heading direction and sin(beta) from the controller (see
    :func:`skylane.traffic.controllers.steering_control`). A crashed vehicle brakes to a stop with straight
    wheels (``clip_actions``), a pending impact displacement is added after the position update and marks
    the vehicle crashed, and the current lane is re-evaluated from the new pose (``on_state_update``).
    ``cos_h`` / ``sin_h`` hold the direction of the current heading on entry and of the new one on exit.
    """
    dt = p[P_DT]
    speed = fe[F_SPEED, v]
    if be[B_CRASHED, v]:
        fe[F_SIN_BETA, v] = 0.0
        fe[F_ACCELERATION, v] = -1.0 * speed
    acceleration = fe[F_ACCELERATION, v]
    if speed > p[P_MAX_SPEED]:
        acceleration = min(acceleration, 1.0 * (p[P_MAX_SPEED] - speed))
    elif speed < p[P_MIN_SPEED]:
        acceleration = max(acceleration, 1.0 * (p[P_MIN_SPEED] - speed))
    fe[F_ACCELERATION, v] = acceleration

    sin_beta = fe[F_SIN_BETA, v]
    heading = fe[F_HEADING, v]
    if sin_beta == 0.0:
        # straight wheels: psi + beta = psi
        fe[F_X, v] += speed * cos_h[v] * dt
        fe[F_Y, v] += speed * sin_h[v] * dt
    else:
        cos_beta = np.sqrt(1.0 - sin_beta * sin_beta)
        fe[F_X, v] += speed * (cos_h[v] * cos_beta - sin_h[v] * sin_beta) * dt
        fe[F_Y, v] += speed * (sin_h[v] * cos_beta + cos_h[v] * sin_beta) * dt
    if be[B_HAS_IMPACT, v]:
        fe[F_X, v] += fe[F_IMPACT_X, v]
        fe[F_Y, v] += fe[F_IMPACT_Y, v]
        be[B_CRASHED, v] = True
        be[B_HAS_IMPACT, v] = False
    new_heading = heading + speed * sin_beta / (p[P_LENGTH] / 2) * dt
    fe[F_HEADING, v] = new_heading
    if new_heading != heading:
        cos_h[v] = np.cos(new_heading)
        sin_h[v] = np.sin(new_heading)
    fe[F_SPEED, v] = speed + acceleration * dt
    ie[I_LANE, v] = closest_lane(fe[F_X, v], fe[F_Y, v], new_heading, ie[I_LANE, v], p, lanes_count)
