"""Rollouts of highway-env scenarios on skylane's engine, for parity checks against highway-env itself.

The scenario is highway-env's straight road (``RoadNetwork.straight_road_network``: lanes from x = 0 to
10 000 m, lane k's centre at y = k * lane_width, heading 0) with ``IDMVehicle`` / ``MDPVehicle`` instances
built from the given mappings. Everything runs on the same numba kernels as :func:`skylane.traffic.step_slot`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from .engine import step_substeps
from .meta_actions import apply_meta_actions
from .params import TrafficParams
from .state import TrafficState

_KEYS = ("lane", "x", "speed", "target_speed", "timer")


def reference_trace(
    lanes_count: int,
    vehicles: Sequence[Mapping[str, float]],
    steps: int,
    dt: float = 1 / 15,
    lane_width: float = 4.0,
    speed_limit: float = 30.0,
    lane_changes: bool = True,
    meta_actions: np.ndarray | None = None,
    target_speeds: Sequence[float] = (20.0, 25.0, 30.0),
    policy_frequency: int = 1,
) -> dict[str, np.ndarray]:
    """Simulate a highway-env scenario substep by substep and record everything parity checks compare.

    ``vehicles``: mappings with keys ``lane``, ``x``, ``speed``, ``target_speed``, ``timer`` and optionally
    ``controlled`` (an ``MDPVehicle`` driven by ``meta_actions``; otherwise an ``IDMVehicle`` with DELTA = 4).
    As in highway-env's constructors a ``target_speed`` or ``timer`` of 0 means "default": the vehicle's
    speed, and ``(x + y) pi mod 1``. ``meta_actions``: int [n_slots, n_controlled], row s applied at substep
    s * (simulation_frequency // policy_frequency) to the controlled vehicles in order (highway-env's
    ``_simulate``); -1 = none. ``target_speeds`` defaults to ``MDPVehicle.DEFAULT_TARGET_SPEEDS``.

    Returns ``states`` [steps + 1, n, 4] (x, y, heading, speed; row 0 initial) and ``lane``, ``target_lane``,
    ``crashed`` [steps + 1, n].
    """
    frequency = round(1 / dt)
    if frequency < 1 or not math.isclose(1 / frequency, dt, rel_tol=1e-12):
        raise ValueError(f"dt = {dt!r} must be 1 / simulation_frequency for an integer frequency")
    if steps < 0:
        raise ValueError(f"steps = {steps} must be >= 0")
    params = TrafficParams(
        lanes_count=lanes_count,
        lane_width=lane_width,
        lane0_y=0.0,
        speed_limit=speed_limit,
        enable_lane_change=lane_changes,
        simulation_frequency=frequency,
        policy_frequency=policy_frequency,
        target_speeds=tuple(target_speeds),
        DELTA=4.0,
    )
    n = len(vehicles)
    if n < 1:
        raise ValueError("vehicles must hold at least one vehicle")
    arrays: dict[str, list] = {
        "x": [],
        "y": [],
        "speed": [],
        "target_speed": [],
        "timer": [],
        "controlled": [],
    }
    for k, vehicle in enumerate(vehicles):
        missing = [key for key in _KEYS if key not in vehicle]
        if missing:
            raise ValueError(f"vehicle {k} lacks keys {missing}; needs {list(_KEYS)}")
        lane = vehicle["lane"]
        if int(lane) != lane or not 0 <= lane < lanes_count:
            raise ValueError(f"vehicle {k}: lane = {lane!r} outside [0, {lanes_count - 1}]")
        x = float(vehicle["x"])
        y = float(int(lane) * lane_width)
        speed = float(vehicle["speed"])
        if not (math.isfinite(speed) and speed >= 0):
            raise ValueError(f"vehicle {k}: speed = {speed!r} must be finite and >= 0 m/s")
        arrays["x"].append(x)
        arrays["y"].append(y)
        arrays["speed"].append(speed)
        # highway-env: ``target_speed or speed`` and ``timer or (sum(position) * pi) % LANE_CHANGE_DELAY``
        arrays["target_speed"].append(float(vehicle["target_speed"]) or speed)
        arrays["timer"].append(float(vehicle["timer"]) or ((x + y) * np.pi) % params.LANE_CHANGE_DELAY)
        arrays["controlled"].append(bool(vehicle.get("controlled", False)))
    state = TrafficState.empty(1, n)
    state.write_env(0, {key: np.array(value) for key, value in arrays.items()}, params)

    controlled = np.flatnonzero(state.controlled[0])
    frames = params.substeps_per_slot
    if meta_actions is not None:
        meta_actions = np.asarray(meta_actions, dtype=np.int64)
        if meta_actions.ndim != 2 or meta_actions.shape[1] != controlled.size:
            raise ValueError(
                f"meta_actions has shape {meta_actions.shape}; expected (n_slots, {controlled.size}) "
                "(one column per controlled vehicle)"
            )
    states = np.empty((steps + 1, n, 4))
    lanes = np.empty((steps + 1, n), np.int64)
    target_lanes = np.empty((steps + 1, n), np.int64)
    crashed = np.empty((steps + 1, n), bool)
    action_row = np.full((1, n), -1, dtype=np.int64)

    def record(t: int) -> None:
        states[t, :, 0] = state.x[0]
        states[t, :, 1] = state.y[0]
        states[t, :, 2] = state.heading[0]
        states[t, :, 3] = state.speed[0]
        lanes[t] = state.lane[0]
        target_lanes[t] = state.target_lane[0]
        crashed[t] = state.crashed[0]

    record(0)
    for t in range(steps):
        if meta_actions is not None and t % frames == 0 and t // frames < meta_actions.shape[0]:
            action_row[0, controlled] = meta_actions[t // frames]
            apply_meta_actions(state, params, action_row)
        step_substeps(state, params, 1)
        record(t + 1)
    return {"states": states, "lane": lanes, "target_lane": target_lanes, "crashed": crashed}


def reference_rollout(
    lanes_count: int,
    vehicles: Sequence[Mapping[str, float]],
    steps: int,
    dt: float = 1 / 15,
    lane_width: float = 4.0,
    speed_limit: float = 30.0,
    lane_changes: bool = True,
) -> np.ndarray:
    """[steps + 1, n, 4] x, y, heading, speed of IDM/MOBIL vehicles on highway-env's straight road.

    All vehicles are ``IDMVehicle`` with highway-env's default parameters (DELTA = 4, not randomised);
    see :func:`reference_trace` for the meaning of the mapping keys.
    """
    return reference_trace(lanes_count, vehicles, steps, dt, lane_width, speed_limit, lane_changes)["states"]
