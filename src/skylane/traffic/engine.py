"""The slot kernel: highway-env's ``Road.act`` / ``Road.step`` loop for a whole batch in one numba call.

Order of operations per substep and environment copy (highway-env 1.12 ``AbstractEnv._simulate``):
1. every active vehicle decides, in index order (later vehicles see target lanes chosen earlier, as in
   highway-env's sequential loop): controlled UAVs run the speed and lane-keeping controllers towards their
   meta-action targets (``ControlledVehicle.act``); background and autopilot UAVs run MOBIL then IDM
   (``IDMVehicle.act``);
2. every active vehicle advances its MOBIL timer and its bicycle model (``IDMVehicle.step``,
   ``Vehicle.step``);
3. every pair of active vehicles is checked for collisions (``Road.step``).
Meta-actions are applied beforehand by :func:`skylane.traffic.apply_meta_actions`, which is equivalent to
highway-env applying them at the first substep of the slot because ``Road.act`` recomputes the low-level
command of a controlled vehicle from its targets right after.

The autopilot (``TrafficState.autopilot``) flies a controlled UAV with ``IDMVehicle.act`` itself: direct
low-level commands from IDM + MOBIL towards the UAV's current target speed, its meta-actions ignored.
Inactive vehicles are skipped everywhere (they neither act, move, collide nor count as neighbours). The MOBIL
timer advances for every active vehicle (highway-env's controlled ``MDPVehicle`` has none; it only matters
once the autopilot flies the UAV).
"""

from __future__ import annotations

import numpy as np

from .collisions import handle_collisions
from .controllers import speed_control, steering_control
from .idm import cached_free_road_acceleration, idm_acceleration, neighbour_vehicles
from .jit import inlined_kernel, kernel
from .kinematics import bicycle_step
from .layout import (
    B_ACTIVE,
    B_AUTOPILOT,
    B_CONTROLLED,
    B_CRASHED,
    F_ACCELERATION,
    F_DELTA,
    F_HEADING,
    F_SIN_BETA,
    F_SPEED,
    F_TARGET_SPEED,
    F_TIMER,
    F_Y,
    I_LANE,
    I_TARGET_LANE,
)
from .mobil import change_lane_policy
from .params import P_ACC_MAX, P_DT, P_ENABLE_LANE_CHANGE, P_LANE_CHANGE_DELAY, TrafficParams
from .state import TrafficState


@inlined_kernel
def controlled_act(fe: np.ndarray, ie: np.ndarray, v: int, p: np.ndarray) -> None:
    """Low-level command of a controlled UAV towards its target lane and speed (``ControlledVehicle.act``)."""
    fe[F_SIN_BETA, v] = steering_control(
        fe[F_Y, v], fe[F_HEADING, v], fe[F_SPEED, v], ie[I_TARGET_LANE, v], p
    )
    fe[F_ACCELERATION, v] = speed_control(fe[F_TARGET_SPEED, v], fe[F_SPEED, v], p)


@inlined_kernel
def idm_act(
    fe: np.ndarray,
    ie: np.ndarray,
    be: np.ndarray,
    cos_h: np.ndarray,
    sin_h: np.ndarray,
    free_cache: np.ndarray,
    v: int,
    p: np.ndarray,
    lanes_count: int,
) -> None:
    """MOBIL lane decision, lane keeping and IDM acceleration of one vehicle (``IDMVehicle.act``).

    A crashed vehicle keeps its previous command (highway-env returns early; ``Vehicle.clip_actions`` then
    brakes it). While changing lanes the acceleration is the smaller of the IDM answers for both lanes.
    """
    if be[B_CRASHED, v]:
        return
    lane = ie[I_LANE, v]
    # change_lane_policy returns at once unless a change is under way or its timer is due: test that here,
    # sparing the call in most substeps
    if p[P_ENABLE_LANE_CHANGE] != 0.0 and (
        lane != ie[I_TARGET_LANE, v] or p[P_LANE_CHANGE_DELAY] < fe[F_TIMER, v]
    ):
        change_lane_policy(fe, ie, be, cos_h, sin_h, free_cache, v, p, lanes_count)
    target = ie[I_TARGET_LANE, v]
    fe[F_SIN_BETA, v] = steering_control(fe[F_Y, v], fe[F_HEADING, v], fe[F_SPEED, v], target, p)
    free = cached_free_road_acceleration(fe, free_cache, v, fe[F_DELTA, v], p)
    front, _ = neighbour_vehicles(fe, be, v, lane, p)
    acceleration = idm_acceleration(fe, cos_h, sin_h, v, front, free, p)
    if lane != target:
        front, _ = neighbour_vehicles(fe, be, v, target, p)
        target_acceleration = idm_acceleration(fe, cos_h, sin_h, v, front, free, p)
        if target_acceleration < acceleration:
            acceleration = target_acceleration
    acc_max = p[P_ACC_MAX]
    fe[F_ACCELERATION, v] = min(max(acceleration, -acc_max), acc_max)


@kernel
def run_substeps(
    f: np.ndarray,
    ii: np.ndarray,
    b: np.ndarray,
    p: np.ndarray,
    lanes_count: int,
    n_substeps: int,
    crashed_now: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """Advance every environment copy by ``n_substeps`` physics steps; flag vehicles that crashed meanwhile.

    ``f`` / ``ii`` / ``b``: the packed state, [n_envs, rows, n_vehicles]; ``crashed_now``: bool [n_envs,
    n_vehicles] output; ``scratch``: float64 [3 n_vehicles + 20] work space (the kernels do not allocate).
    """
    n_envs = f.shape[0]
    n_vehicles = f.shape[2]
    dt = p[P_DT]
    cos_h = scratch[:n_vehicles]
    sin_h = scratch[n_vehicles : 2 * n_vehicles]
    free_cache = scratch[2 * n_vehicles : 3 * n_vehicles]
    poly_a = scratch[3 * n_vehicles : 3 * n_vehicles + 10].reshape((5, 2))
    poly_b = scratch[3 * n_vehicles + 10 : 3 * n_vehicles + 20].reshape((5, 2))
    for e in range(n_envs):
        fe = f[e]
        ie = ii[e]
        be = b[e]
        for v in range(n_vehicles):
            crashed_now[e, v] = be[B_CRASHED, v]
            # directions of the headings, kept up to date by bicycle_step
            cos_h[v] = np.cos(fe[F_HEADING, v])
            sin_h[v] = np.sin(fe[F_HEADING, v])
        for _ in range(n_substeps):
            free_cache[:] = np.nan
            for v in range(n_vehicles):
                if not be[B_ACTIVE, v]:
                    continue
                if be[B_CONTROLLED, v] and not be[B_AUTOPILOT, v]:
                    controlled_act(fe, ie, v, p)
                else:
                    idm_act(fe, ie, be, cos_h, sin_h, free_cache, v, p, lanes_count)
            for v in range(n_vehicles):
                if not be[B_ACTIVE, v]:
                    continue
                fe[F_TIMER, v] += dt
                bicycle_step(fe, ie, be, v, cos_h, sin_h, p, lanes_count)
            handle_collisions(fe, be, cos_h, sin_h, p, poly_a, poly_b)
        for v in range(n_vehicles):
            crashed_now[e, v] = be[B_CRASHED, v] and not crashed_now[e, v]


def _scratch(n_vehicles: int) -> np.ndarray:
    return np.empty(3 * n_vehicles + 20)


def step_slot(state: TrafficState, params: TrafficParams) -> np.ndarray:
    """Advance every copy by one slot (``simulation_frequency // policy_frequency`` substeps).

    Returns bool [n_envs, n_vehicles]: the vehicles that became crashed during this slot.
    """
    return step_substeps(state, params, params.substeps_per_slot)


def step_substeps(state: TrafficState, params: TrafficParams, n_substeps: int) -> np.ndarray:
    """Advance every copy by ``n_substeps`` physics steps (traces, tests); returns newly crashed vehicles."""
    f = state.f
    crashed_now = np.empty((f.shape[0], f.shape[2]), dtype=np.bool_)
    run_substeps(
        f, state.i, state.b, params._packed, params.lanes_count, n_substeps, crashed_now, _scratch(f.shape[2])
    )
    return crashed_now
