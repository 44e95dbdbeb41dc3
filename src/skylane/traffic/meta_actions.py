"""highway-env's discrete meta-actions for controlled UAVs (``DiscreteMetaAction``, ``MDPVehicle.act``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .jit import kernel
from .kinematics import is_reachable_from
from .layout import (
    B_ACTIVE,
    B_AUTOPILOT,
    B_CONTROLLED,
    F_SPEED,
    F_TARGET_SPEED,
    F_X,
    F_Y,
    I_SPEED_INDEX,
    I_TARGET_LANE,
)
from .params import TrafficParams
from .speeds import speed_to_index

if TYPE_CHECKING:
    from .state import TrafficState

LANE_LEFT = 0
IDLE = 1
LANE_RIGHT = 2
FASTER = 3
SLOWER = 4
NO_ACTION = -1
ACTION_NAMES = {
    LANE_LEFT: "LANE_LEFT",
    IDLE: "IDLE",
    LANE_RIGHT: "LANE_RIGHT",
    FASTER: "FASTER",
    SLOWER: "SLOWER",
}


@kernel
def _apply_meta_actions(
    f: np.ndarray,
    ii: np.ndarray,
    b: np.ndarray,
    actions: np.ndarray,
    p: np.ndarray,
    target_speeds: np.ndarray,
    top_index: int,
    lanes_count: int,
) -> int:
    # validate first so that a bad batch leaves the state untouched
    bad = 0
    for e in range(f.shape[0]):
        for v in range(f.shape[2]):
            if actions[e, v] < NO_ACTION or actions[e, v] > SLOWER:
                bad += 1
    if bad:
        return bad
    for e in range(f.shape[0]):
        fe = f[e]
        ie = ii[e]
        be = b[e]
        for v in range(f.shape[2]):
            a = actions[e, v]
            if a == NO_ACTION or not be[B_ACTIVE, v] or not be[B_CONTROLLED, v] or be[B_AUTOPILOT, v]:
                continue
            if a in (FASTER, SLOWER):
                step = 1 if a == FASTER else -1
                index = speed_to_index(fe[F_SPEED, v], target_speeds) + step
                index = min(max(index, 0), top_index)
                ie[I_SPEED_INDEX, v] = index
                fe[F_TARGET_SPEED, v] = target_speeds[index]
            elif a in (LANE_LEFT, LANE_RIGHT):
                # relative to the lane already targeted, clipped at the outer lanes (ControlledVehicle.act)
                step = -1 if a == LANE_LEFT else 1
                lane = min(max(ie[I_TARGET_LANE, v] + step, 0), lanes_count - 1)
                if is_reachable_from(fe[F_X, v], fe[F_Y, v], lane, p):
                    ie[I_TARGET_LANE, v] = lane
    return 0


def apply_meta_actions(state: TrafficState, params: TrafficParams, actions: np.ndarray) -> None:
    """Apply one meta-action per vehicle: 0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER, -1 none.

    ``MDPVehicle.act`` semantics: FASTER / SLOWER move the target-speed index from the index nearest to the
    *current* speed (FASTER at most to ``params.top_speed``'s index); lane changes move the target lane by one, clipped at the outer lanes, if reachable.
    Ignored for background, autopilot and inactive vehicles. Call it before :func:`step_slot`, which is
    where highway-env applies actions (first substep of the slot).

    ``actions``: int64 [n_envs, n_vehicles].
    """
    if actions.shape != state.shape:
        raise ValueError(f"actions has shape {actions.shape}; expected {state.shape} (n_envs, n_vehicles)")
    if actions.dtype != np.int64:
        actions = actions.astype(np.int64)
    bad = _apply_meta_actions(
        state.f,
        state.i,
        state.b,
        actions,
        params._packed,
        params._target_speeds,
        params._top_index,
        params.lanes_count,
    )
    if bad:
        raise ValueError(
            f"{bad} meta-action(s) outside [-1, 4] (0 LANE_LEFT .. 4 SLOWER, -1 none); nothing was applied"
        )
