"""Struct-of-arrays state of the aerial highway over [n_envs, n_vehicles]."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .collisions import are_polygons_intersecting, vehicle_polygon
from .jit import kernel
from .kinematics import closest_lane
from .layout import (
    B_ACTIVE,
    B_AUTOPILOT,
    B_CONTROLLED,
    B_CRASHED,
    B_HAS_IMPACT,
    BOOL_FIELDS,
    F_ACCELERATION,
    F_DELTA,
    F_HEADING,
    F_IMPACT_X,
    F_IMPACT_Y,
    F_SIN_BETA,
    F_SPEED,
    F_TARGET_SPEED,
    F_TIMER,
    F_X,
    F_Y,
    FLOAT_FIELDS,
    I_LANE,
    I_SPEED_INDEX,
    I_TARGET_LANE,
    INT_FIELDS,
    N_BOOL,
    N_FLOAT,
    N_INT,
)
from .params import TrafficParams
from .speeds import speed_to_index

_KNOWN_FIELDS = frozenset(FLOAT_FIELDS) | frozenset(INT_FIELDS) | frozenset(BOOL_FIELDS)
_ZERO_DEFAULT_FLOATS = (
    ("sin_beta", F_SIN_BETA), ("acceleration", F_ACCELERATION), ("impact_x", F_IMPACT_X), ("impact_y", F_IMPACT_Y),
)  # fmt: skip
_ZERO_DEFAULT_BOOLS = (("crashed", B_CRASHED), ("autopilot", B_AUTOPILOT), ("has_impact", B_HAS_IMPACT))


def _row(kind: str, index: int, doc: str) -> property:
    def get(self: TrafficState) -> np.ndarray:
        return getattr(self, kind)[:, index]

    def set_(self: TrafficState, value: np.ndarray) -> None:
        getattr(self, kind)[:, index] = value

    return property(get, set_, doc=doc)


class TrafficState:
    """Vehicles of ``n_envs`` independent highway copies, ``n_vehicles`` slots each.

    Storage is three packed arrays (``f`` float64, ``i`` int64, ``b`` bool, shape [n_envs, rows, n_vehicles],
    so that each copy's data is contiguous for the kernel); the named fields below are writable [n_envs,
    n_vehicles] views of their rows. Vehicle order is meaningful: it is the order in
    which highway-env's road loops over its vehicles (decisions, collision pairs, tie-breaks).
    """

    __slots__ = ("b", "f", "i")

    x = _row("f", F_X, "Longitudinal position [m] (along +x).")
    y = _row("f", F_Y, "Lateral position [m]; lane k's centre is at lane0_y + k * lane_width.")
    heading = _row("f", F_HEADING, "Heading [rad] from +x.")
    speed = _row("f", F_SPEED, "Speed [m/s].")
    target_speed = _row("f", F_TARGET_SPEED, "Speed set-point [m/s] (controller or IDM desired speed).")
    timer = _row("f", F_TIMER, "MOBIL decision timer [s] (IDMVehicle.timer).")
    sin_beta = _row("f", F_SIN_BETA, "Sine of the slip angle beta = atan(tan(steering) / 2) last commanded.")
    acceleration = _row("f", F_ACCELERATION, "Last acceleration command [m/s^2].")
    impact_x = _row("f", F_IMPACT_X, "Pending impact displacement, x [m].")
    impact_y = _row("f", F_IMPACT_Y, "Pending impact displacement, y [m].")
    delta = _row("f", F_DELTA, "IDM velocity exponent used when this vehicle decides.")
    lane = _row("i", I_LANE, "Current (closest) lane index.")
    target_lane = _row("i", I_TARGET_LANE, "Lane the vehicle steers to.")
    speed_index = _row(
        "i", I_SPEED_INDEX, "Index of target_speed among TrafficParams.target_speeds (controlled)."
    )
    crashed = _row("b", B_CRASHED, "Whether the vehicle has collided.")
    controlled = _row(
        "b", B_CONTROLLED, "A UAV flown by meta-actions (an agent) rather than a background UAV."
    )
    autopilot = _row(
        "b", B_AUTOPILOT, "A controlled UAV currently flown by IDM + MOBIL instead of its actions."
    )
    active = _row("b", B_ACTIVE, "Present in the airspace; inactive slots are skipped everywhere.")
    has_impact = _row("b", B_HAS_IMPACT, "Whether impact_x / impact_y is pending.")

    def __init__(self, f: np.ndarray, i: np.ndarray, b: np.ndarray) -> None:
        if f.ndim != 3 or f.shape[1] != N_FLOAT or f.dtype != np.float64:
            raise ValueError(
                f"f must be float64 of shape (n_envs, {N_FLOAT}, n_vehicles), got {f.dtype} {f.shape}"
            )
        n_envs, n_vehicles = f.shape[0], f.shape[2]
        if i.shape != (n_envs, N_INT, n_vehicles) or i.dtype != np.int64:
            raise ValueError(
                f"i must be int64 of shape ({n_envs}, {N_INT}, {n_vehicles}), got {i.dtype} {i.shape}"
            )
        if b.shape != (n_envs, N_BOOL, n_vehicles) or b.dtype != np.bool_:
            raise ValueError(
                f"b must be bool of shape ({n_envs}, {N_BOOL}, {n_vehicles}), got {b.dtype} {b.shape}"
            )
        self.f = np.ascontiguousarray(f)
        self.i = np.ascontiguousarray(i)
        self.b = np.ascontiguousarray(b)

    @classmethod
    def empty(cls, n_envs: int, n_vehicles: int) -> TrafficState:
        """A state with every vehicle slot inactive."""
        if n_envs < 1 or n_vehicles < 1:
            raise ValueError(f"n_envs = {n_envs} and n_vehicles = {n_vehicles} must both be >= 1")
        f = np.zeros((n_envs, N_FLOAT, n_vehicles))
        f[:, F_DELTA] = 4.0
        i = np.zeros((n_envs, N_INT, n_vehicles), np.int64)
        return cls(f, i, np.zeros((n_envs, N_BOOL, n_vehicles), bool))

    @property
    def steering(self) -> np.ndarray:
        """Last steering angle delta [rad], [n_envs, n_vehicles]: delta = atan(2 tan(beta))."""
        sin_beta = self.sin_beta
        return np.arctan(2 * sin_beta / np.sqrt(1.0 - sin_beta * sin_beta))

    @property
    def shape(self) -> tuple[int, int]:
        """(n_envs, n_vehicles)."""
        return self.f.shape[0], self.f.shape[2]

    def copy(self) -> TrafficState:
        """A deep copy."""
        return TrafficState(self.f.copy(), self.i.copy(), self.b.copy())

    def env_arrays(self, e: int) -> dict[str, np.ndarray]:
        """Copies of every field of environment copy ``e`` (1-D arrays over vehicles)."""
        out = {name: self.f[e, k].copy() for k, name in enumerate(FLOAT_FIELDS)}
        out.update({name: self.i[e, k].copy() for k, name in enumerate(INT_FIELDS)})
        out.update({name: self.b[e, k].copy() for k, name in enumerate(BOOL_FIELDS)})
        return out

    def write_env(self, e: int, arrays: Mapping[str, np.ndarray], params: TrafficParams) -> None:
        """(Re)initialise environment copy ``e`` from 1-D arrays over its first n vehicles (n <= n_vehicles).

        The one-copy case of :meth:`write_envs` (same keys, defaults and checks).
        """
        n_envs = self.shape[0]
        if not 0 <= e < n_envs:
            raise ValueError(f"environment index e = {e} outside [0, {n_envs})")
        if "x" in arrays:
            x = np.asarray(arrays["x"], dtype=np.float64)
            if x.ndim != 1:
                raise ValueError(f"x must be 1-D with 1..{self.shape[1]} vehicles, got shape {x.shape}")
            # the other keys broadcast over the copies, so only x needs the copy axis
            arrays = {**arrays, "x": x[None]}
        self.write_envs(np.array([e]), arrays, params)

    def write_envs(
        self, envs: np.ndarray | Sequence[int], arrays: Mapping[str, np.ndarray], params: TrafficParams
    ) -> None:
        """(Re)initialise environment copies ``envs`` from [len(envs), n] arrays over their first n vehicles.

        Required keys: ``x`` (shape [len(envs), n], n <= n_vehicles), ``y``, ``speed``; every other value may
        also be a scalar or a length-n row shared by all copies. Optional, with defaults: ``heading`` (0);
        ``target_speed`` (the speed, snapped to the set-point grid for controlled UAVs as ``MDPVehicle``
        does); ``target_lane`` (the current lane); ``timer`` (highway-env's ``(x + y) pi mod
        LANE_CHANGE_DELAY``); ``delta`` (params.DELTA); ``controlled`` / ``autopilot`` / ``crashed`` (False);
        ``active`` (True). ``lane`` is derived from the pose (highway-env's closest lane) and, if given, must
        agree with it. Remaining slots become inactive; low-level commands and pending impacts are cleared.
        Every copy is checked before any is written: raises ValueError on an out-of-range lane, a negative or
        non-finite speed, or overlapping active vehicles (naming the first such copy and vehicle).
        """
        n_envs, n_vehicles = self.shape
        envs = np.asarray(envs, dtype=np.int64)
        if envs.ndim != 1 or envs.size == 0:
            raise ValueError(f"envs must be a non-empty 1-D sequence of copy indices, got shape {envs.shape}")
        out_of_range = np.flatnonzero((envs < 0) | (envs >= n_envs))
        if out_of_range.size:
            raise ValueError(f"environment index e = {envs[out_of_range[0]]} outside [0, {n_envs})")
        for key in ("x", "y", "speed"):
            if key not in arrays:
                raise ValueError(f"write_env needs key {key!r}")
        unknown = set(arrays) - _KNOWN_FIELDS
        if unknown:
            raise ValueError(f"write_env got unknown keys {sorted(unknown)}; known: {sorted(_KNOWN_FIELDS)}")
        x = np.asarray(arrays["x"], dtype=np.float64)
        shape = (envs.size, x.shape[-1] if x.ndim else 0)
        if x.shape != shape or not 1 <= shape[1] <= n_vehicles:
            raise ValueError(f"x must have shape ({envs.size}, 1..{n_vehicles}), got shape {x.shape}")

        def get(key: str, default: object, dtype: type) -> np.ndarray:
            value = np.asarray(arrays.get(key, default), dtype=dtype)
            if value.ndim == 0 or value.shape == shape[1:]:
                return np.broadcast_to(value, shape)
            if value.shape != shape:
                raise ValueError(f"{key} has shape {value.shape}; expected {shape} or {shape[1:]} like x")
            return value

        def first(bad: np.ndarray) -> tuple[int, int]:
            b, k = np.unravel_index(int(np.flatnonzero(bad)[0]), shape)
            return int(b), int(k)

        def for_kernel(value: np.ndarray) -> np.ndarray:
            # one compiled specialisation: C-contiguous, writable (broadcast views are neither); np.require only
            # where needed, since it costs more than the checks (the env core writes every episode of every copy)
            if value.flags.c_contiguous and value.flags.writeable:
                return value
            return np.require(value, requirements=["C", "W"])

        y = get("y", 0.0, np.float64)
        speed = get("speed", 0.0, np.float64)
        heading = get("heading", 0.0, np.float64)
        controlled = get("controlled", False, np.bool_)
        for name, values in (("x", x), ("y", y), ("heading", heading)):
            if not np.isfinite(values).all():
                b, k = first(~np.isfinite(values))
                raise ValueError(
                    f"env copy {envs[b]}, vehicle {k}: {name} = {float(values[b, k])!r} must be finite"
                )
        bad_speed = ~(speed >= 0) | ~np.isfinite(speed)
        if bad_speed.any():
            b, k = first(bad_speed)
            raise ValueError(
                f"env copy {envs[b]}, vehicle {k}: speed = {float(speed[b, k])!r} must be finite and >= 0 m/s"
            )
        lane = np.empty(shape, np.int64)
        target_speed = np.array(get("target_speed", speed, np.float64))
        if not np.isfinite(target_speed).all():
            raise ValueError(f"target_speed must be finite, got {target_speed}")
        speed_index = np.zeros(shape, np.int64)
        kx, ky, kheading = for_kernel(x), for_kernel(y), for_kernel(heading)
        _derive_lanes_and_set_points(
            kx, ky, kheading, for_kernel(controlled), target_speed, params._packed, params.lanes_count,
            params._target_speeds, lane, speed_index,
        )  # fmt: skip
        if "lane" in arrays:
            given = get("lane", 0, np.int64)
            self._check_lanes("lane", given, envs, params)
            if (given != lane).any():
                b, k = np.unravel_index(int(np.flatnonzero(given != lane)[0]), shape)
                raise ValueError(
                    f"env copy {envs[b]}, vehicle {k}: lane = {given[b, k]} but its position y = {y[b, k]} "
                    f"lies in lane {lane[b, k]}"
                )
        target_lane = get("target_lane", lane, np.int64)
        self._check_lanes("target_lane", target_lane, envs, params)
        if "speed_index" in arrays:
            speed_index = get("speed_index", 0, np.int64)
        timer = (
            get("timer", None, np.float64)
            if "timer" in arrays
            else ((x + y) * np.pi) % params.LANE_CHANGE_DELAY
        )
        active = get("active", True, np.bool_)
        length, width = params.vehicle_length, params.vehicle_width
        pair = _first_overlap(
            kx, ky, kheading, for_kernel(active), length, width, np.empty((5, 2)), np.empty((5, 2)),
        )  # fmt: skip
        if pair >= 0:
            b, j, k = np.unravel_index(pair, (shape[0], shape[1], shape[1]))
            raise ValueError(
                f"env copy {envs[b]}: vehicles {j} and {k} overlap at start: ({x[b, j]:.3f}, {y[b, j]:.3f}) "
                f"and ({x[b, k]:.3f}, {y[b, k]:.3f}) with {length} m x {width} m bodies"
            )

        n = shape[1]
        f = np.zeros((shape[0], N_FLOAT, n_vehicles))
        i = np.zeros((shape[0], N_INT, n_vehicles), np.int64)
        b = np.zeros((shape[0], N_BOOL, n_vehicles), bool)
        f[:, F_DELTA] = params.DELTA
        f[:, F_X, :n] = x
        f[:, F_Y, :n] = y
        f[:, F_HEADING, :n] = heading
        f[:, F_SPEED, :n] = speed
        f[:, F_TARGET_SPEED, :n] = target_speed
        f[:, F_TIMER, :n] = timer
        f[:, F_DELTA, :n] = get("delta", params.DELTA, np.float64)
        i[:, I_LANE, :n] = lane
        i[:, I_TARGET_LANE, :n] = target_lane
        i[:, I_SPEED_INDEX, :n] = speed_index
        b[:, B_CONTROLLED, :n] = controlled
        b[:, B_ACTIVE, :n] = active
        # the fields whose default is zero (False): only where given, as f and b start at zero
        for key, row in _ZERO_DEFAULT_FLOATS:
            if key in arrays:
                f[:, row, :n] = get(key, 0.0, np.float64)
        for key, row in _ZERO_DEFAULT_BOOLS:
            if key in arrays:
                b[:, row, :n] = get(key, False, np.bool_)
        self.f[envs], self.i[envs], self.b[envs] = f, i, b

    @staticmethod
    def _check_lanes(name: str, lanes: np.ndarray, envs: np.ndarray, params: TrafficParams) -> None:
        bad = (lanes < 0) | (lanes >= params.lanes_count)
        if bad.any():
            b, k = np.unravel_index(int(np.flatnonzero(bad)[0]), lanes.shape)
            raise ValueError(
                f"env copy {envs[b]}, vehicle {k}: {name} = {lanes[b, k]} "
                f"outside [0, {params.lanes_count - 1}]"
            )


@kernel
def _derive_lanes_and_set_points(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    controlled: np.ndarray,
    target_speed: np.ndarray,
    p: np.ndarray,
    lanes_count: int,
    target_speeds: np.ndarray,
    lane: np.ndarray,
    speed_index: np.ndarray,
) -> None:
    """Closest lane of every pose into ``lane``; controlled UAVs' ``target_speed`` snapped to the set-point
    grid in place, with its index into ``speed_index`` (``MDPVehicle``'s constructor)."""
    for b in range(x.shape[0]):
        for k in range(x.shape[1]):
            lane[b, k] = closest_lane(x[b, k], y[b, k], heading[b, k], -1, p, lanes_count)
            if controlled[b, k]:
                index = speed_to_index(target_speed[b, k], target_speeds)
                speed_index[b, k] = index
                target_speed[b, k] = target_speeds[index]


@kernel
def _first_overlap(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    active: np.ndarray,
    length: float,
    width: float,
    poly_a: np.ndarray,
    poly_b: np.ndarray,
) -> int:
    """Refuse initial bodies that already intersect (highway-env's static SAT test): the flat index
    ``(copy * n + j) * n + k`` of the first intersecting active pair j < k, or -1."""
    n = x.shape[1]
    diagonal = np.hypot(length, width)
    for b in range(x.shape[0]):
        for j in range(n):
            if not active[b, j]:
                continue
            for k in range(j + 1, n):
                if not active[b, k] or np.hypot(x[b, k] - x[b, j], y[b, k] - y[b, j]) > diagonal:
                    continue
                vehicle_polygon(
                    x[b, j], y[b, j], np.cos(heading[b, j]), np.sin(heading[b, j]), length, width, poly_a
                )
                vehicle_polygon(
                    x[b, k], y[b, k], np.cos(heading[b, k]), np.sin(heading[b, k]), length, width, poly_b
                )
                if are_polygons_intersecting(poly_a, poly_b, 0.0, 0.0, 0.0, 0.0)[0]:
                    return (b * n + j) * n + k
    return -1


def altitude_m(state: TrafficState, params: TrafficParams) -> np.ndarray:
    """Altitude z [m] of every vehicle, [n_envs, n_vehicles] (docs/MODEL.md section 2).

    ``params.altitude_m`` everywhere, or with ``lane_altitudes_m`` the lane altitudes interpolated linearly in
    the lateral position between lane centres (clamped beyond the outer lanes), so the altitude follows the
    lateral progress of a lane change.
    """
    if params.lane_altitudes_m is None:
        # empty and fill: np.full's Python-level wrapper costs more (the env asks every slot)
        z = np.empty(state.shape)
        z.fill(params.altitude_m)
        return z
    if params.lanes_count == 1:
        return np.full(state.shape, params.lane_altitudes_m[0])
    progress = (state.y - params.lane0_y) / params.lane_width
    return np.interp(
        progress, np.arange(params.lanes_count, dtype=np.float64), np.asarray(params.lane_altitudes_m)
    )


def velocities(state: TrafficState) -> tuple[np.ndarray, np.ndarray]:
    """(vx, vy) [m/s] of every vehicle: speed (cos psi, sin psi).

    As highway-env's ``Vehicle.velocity`` (used by its observations and IDM), which ignores the slip angle
    beta (its own TODO); the true ground velocity differs by the small angle beta during lane changes.
    """
    return state.speed * np.cos(state.heading), state.speed * np.sin(state.heading)
