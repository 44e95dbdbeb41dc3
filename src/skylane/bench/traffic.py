"""Speed of the traffic engine in vehicle-substeps per second, and of highway-env on the same scenario."""

from __future__ import annotations

import time

import numpy as np

from skylane.traffic.engine import step_slot
from skylane.traffic.hwenv import build_road, highway_env_available
from skylane.traffic.meta_actions import apply_meta_actions
from skylane.traffic.params import TrafficParams
from skylane.traffic.spawn import spawn_env
from skylane.traffic.state import TrafficState


def _scenario(
    params: TrafficParams,
    n_envs: int,
    n_controlled: int,
    n_background: int,
    slots: int,
    seed: int,
    actions: str,
) -> tuple[TrafficState, list[dict[str, np.ndarray]], np.ndarray]:
    """Spawned state (the defaults: x in [300, 500] m, 10 m/s) and the per-slot meta-actions of every env."""
    n_vehicles = n_controlled + n_background
    state = TrafficState.empty(n_envs, n_vehicles)
    seeds = np.random.SeedSequence(seed).spawn(n_envs + 1)
    spawned = []
    for e in range(n_envs):
        arrays = spawn_env(params, np.random.default_rng(seeds[e]), n_controlled, n_background)
        state.write_env(e, arrays, params)
        spawned.append(arrays)
    meta = np.full((slots, n_envs, n_vehicles), -1, dtype=np.int64)
    if actions == "random":
        meta[:, :, :n_controlled] = np.random.default_rng(seeds[-1]).integers(
            0, 5, (slots, n_envs, n_controlled)
        )
    elif actions == "idle":
        meta[:, :, :n_controlled] = 1
    else:
        raise ValueError(f"actions = {actions!r}: allowed 'random' or 'idle'")
    return state, spawned, meta


def _time_skylane(state: TrafficState, params: TrafficParams, meta: np.ndarray) -> tuple[float, float]:
    """(wall-clock, process CPU) seconds of the slots."""
    wall, cpu = time.perf_counter(), time.process_time()
    for slot in range(meta.shape[0]):
        apply_meta_actions(state, params, meta[slot])
        step_slot(state, params)
    return time.perf_counter() - wall, time.process_time() - cpu


def _time_highway_env(
    params: TrafficParams, spawned: list[dict[str, np.ndarray]], meta: np.ndarray
) -> tuple[float, float]:
    """(wall-clock, process CPU) seconds of highway-env's ``Road.act`` / ``Road.step`` on the same scenario."""
    from skylane.traffic.hwenv import ACTION_NAMES

    wall = cpu = 0.0
    dt = params.dt
    for e, arrays in enumerate(spawned):
        vehicles = [
            {
                "lane": int(arrays["lane"][k]),
                "x": float(arrays["x"][k]),
                "speed": float(arrays["speed"][k]),
                "target_speed": float(arrays["target_speed"][k]),
                "timer": float(arrays["timer"][k]),
                "controlled": bool(arrays["controlled"][k]),
            }
            for k in range(arrays["x"].size)
        ]
        road, controlled = build_road(
            params.lanes_count,
            vehicles,
            params.lane_width,
            params.speed_limit,
            target_speeds=params.target_speeds,
        )
        start_wall, start_cpu = time.perf_counter(), time.process_time()
        for slot in range(meta.shape[0]):
            for vehicle, action in zip(controlled, meta[slot, e], strict=False):
                vehicle.act(ACTION_NAMES[int(action)])
            for _ in range(params.substeps_per_slot):
                road.act()
                road.step(dt)
        wall += time.perf_counter() - start_wall
        cpu += time.process_time() - start_cpu
    return wall, cpu


def measure_traffic(
    n_envs: int = 4096,
    n_controlled: int = 5,
    n_background: int = 5,
    slots: int = 10,
    seed: int = 0,
    actions: str = "random",
    highway_env_envs: int = 4,
    single_env_slots: int = 2000,
) -> dict[str, float]:
    """Vehicle-substeps per second of :func:`step_slot` (with :func:`apply_meta_actions`), single-threaded.

    The scenario is docs/MODEL.md section 2's start (``spawn_env`` defaults) with ``n_controlled`` UAVs taking
    uniformly random meta-actions (``actions="random"``) or IDLE, and ``n_background`` IDM/MOBIL UAVs.
    Compilation is excluded (one warm-up slot). Rates are given per wall-clock second and per second of
    this process's CPU time (the fair figure on a shared machine). Also reports the slot rate of a single
    environment copy (per-call overhead) and, when highway-env is importable, its rate on
    ``highway_env_envs`` copies of the same scenario (same initial vehicles and actions) and the ratio.
    """
    params = TrafficParams()
    n_vehicles = n_controlled + n_background
    substeps = params.substeps_per_slot
    state, spawned, meta = _scenario(params, n_envs, n_controlled, n_background, slots, seed, actions)
    _time_skylane(state.copy(), params, meta[:1])  # compile / load the kernels
    wall, cpu = _time_skylane(state, params, meta)
    work = n_envs * n_vehicles * substeps * slots
    result: dict[str, float] = {
        "n_envs": n_envs,
        "n_vehicles": n_vehicles,
        "slots": slots,
        "traffic_seconds": wall,
        "traffic_vehicle_substeps_per_s": work / wall,
        "traffic_vehicle_substeps_per_cpu_s": work / cpu,
        "crashed_fraction": float(state.crashed.mean()),
    }

    single, _, single_meta = _scenario(params, 1, n_controlled, n_background, single_env_slots, seed, actions)
    single_wall, single_cpu = _time_skylane(single, params, single_meta)
    result["single_env_slots_per_s"] = single_env_slots / single_wall
    result["single_env_slots_per_cpu_s"] = single_env_slots / single_cpu

    if highway_env_envs > 0 and highway_env_available():
        hw_envs = min(highway_env_envs, n_envs)
        hw_wall, hw_cpu = _time_highway_env(params, spawned[:hw_envs], meta[:, :hw_envs])
        hw_work = hw_envs * n_vehicles * substeps * slots
        result["highway_env_vehicle_substeps_per_s"] = hw_work / hw_wall
        result["highway_env_vehicle_substeps_per_cpu_s"] = hw_work / hw_cpu
        result["ratio"] = (
            result["traffic_vehicle_substeps_per_s"] / result["highway_env_vehicle_substeps_per_s"]
        )
        result["ratio_cpu"] = result["traffic_vehicle_substeps_per_cpu_s"] / (hw_work / hw_cpu)
    return result
