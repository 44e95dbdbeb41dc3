"""Struct-of-arrays state of the aerial highway over [n_envs, n_vehicles]."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .collisions import are_polygons_intersecting, vehicle_polygon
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
from .meta_actions import speed_to_index
from .params import TrafficParams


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

        Required keys: ``x``, ``y``, ``speed``. Optional, with defaults: ``heading`` (0); ``target_speed``
        (the speed, snapped to the set-point grid for controlled UAVs as ``MDPVehicle`` does);
        ``target_lane`` (the current lane); ``timer`` (highway-env's ``(x + y) pi mod LANE_CHANGE_DELAY``);
        ``delta`` (params.DELTA); ``controlled`` / ``autopilot`` / ``crashed`` (False); ``active`` (True).
        ``lane`` is derived from the pose (highway-env's closest lane) and, if given, must agree with it.
        Remaining slots become inactive; low-level commands and pending impacts are cleared. Raises
        ValueError on an out-of-range lane, a negative or non-finite speed, or overlapping active vehicles.
        """
        n_envs, n_vehicles = self.shape
        if not 0 <= e < n_envs:
            raise ValueError(f"environment index e = {e} outside [0, {n_envs})")
        for key in ("x", "y", "speed"):
            if key not in arrays:
                raise ValueError(f"write_env needs key {key!r}")
        known = set(FLOAT_FIELDS) | set(INT_FIELDS) | set(BOOL_FIELDS)
        unknown = set(arrays) - known
        if unknown:
            raise ValueError(f"write_env got unknown keys {sorted(unknown)}; known: {sorted(known)}")
        x = np.asarray(arrays["x"], dtype=np.float64)
        n = x.shape[0]
        if x.ndim != 1 or not 1 <= n <= n_vehicles:
            raise ValueError(f"x must be 1-D with 1..{n_vehicles} vehicles, got shape {x.shape}")

        def get(key: str, default: object, dtype: type) -> np.ndarray:
            value = np.asarray(arrays.get(key, default), dtype=dtype)
            value = np.broadcast_to(value, (n,)) if value.ndim == 0 else value
            if value.shape != (n,):
                raise ValueError(f"{key} has shape {value.shape}; expected ({n},) like x")
            return value

        y = get("y", 0.0, np.float64)
        speed = get("speed", 0.0, np.float64)
        heading = get("heading", 0.0, np.float64)
        controlled = get("controlled", False, np.bool_)
        for name, values in (("x", x), ("y", y), ("heading", heading)):
            if not np.all(np.isfinite(values)):
                raise ValueError(f"{name} must be finite, got {values}")
        if not np.all(np.isfinite(speed)) or np.any(speed < 0):
            bad = int(np.flatnonzero(~(speed >= 0) | ~np.isfinite(speed))[0])
            raise ValueError(f"vehicle {bad}: speed = {speed[bad]!r} must be finite and >= 0 m/s")
        p = params._packed
        lane = np.array(
            [closest_lane(x[k], y[k], heading[k], -1, p, params.lanes_count) for k in range(n)], np.int64
        )
        if "lane" in arrays:
            given = get("lane", 0, np.int64)
            self._check_lanes("lane", given, params)
            if np.any(given != lane):
                k = int(np.flatnonzero(given != lane)[0])
                raise ValueError(
                    f"vehicle {k}: lane = {given[k]} but its position y = {y[k]} lies in lane {lane[k]}"
                )
        target_lane = get("target_lane", lane, np.int64)
        self._check_lanes("target_lane", target_lane, params)
        target_speed = np.array(get("target_speed", speed, np.float64))
        if not np.all(np.isfinite(target_speed)):
            raise ValueError(f"target_speed must be finite, got {target_speed}")
        speed_index = np.zeros(n, np.int64)
        for k in np.flatnonzero(controlled):
            speed_index[k] = speed_to_index(target_speed[k], params._target_speeds)
            target_speed[k] = params._target_speeds[speed_index[k]]
        if "speed_index" in arrays:
            speed_index = get("speed_index", 0, np.int64)
        default_timer = ((x + y) * np.pi) % params.LANE_CHANGE_DELAY
        timer = get("timer", default_timer, np.float64)
        active = get("active", True, np.bool_)
        self._check_overlaps(x, y, heading, active, params)

        self.f[e] = 0.0
        self.i[e] = 0
        self.b[e] = False
        self.f[e, F_DELTA] = params.DELTA
        self.f[e, F_X, :n] = x
        self.f[e, F_Y, :n] = y
        self.f[e, F_HEADING, :n] = heading
        self.f[e, F_SPEED, :n] = speed
        self.f[e, F_TARGET_SPEED, :n] = target_speed
        self.f[e, F_TIMER, :n] = timer
        self.f[e, F_DELTA, :n] = get("delta", params.DELTA, np.float64)
        self.f[e, F_SIN_BETA, :n] = get("sin_beta", 0.0, np.float64)
        self.f[e, F_ACCELERATION, :n] = get("acceleration", 0.0, np.float64)
        self.f[e, F_IMPACT_X, :n] = get("impact_x", 0.0, np.float64)
        self.f[e, F_IMPACT_Y, :n] = get("impact_y", 0.0, np.float64)
        self.i[e, I_LANE, :n] = lane
        self.i[e, I_TARGET_LANE, :n] = target_lane
        self.i[e, I_SPEED_INDEX, :n] = speed_index
        self.b[e, B_CRASHED, :n] = get("crashed", False, np.bool_)
        self.b[e, B_CONTROLLED, :n] = controlled
        self.b[e, B_AUTOPILOT, :n] = get("autopilot", False, np.bool_)
        self.b[e, B_ACTIVE, :n] = active
        self.b[e, B_HAS_IMPACT, :n] = get("has_impact", False, np.bool_)

    @staticmethod
    def _check_lanes(name: str, lanes: np.ndarray, params: TrafficParams) -> None:
        bad = np.flatnonzero((lanes < 0) | (lanes >= params.lanes_count))
        if bad.size:
            k = int(bad[0])
            raise ValueError(f"vehicle {k}: {name} = {lanes[k]} outside [0, {params.lanes_count - 1}]")

    @staticmethod
    def _check_overlaps(
        x: np.ndarray, y: np.ndarray, heading: np.ndarray, active: np.ndarray, params: TrafficParams
    ) -> None:
        """Refuse initial bodies that already intersect (highway-env's static SAT test)."""
        length, width = params.vehicle_length, params.vehicle_width
        diagonal = np.hypot(length, width)
        poly_a = np.empty((5, 2))
        poly_b = np.empty((5, 2))
        idx = np.flatnonzero(active)
        for ai, j in enumerate(idx):
            for k in idx[ai + 1 :]:
                if np.hypot(x[k] - x[j], y[k] - y[j]) > diagonal:
                    continue
                vehicle_polygon(x[j], y[j], np.cos(heading[j]), np.sin(heading[j]), length, width, poly_a)
                vehicle_polygon(x[k], y[k], np.cos(heading[k]), np.sin(heading[k]), length, width, poly_b)
                if are_polygons_intersecting(poly_a, poly_b, 0.0, 0.0, 0.0, 0.0)[0]:
                    raise ValueError(
                        f"vehicles {j} and {k} overlap at start: ({x[j]:.3f}, {y[j]:.3f}) and "
                        f"({x[k]:.3f}, {y[k]:.3f}) "
                        f"with {length} m x {width} m bodies"
                    )


def altitude_m(state: TrafficState, params: TrafficParams) -> np.ndarray:
    """Altitude z [m] of every vehicle, [n_envs, n_vehicles] (SPEC section 2).

    ``params.altitude_m`` everywhere, or with ``lane_altitudes_m`` the lane altitudes interpolated linearly in
    the lateral position between lane centres (clamped beyond the outer lanes), so the altitude follows the
    lateral progress of a lane change.
    """
    if params.lane_altitudes_m is None:
        return np.full(state.shape, params.altitude_m)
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
