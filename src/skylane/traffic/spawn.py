"""Initial placement of UAVs on the aerial highway (highway-env's ``create_random``)."""

from __future__ import annotations

import math

import numpy as np

from .meta_actions import speed_to_index
from .params import TrafficParams


def _near_split(total: int, bins: int) -> list[int]:
    """Split ``total`` into ``bins`` near-equal counts, larger first (highway-env ``utils.near_split``)."""
    quotient, remainder = divmod(total, bins)
    return [quotient + 1] * remainder + [quotient] * (bins - remainder)


def spawn_env(
    params: TrafficParams,
    rng: np.random.Generator,
    n_controlled: int,
    n_background: int,
    x_range: tuple[float, float] = (300.0, 500.0),
    speed: float = 10.0,
    ego_spacing: float = 2.0,
    vehicles_density: float = 1.0,
    background_speed_range: tuple[float, float] | None = None,
) -> dict[str, np.ndarray]:
    """Random initial vehicles of one environment copy, as 1-D arrays for :meth:`TrafficState.write_env`.

    Follows ``HighwayEnv._create_vehicles``: each controlled UAV is followed (ahead, in x) by its share of the
    background UAVs (``near_split``); every vehicle takes a uniformly random lane and sits ahead of the
    previous one by ``spacing * (12 + v) * exp(-5/40 * lanes_count) * U(0.9, 1.1)`` (``create_random``;
    spacing = ``ego_spacing`` for controlled UAVs, ``1 / vehicles_density`` for background ones). skylane
    anchors the first vehicle at ``x_range[0]`` (highway-env at 3 offsets from x = 0) and, if the column is
    longer than ``x_range``, compresses it linearly into the range.

    Controlled UAVs start at ``speed`` with the nearest set-point as target (``MDPVehicle``); background UAVs
    start at ``U(background_speed_range)`` (default ``[0.7, 0.8] * speed_limit``, highway-env's random speed),
    track that speed with IDM and get a randomised exponent ``DELTA ~ U(DELTA_RANGE)``
    (``randomize_behavior``). Vehicle order: the controlled UAVs first, then the background ones.
    Raises ValueError when the vehicles cannot be placed without overlapping.
    """
    if n_controlled < 0 or n_background < 0 or n_controlled + n_background < 1:
        raise ValueError(
            f"need n_controlled >= 0, n_background >= 0 and at least one vehicle; got {n_controlled}, "
            f"{n_background}"
        )
    x_lo, x_hi = float(x_range[0]), float(x_range[1])
    if not (math.isfinite(x_lo) and math.isfinite(x_hi) and x_lo <= x_hi):
        raise ValueError(f"x_range = {x_range!r} must be finite with x_range[0] <= x_range[1]")
    if not (math.isfinite(speed) and speed >= 0):
        raise ValueError(f"speed = {speed!r} must be finite and >= 0 m/s")
    if ego_spacing <= 0 or vehicles_density <= 0:
        raise ValueError(f"ego_spacing = {ego_spacing} and vehicles_density = {vehicles_density} must be > 0")
    if background_speed_range is None:
        background_speed_range = (0.7 * params.speed_limit, 0.8 * params.speed_limit)
    bg_lo, bg_hi = background_speed_range
    if not 0 <= bg_lo <= bg_hi:
        raise ValueError(f"background_speed_range = {background_speed_range!r} must satisfy 0 <= low <= high")

    if n_controlled:
        sequence = []
        for others in _near_split(n_background, n_controlled):
            sequence += [True] + [False] * others
    else:
        sequence = [False] * n_background
    lane_density = math.exp(-5 / 40 * params.lanes_count)

    n = len(sequence)
    xs = np.empty(n)
    lanes = np.empty(n, np.int64)
    speeds = np.empty(n)
    deltas = np.full(n, params.DELTA)
    for k, is_controlled in enumerate(sequence):
        lanes[k] = rng.integers(params.lanes_count)
        if is_controlled:
            speeds[k] = speed
            spacing = ego_spacing
        else:
            speeds[k] = rng.uniform(bg_lo, bg_hi)
            spacing = 1 / vehicles_density
        offset = spacing * (12 + 1.0 * speeds[k]) * lane_density
        xs[k] = x_lo if k == 0 else xs[k - 1] + offset * rng.uniform(0.9, 1.1)
        if not is_controlled:
            deltas[k] = rng.uniform(*params.DELTA_RANGE)
    span = xs[-1] - xs[0]
    if span > x_hi - x_lo:
        xs = x_lo + (xs - x_lo) * ((x_hi - x_lo) / span)

    # overlap check along each lane (all headings are 0 at spawn, so bodies overlap iff |dx| < length)
    for lane in range(params.lanes_count):
        in_lane = np.sort(xs[lanes == lane])
        if in_lane.size > 1 and np.min(np.diff(in_lane)) < params.vehicle_length:
            raise ValueError(
                f"cannot place {n_controlled} controlled + {n_background} background UAVs in "
                f"x_range = {x_range} on {params.lanes_count} lanes without overlapping "
                f"{params.vehicle_length} m bodies; widen x_range or use fewer vehicles"
            )

    order = np.array([k for k, c in enumerate(sequence) if c] + [k for k, c in enumerate(sequence) if not c])
    controlled = np.array(sequence, dtype=bool)[order]
    x = xs[order]
    lane = lanes[order]
    y = params.lane0_y + lane * params.lane_width
    v = speeds[order]
    speed_index = np.zeros(n, np.int64)
    target_speed = v.copy()
    for k in np.flatnonzero(controlled):
        speed_index[k] = speed_to_index(v[k], params._target_speeds)
        target_speed[k] = params._target_speeds[speed_index[k]]
    return {
        "x": x,
        "y": y,
        "heading": np.zeros(n),
        "speed": v,
        "lane": lane,
        "target_lane": lane.copy(),
        "target_speed": target_speed,
        "speed_index": speed_index,
        "timer": ((x + y) * np.pi) % params.LANE_CHANGE_DELAY,
        "delta": deltas[order],
        "controlled": controlled,
        "autopilot": np.zeros(n, bool),
        "active": np.ones(n, bool),
        "crashed": np.zeros(n, bool),
    }
