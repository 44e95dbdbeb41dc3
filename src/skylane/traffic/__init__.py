"""skylane's aerial highway traffic: a vectorised, numba-compiled port of highway-env 1.12 (docs/MODEL.md section 5).

Kinematic bicycle model (``kinematics``), speed / lane-keeping controllers (``controllers``), IDM (``idm``),
MOBIL (``mobil``), swept rotated-rectangle collisions (``collisions``) and highway-env's discrete meta-actions
(``meta_actions``, on the speed grid of ``speeds``), stepped for [n_envs, n_vehicles] at once by one numba call per
slot (``engine``).

Typical use (one environment copy ``e`` of a batch)::

    params = TrafficParams()
    state = TrafficState.empty(n_envs, n_uavs + n_background)
    state.write_env(e, spawn_env(params, rng, n_uavs, n_background), params)   # at reset
    apply_meta_actions(state, params, actions)                                  # int64 [n_envs, n_vehicles]
    crashed_now = step_slot(state, params)                                      # bool [n_envs, n_vehicles]
    z = altitude_m(state, params); vx, vy = velocities(state)

Parity: :func:`reference_rollout` / :func:`reference_trace` run highway-env scenarios on these kernels; the
tests compare them with highway-env traces (committed fixtures, and live when highway-env is installed).
"""

from .engine import step_slot, step_substeps
from .meta_actions import FASTER, IDLE, LANE_LEFT, LANE_RIGHT, NO_ACTION, SLOWER, apply_meta_actions
from .params import TrafficParams
from .reference import reference_rollout, reference_trace
from .spawn import spawn_env, spawn_envs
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
    "spawn_envs",
    "step_slot",
    "step_substeps",
    "velocities",
]
