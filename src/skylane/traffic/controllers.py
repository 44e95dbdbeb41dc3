"""Low-level speed and lane-keeping controllers (highway-env 1.12 ``ControlledVehicle``; SPEC section 5)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .kinematics import lane_center_y, not_zero, wrap_to_pi
from .params import P_KP_A, P_KP_HEADING, P_KP_LATERAL, P_LENGTH, P_MAX_STEERING_ANGLE


@njit(cache=True, inline="always")
def speed_control(target_speed: float, speed: float, p: np.ndarray) -> float:
    """Proportional speed controller a = KP_A (v_target - v) (``ControlledVehicle.speed_control``)."""
    return p[P_KP_A] * (target_speed - speed)


@njit(cache=True, inline="always")
def steering_control(y: float, heading: float, speed: float, target_lane: int, p: np.ndarray) -> float:
    """Steering angle that tracks the centre line of ``target_lane`` (``ControlledVehicle.steering_control``).

    Cascade: lateral offset -> lateral speed command v_lat = -KP_LATERAL * offset -> heading reference
    lane heading + clip(asin(v_lat / v), +-pi/4) -> heading rate KP_HEADING * wrap(psi_ref - psi) -> steering
    delta = atan(2 tan(asin(clip(L/2 psi_dot / v)))), saturated at +-MAX_STEERING_ANGLE. The lane heading is 0
    on the straight highway (the pursuit look-ahead of highway-env does not change it).
    """
    lateral = y - lane_center_y(target_lane, p)
    if lateral == 0.0 and heading == 0.0:
        # on the centre line, aligned: every stage of the cascade is exactly 0
        return 0.0
    lateral_speed_command = -p[P_KP_LATERAL] * lateral
    heading_command = np.arcsin(min(max(lateral_speed_command / not_zero(speed), -1.0), 1.0))
    heading_ref = 0.0 + min(max(heading_command, -np.pi / 4), np.pi / 4)
    heading_rate_command = p[P_KP_HEADING] * wrap_to_pi(heading_ref - heading)
    slip_angle = np.arcsin(min(max(p[P_LENGTH] / 2 / not_zero(speed) * heading_rate_command, -1.0), 1.0))
    steering_angle = np.arctan(2 * np.tan(slip_angle))
    max_steering = p[P_MAX_STEERING_ANGLE]
    return min(max(steering_angle, -max_steering), max_steering)
