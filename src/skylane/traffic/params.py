"""Parameters of the aerial highway traffic engine (highway-env 1.12 constants, docs/MODEL.md section 5)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Positions of the constants inside the packed float64 vector handed to the numba kernels. A single array
# (rather than ~25 scalar arguments) keeps numba's per-call dispatch cost to a few microseconds.
P_LANE0_Y = 0
P_LANE_WIDTH = 1
P_LENGTH = 2
P_WIDTH = 3
P_DT = 4
P_SPEED_LIMIT = 5
P_ROAD_LENGTH = 6
P_ACC_MAX = 7
P_COMFORT_ACC_MAX = 8
P_COMFORT_ACC_MIN = 9
P_DISTANCE_WANTED = 10
P_TIME_WANTED = 11
P_POLITENESS = 12
P_MIN_ACC_GAIN = 13
P_MAX_BRAKING_IMPOSED = 14
P_LANE_CHANGE_DELAY = 15
P_KP_A = 16
P_KP_HEADING = 17
P_KP_LATERAL = 18
P_MAX_STEERING_ANGLE = 19
P_MAX_SPEED = 20
P_MIN_SPEED = 21
P_ENABLE_LANE_CHANGE = 22
P_LANE_VEHICLE_LENGTH = 23
P_SIN_BETA_MAX = 24
N_PARAMS = 25


def _check_range(name: str, value: float, low: float, high: float, *, low_open: bool = False) -> None:
    ok = (low < value if low_open else low <= value) and value <= high and math.isfinite(value)
    if not ok:
        bracket = "(" if low_open else "["
        raise ValueError(
            f"TrafficParams.{name} = {value!r} is outside the allowed range {bracket}{low}, {high}]"
        )


@dataclass(frozen=True)
class TrafficParams:
    """Geometry, rates and behaviour constants of the aerial highway.

    Upper-case fields carry highway-env 1.12's names and defaults (``ControlledVehicle``, ``IDMVehicle``,
    ``Vehicle``), so a reader can check them against its source line by line.
    """

    lanes_count: int = 5
    """Number of parallel lanes (>= 1); lane 0 is the leftmost (highway-env's lane 0)."""
    lane_width: float = 4.0
    """Lane width [m] (highway-env's ``StraightLane.DEFAULT_WIDTH``)."""
    lane0_y: float = 492.0
    """Lateral position of lane 0's centre [m]; lane k's centre is ``lane0_y + k * lane_width`` (docs/MODEL.md section 2)."""
    altitude_m: float = 100.0
    """Altitude of every lane [m] when ``lane_altitudes_m`` is None."""
    lane_altitudes_m: tuple[float, ...] | None = None
    """One altitude per lane [m] (stacked 3-D highway); the altitude follows the lateral position linearly."""
    vehicle_length: float = 5.0
    """UAV body length [m] (highway-env's ``Vehicle.LENGTH``; also the bicycle model's wheelbase)."""
    vehicle_width: float = 2.0
    """UAV body width [m] (highway-env's ``Vehicle.WIDTH``)."""
    target_speeds: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0)
    """Evenly spaced set-points of FASTER / SLOWER [m/s] (``DiscreteMetaAction.target_speeds``)."""
    top_speed: float | None = None
    """The highest set-point FASTER may reach [m/s], one of ``target_speeds`` (None: the last; skylane's
    ``uavs.target_speed_mode = "cap"``, not in highway-env). The speed grid itself stays whole, so speed_to_index
    and the speed reward see the same set-points."""
    simulation_frequency: int = 15
    """Physics rate [Hz]; dt = 1 / simulation_frequency."""
    policy_frequency: int = 1
    """Decision rate [Hz]; a slot runs simulation_frequency // policy_frequency substeps."""
    speed_limit: float = 30.0
    """Lane speed limit [m/s]; IDM clips target speeds to [0, speed_limit] (highway-env's highway: 30)."""
    road_length: float = 10_000.0
    """Lane length [m] from x = 0 (``RoadNetwork.straight_road_network`` default); bounds reachability."""
    enable_lane_change: bool = True
    """Whether IDM-driven vehicles may change lanes with MOBIL (``IDMVehicle.enable_lane_change``)."""

    # ControlledVehicle (vehicle/controller.py)
    KP_A: float = 1 / 0.6
    """Speed controller gain [1/s] (1 / TAU_ACC)."""
    KP_HEADING: float = 1 / 0.2
    """Heading controller gain [1/s] (1 / TAU_HEADING)."""
    KP_LATERAL: float = 1 / 0.6
    """Lateral position controller gain [1/s] (1 / TAU_LATERAL)."""
    MAX_STEERING_ANGLE: float = math.pi / 3
    """Steering saturation [rad]."""
    # Vehicle (vehicle/kinematics.py)
    MAX_SPEED: float = 40.0
    """Speed above which acceleration is clipped [m/s]."""
    MIN_SPEED: float = -40.0
    """Speed below which deceleration is clipped [m/s]."""
    # IDMVehicle (vehicle/behavior.py)
    ACC_MAX: float = 6.0
    """IDM maximum acceleration magnitude [m/s^2]."""
    COMFORT_ACC_MAX: float = 3.0
    """IDM desired maximum acceleration [m/s^2]."""
    COMFORT_ACC_MIN: float = -5.0
    """IDM desired maximum deceleration [m/s^2]."""
    DISTANCE_WANTED: float = 5.0 + 5.0
    """IDM jam distance [m] (5 + ControlledVehicle.LENGTH in highway-env)."""
    TIME_WANTED: float = 1.5
    """IDM desired time gap [s]."""
    DELTA: float = 4.0
    """IDM velocity exponent of UAVs flown by the autopilot."""
    DELTA_RANGE: tuple[float, float] = (3.5, 4.5)
    """Range of the randomised exponent of background UAVs (``IDMVehicle.randomize_behavior``)."""
    POLITENESS: float = 0.0
    """MOBIL politeness in [0, 1]."""
    LANE_CHANGE_MIN_ACC_GAIN: float = 0.2
    """MOBIL minimum acceleration gain [m/s^2]."""
    LANE_CHANGE_MAX_BRAKING_IMPOSED: float = 2.0
    """MOBIL maximum braking imposed on the new follower [m/s^2]."""
    LANE_CHANGE_DELAY: float = 1.0
    """Period of MOBIL decisions [s]."""

    _packed: np.ndarray = field(init=False, repr=False, compare=False)
    _target_speeds: np.ndarray = field(init=False, repr=False, compare=False)
    _top_index: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.lanes_count, (int, np.integer)) or not 1 <= self.lanes_count <= 1000:
            raise ValueError(
                f"TrafficParams.lanes_count = {self.lanes_count!r} must be an integer in [1, 1000]"
            )
        for name in ("simulation_frequency", "policy_frequency"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or not 1 <= value <= 10_000:
                raise ValueError(f"TrafficParams.{name} = {value!r} must be an integer in [1, 10000]")
        if self.simulation_frequency % self.policy_frequency != 0:
            raise ValueError(
                f"TrafficParams.simulation_frequency = {self.simulation_frequency} must be a multiple of "
                f"policy_frequency = {self.policy_frequency} (whole substeps per slot)"
            )
        _check_range("lane_width", self.lane_width, 0.0, 1e3, low_open=True)
        _check_range("lane0_y", self.lane0_y, -1e7, 1e7)
        _check_range("altitude_m", self.altitude_m, 0.0, 1e5)
        _check_range("vehicle_length", self.vehicle_length, 0.0, 1e3, low_open=True)
        _check_range("vehicle_width", self.vehicle_width, 0.0, 1e3, low_open=True)
        _check_range("speed_limit", self.speed_limit, 0.0, 1e4, low_open=True)
        _check_range("road_length", self.road_length, 0.0, 1e9, low_open=True)
        for name in (
            "KP_A",
            "KP_HEADING",
            "KP_LATERAL",
            "ACC_MAX",
            "COMFORT_ACC_MAX",
            "TIME_WANTED",
            "DELTA",
        ):
            _check_range(name, getattr(self, name), 0.0, 1e4, low_open=True)
        _check_range("MAX_STEERING_ANGLE", self.MAX_STEERING_ANGLE, 0.0, math.pi / 2, low_open=True)
        _check_range("MAX_SPEED", self.MAX_SPEED, 0.0, 1e4, low_open=True)
        _check_range("MIN_SPEED", self.MIN_SPEED, -1e4, 0.0)
        _check_range("COMFORT_ACC_MIN", self.COMFORT_ACC_MIN, -1e4, 0.0, low_open=True)
        _check_range("DISTANCE_WANTED", self.DISTANCE_WANTED, 0.0, 1e4)
        _check_range("POLITENESS", self.POLITENESS, 0.0, 1.0)
        _check_range("LANE_CHANGE_MIN_ACC_GAIN", self.LANE_CHANGE_MIN_ACC_GAIN, -1e4, 1e4)
        _check_range("LANE_CHANGE_MAX_BRAKING_IMPOSED", self.LANE_CHANGE_MAX_BRAKING_IMPOSED, 0.0, 1e4)
        _check_range("LANE_CHANGE_DELAY", self.LANE_CHANGE_DELAY, 0.0, 1e4)
        low, high = self.DELTA_RANGE
        if not (0 < low <= high < 100):
            raise ValueError(
                f"TrafficParams.DELTA_RANGE = {self.DELTA_RANGE!r} must satisfy 0 < low <= high < 100"
            )

        speeds = np.asarray(self.target_speeds, dtype=np.float64)
        if (
            speeds.ndim != 1
            or speeds.size < 2
            or not np.all(np.isfinite(speeds))
            or np.any(np.diff(speeds) <= 0)
        ):
            raise ValueError(
                f"TrafficParams.target_speeds = {self.target_speeds!r} must hold >= 2 finite, strictly "
                "increasing speeds"
            )
        # highway-env's MDPVehicle.speed_to_index maps a speed to the nearest set-point by interpolation,
        # which is only the nearest entry when the set-points are evenly spaced.
        steps = np.diff(speeds)
        if not np.allclose(steps, steps[0], rtol=1e-9, atol=0.0):
            raise ValueError(
                f"TrafficParams.target_speeds = {self.target_speeds!r} must be evenly spaced (highway-env's "
                "MDPVehicle.speed_to_index assumes a uniform grid)"
            )
        if speeds[0] < 0:
            raise ValueError(f"TrafficParams.target_speeds = {self.target_speeds!r} must be >= 0")
        if self.lane_altitudes_m is not None:
            alts = tuple(float(a) for a in self.lane_altitudes_m)
            if len(alts) != self.lanes_count:
                raise ValueError(
                    f"TrafficParams.lane_altitudes_m has {len(alts)} values; expected one per lane "
                    f"(lanes_count = {self.lanes_count})"
                )
            for k, a in enumerate(alts):
                _check_range(f"lane_altitudes_m[{k}]", a, 0.0, 1e5)
            object.__setattr__(self, "lane_altitudes_m", alts)
        object.__setattr__(self, "target_speeds", tuple(float(s) for s in speeds))
        top = len(speeds) - 1
        if self.top_speed is not None:
            hits = np.flatnonzero(speeds == float(self.top_speed))
            if not hits.size:
                raise ValueError(
                    f"TrafficParams.top_speed = {self.top_speed!r} must be one of target_speeds {self.target_speeds}"
                )
            top = int(hits[0])
        object.__setattr__(self, "_top_index", top)

        packed = np.empty(N_PARAMS, dtype=np.float64)
        packed[P_LANE0_Y] = self.lane0_y
        packed[P_LANE_WIDTH] = self.lane_width
        packed[P_LENGTH] = self.vehicle_length
        packed[P_WIDTH] = self.vehicle_width
        packed[P_DT] = 1 / self.simulation_frequency
        packed[P_SPEED_LIMIT] = self.speed_limit
        packed[P_ROAD_LENGTH] = self.road_length
        packed[P_ACC_MAX] = self.ACC_MAX
        packed[P_COMFORT_ACC_MAX] = self.COMFORT_ACC_MAX
        packed[P_COMFORT_ACC_MIN] = self.COMFORT_ACC_MIN
        packed[P_DISTANCE_WANTED] = self.DISTANCE_WANTED
        packed[P_TIME_WANTED] = self.TIME_WANTED
        packed[P_POLITENESS] = self.POLITENESS
        packed[P_MIN_ACC_GAIN] = self.LANE_CHANGE_MIN_ACC_GAIN
        packed[P_MAX_BRAKING_IMPOSED] = self.LANE_CHANGE_MAX_BRAKING_IMPOSED
        packed[P_LANE_CHANGE_DELAY] = self.LANE_CHANGE_DELAY
        packed[P_KP_A] = self.KP_A
        packed[P_KP_HEADING] = self.KP_HEADING
        packed[P_KP_LATERAL] = self.KP_LATERAL
        packed[P_MAX_STEERING_ANGLE] = self.MAX_STEERING_ANGLE
        packed[P_MAX_SPEED] = self.MAX_SPEED
        packed[P_MIN_SPEED] = self.MIN_SPEED
        packed[P_ENABLE_LANE_CHANGE] = 1.0 if self.enable_lane_change else 0.0
        # highway-env's AbstractLane.VEHICLE_LENGTH (on_lane / reachability margins) is the vehicle length.
        packed[P_LANE_VEHICLE_LENGTH] = self.vehicle_length
        # slip angle of the saturated steering, beta = atan(tan(MAX_STEERING_ANGLE) / 2)
        beta_max = math.atan(0.5 * math.tan(self.MAX_STEERING_ANGLE))
        packed[P_SIN_BETA_MAX] = math.sin(beta_max)
        packed.setflags(write=False)
        speeds.setflags(write=False)
        object.__setattr__(self, "_packed", packed)
        object.__setattr__(self, "_target_speeds", speeds)

    @property
    def substeps_per_slot(self) -> int:
        """Physics substeps per policy slot (highway-env's ``simulation_frequency // policy_frequency``)."""
        return self.simulation_frequency // self.policy_frequency

    @property
    def dt(self) -> float:
        """Physics time step [s]."""
        return 1 / self.simulation_frequency

    def lane_center_y(self, lane: int | np.ndarray) -> float | np.ndarray:
        """Lateral position of the centre of lane ``lane`` [m]."""
        return self.lane0_y + lane * self.lane_width
