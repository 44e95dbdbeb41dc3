"""The same scenarios run on highway-env itself (the optional ``[reference]`` extra), for parity and speed.

Builds highway-env's straight road and ``IDMVehicle`` / ``MDPVehicle`` objects exactly as the constructors
of :func:`skylane.traffic.reference_trace` describe, and replays ``AbstractEnv._simulate``'s loop
(meta-actions at the first substep of a slot, then ``Road.act``, ``Road.step``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

ACTION_NAMES = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")


def highway_env_available() -> bool:
    """Whether highway-env can be imported."""
    try:
        import highway_env  # noqa: F401
    except ImportError:
        return False
    return True


def build_road(
    lanes_count: int,
    vehicles: Sequence[Mapping[str, float]],
    lane_width: float = 4.0,
    speed_limit: float = 30.0,
    lane_changes: bool = True,
    target_speeds: Sequence[float] = (20.0, 25.0, 30.0),
) -> tuple[object, list]:
    """A highway-env ``Road`` with the scenario's vehicles; returns the road and its controlled vehicles."""
    from highway_env.road.lane import LineType, StraightLane
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.controller import MDPVehicle

    network = RoadNetwork()
    for lane in range(lanes_count):
        # as RoadNetwork.straight_road_network, with the lane width as a parameter
        line_types = [
            LineType.CONTINUOUS_LINE if lane == 0 else LineType.STRIPED,
            LineType.CONTINUOUS_LINE if lane == lanes_count - 1 else LineType.NONE,
        ]
        network.add_lane(
            "0",
            "1",
            StraightLane(
                np.array([0.0, lane * lane_width]),
                np.array([10000.0, lane * lane_width]),
                width=lane_width,
                line_types=line_types,
                speed_limit=speed_limit,
            ),
        )
    road = Road(network=network, np_random=np.random.RandomState(0))
    controlled = []
    for vehicle in vehicles:
        position = [float(vehicle["x"]), float(vehicle["lane"] * lane_width)]
        if vehicle.get("controlled", False):
            v = MDPVehicle(
                road,
                position,
                heading=0.0,
                speed=float(vehicle["speed"]),
                target_speed=float(vehicle["target_speed"]) or None,
                target_speeds=np.array(target_speeds, dtype=np.float64),
            )
            controlled.append(v)
        else:
            v = IDMVehicle(
                road,
                position,
                heading=0.0,
                speed=float(vehicle["speed"]),
                target_speed=float(vehicle["target_speed"]) or None,
                timer=float(vehicle["timer"]) or None,
                enable_lane_change=lane_changes,
            )
        road.vehicles.append(v)
    return road, controlled


def highway_env_trace(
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
    """highway-env's own trace of a :func:`skylane.traffic.reference_trace` scenario (same outputs)."""
    road, controlled = build_road(lanes_count, vehicles, lane_width, speed_limit, lane_changes, target_speeds)
    frames = int(round(1 / dt) // policy_frequency)
    n = len(road.vehicles)
    states = np.empty((steps + 1, n, 4))
    lanes = np.empty((steps + 1, n), np.int64)
    target_lanes = np.empty((steps + 1, n), np.int64)
    crashed = np.empty((steps + 1, n), bool)

    def record(t: int) -> None:
        for k, v in enumerate(road.vehicles):
            states[t, k] = (v.position[0], v.position[1], v.heading, v.speed)
            lanes[t, k] = v.lane_index[2]
            target_lanes[t, k] = v.target_lane_index[2]
            crashed[t, k] = v.crashed

    record(0)
    for t in range(steps):
        if meta_actions is not None and t % frames == 0 and t // frames < len(meta_actions):
            for vehicle, action in zip(controlled, meta_actions[t // frames], strict=True):
                if action >= 0:
                    vehicle.act(ACTION_NAMES[int(action)])
        road.act()
        road.step(dt)
        record(t + 1)
    return {"states": states, "lane": lanes, "target_lane": target_lanes, "crashed": crashed}
