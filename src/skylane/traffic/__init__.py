"""skylane's aerial highway traffic: a vectorised, numba-compiled port of highway-env 1.12 (SPEC section 5).

Kinematic bicycle model (``kinematics``), speed / lane-keeping controllers (``controllers``), IDM (``idm``),
MOBIL (``mobil``), swept rotated-rectangle collisions (``collisions``) and highway-env's discrete meta-actions
(``meta_actions``), stepped for [n_envs, n_vehicles] at once by one numba call per slot (``engine``).
"""

from .engine import step_slot, step_substeps
from .meta_actions import FASTER, IDLE, LANE_LEFT, LANE_RIGHT, NO_ACTION, SLOWER, apply_meta_actions
from .params import TrafficParams
from .reference import reference_rollout, reference_trace
from .spawn import spawn_env
from .state import TrafficState, altitude_m, velocities

__all__ = [
    "FASTER",
    "IDLE",
    "LANE_LEFT",
    "LANE_RIGHT",
    "NO_ACTION",
    "SLOWER",
    "TrafficParams",
    "TrafficState",
    "altitude_m",
    "apply_meta_actions",
    "reference_rollout",
    "reference_trace",
    "spawn_env",
    "step_slot",
    "step_substeps",
    "velocities",
]
