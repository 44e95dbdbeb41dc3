"""Low-level speed and lane-keeping controllers (highway-env 1.12 ``ControlledVehicle``; docs/MODEL.md section 5)."""

from __future__ import annotations

import numpy as np

from .jit import kernel
from .kinematics import lane_center_y, not_zero, wrap_to_pi
from .params import P_KP_A, P_KP_HEADING, P_KP_LATERAL, P_LENGTH, P_SIN_BETA_MAX


@kernel
def speed_control(target_speed: float, speed: float, p: np.ndarray) -> float:
    """Proportional speed controller a = KP_A (v_target - v) (``ControlledVehicle.speed_control``)."""
    return p[P_KP_A] * (target_speed - speed)


@kernel
def steering_control(y: float, heading: float, speed: float, target_lane: int, p: np.ndarray) -> float:
    """Steering that tracks the centre line of ``target_lane`` (``ControlledVehicle.steering_control``).

    Cascade: lateral offset -> lateral speed command v_lat = -KP_LATERAL * offset -> heading reference
    lane heading + clip(asin(v_lat / v), +-pi/4) -> heading rate KP_HEADING * wrap(psi_ref - psi) -> steering
    delta = atan(2 tan(asin(clip(L/2 psi_dot / v)))), saturated at +-MAX_STEERING_ANGLE. The lane heading is 0
    on the straight highway (the pursuit look-ahead of highway-env does not change it).

    Returns sin(beta) of the slip angle beta = atan(tan(delta) / 2) that the bicycle model will use, rather
    than delta: unsaturated, beta is exactly the controller's slip angle asin(u), so sin(beta) = u; the
    saturation |delta| <= MAX_STEERING_ANGLE is |u| <= sin(atan(tan(MAX_STEERING_ANGLE) / 2)). This is
    highway-env's arithmetic without its tan / atan / asin round trip (results agree to rounding).
    """
    lateral = y - lane_center_y(target_lane, p)
    if lateral == 0.0 and heading == 0.0:
        # on the centre line, aligned: every stage of the cascade is exactly 0
        return 0.0
    lateral_speed_command = -p[P_KP_LATERAL] * lateral
    heading_command = np.arcsin(min(max(lateral_speed_command / not_zero(speed), -1.0), 1.0))
    heading_ref = 0.0 + min(max(heading_command, -np.pi / 4), np.pi / 4)
    heading_rate_command = p[P_KP_HEADING] * wrap_to_pi(heading_ref - heading)
    sin_slip = p[P_LENGTH] / 2 / not_zero(speed) * heading_rate_command
    sin_beta_max = p[P_SIN_BETA_MAX]
    return min(max(sin_slip, -sin_beta_max), sin_beta_max)
