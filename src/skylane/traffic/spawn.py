"""Initial placement of UAVs on the aerial highway (highway-env's ``create_random``)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from .params import TrafficParams
from .speeds import speed_to_index


@njit(cache=True)  # not a traffic kernel: it allocates (once per spawn)
def _too_close(xs: np.ndarray, lanes: np.ndarray, lanes_count: int, length: float) -> bool:
    """Whether two vehicles of a copy [copies, n] overlap: all headings are 0 at spawn, so bodies overlap iff
    |dx| < length in one lane, and in x order a lane's closest pair are neighbours (one compiled pass: sorting and
    comparing in NumPy cost more than the rest of the spawn)."""
    last = np.empty(lanes_count)
    for c in range(xs.shape[0]):
        last[:] = -np.inf
        for k in np.argsort(xs[c]):
            lane = lanes[c, k]
            if xs[c, k] - last[lane] < length:
                return True
            last[lane] = xs[c, k]
    return False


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

    The one-copy case of :func:`spawn_envs` (same draws, same arrays).
    """
    batch = spawn_envs(
        params, [rng], n_controlled, n_background, x_range, speed, ego_spacing, vehicles_density,
        background_speed_range,
    )  # fmt: skip
    return {key: value[0] for key, value in batch.items()}


def spawn_envs(
    params: TrafficParams,
    rngs: Sequence[np.random.Generator],
    n_controlled: int,
    n_background: int,
    x_range: tuple[float, float] = (300.0, 500.0),
    speed: float = 10.0,
    ego_spacing: float = 2.0,
    vehicles_density: float = 1.0,
    background_speed_range: tuple[float, float] | None = None,
) -> dict[str, np.ndarray]:
    """Random initial vehicles of ``len(rngs)`` environment copies, as [copies, n] arrays for
    :meth:`TrafficState.write_envs`; copy ``b`` draws from ``rngs[b]`` only.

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
    Only the random draws run per copy (in highway-env's order, which fixes each generator's stream); the
    rest is vectorised over copies. Raises ValueError when the vehicles of a copy cannot be placed without
    overlapping.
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
    # the gap factor of a controlled UAV is a constant: computed once, with the same float operations
    ego_offset = ego_spacing * (12 + 1.0 * float(speed)) * lane_density
    background_spacing = 1 / vehicles_density
    lanes_count = params.lanes_count
    delta_lo, delta_hi = params.DELTA_RANGE

    n_copies, n = len(rngs), len(sequence)
    xs = np.empty((n_copies, n))
    lanes = np.empty((n_copies, n), np.int64)
    speeds = np.empty((n_copies, n))
    deltas = np.full((n_copies, n), params.DELTA)
    for c, rng in enumerate(rngs):
        # Python floats in the draw loop: each copy's stream and arithmetic are those of highway-env's loop
        row_x, row_lane, row_v, row_delta = xs[c], lanes[c], speeds[c], deltas[c]
        x_prev = x_lo
        for k, is_controlled in enumerate(sequence):
            row_lane[k] = rng.integers(lanes_count)
            if is_controlled:
                v = speed
                offset = ego_offset
            else:
                v = rng.uniform(bg_lo, bg_hi)
                offset = background_spacing * (12 + 1.0 * v) * lane_density
            row_v[k] = v
            if k:
                x_prev = x_prev + offset * rng.uniform(0.9, 1.1)
            row_x[k] = x_prev
            if not is_controlled:
                row_delta[k] = rng.uniform(delta_lo, delta_hi)

    span = xs[:, -1:] - xs[:, :1]
    long = span[:, 0] > x_hi - x_lo
    if long.any():
        xs[long] = x_lo + (xs[long] - x_lo) * ((x_hi - x_lo) / span[long])

    if _too_close(xs, lanes, lanes_count, params.vehicle_length):
        raise ValueError(
            f"cannot place {n_controlled} controlled + {n_background} background UAVs in "
            f"x_range = {x_range} on {params.lanes_count} lanes without overlapping "
            f"{params.vehicle_length} m bodies; widen x_range or use fewer vehicles"
        )

    order = np.array([k for k, c in enumerate(sequence) if c] + [k for k, c in enumerate(sequence) if not c])
    controlled = np.broadcast_to(np.array(sequence, dtype=bool)[order], (n_copies, n)).copy()
    x = xs[:, order]
    lane = lanes[:, order]
    y = params.lane0_y + lane * params.lane_width
    v = speeds[:, order]
    speed_index = np.zeros((n_copies, n), np.int64)
    target_speed = v.copy()
    if n_controlled:  # every controlled UAV starts at ``speed``: one set-point for all (MDPVehicle)
        index = speed_to_index(float(speed), params._target_speeds)
        speed_index[controlled] = index
        target_speed[controlled] = params._target_speeds[index]
    return {
        "x": x,
        "y": y,
        "heading": np.zeros((n_copies, n)),
        "speed": v,
        "lane": lane,
        "target_lane": lane.copy(),
        "target_speed": target_speed,
        "speed_index": speed_index,
        "timer": ((x + y) * np.pi) % params.LANE_CHANGE_DELAY,
        "delta": deltas[:, order],
        "controlled": controlled,
        "autopilot": np.zeros((n_copies, n), bool),
        "active": np.ones((n_copies, n), bool),
        "crashed": np.zeros((n_copies, n), bool),
    }
