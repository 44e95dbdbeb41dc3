"""Parameters of the aerial highway traffic engine (highway-env 1.12 constants, docs/MODEL.md section 5)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from skylane.validation import ConfigError, _Section, param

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


@dataclass(frozen=True)
class TrafficParams(_Section):
    """Geometry, rates and behaviour constants of the aerial highway.

    Upper-case fields carry highway-env 1.12's names and defaults (``ControlledVehicle``, ``IDMVehicle``,
    ``Vehicle``), so a reader can check them against its source line by line.
    """

    lanes_count: int = param(5, lo=1, hi=1000)
    """Number of parallel lanes (>= 1); lane 0 is the leftmost (highway-env's lane 0)."""
    lane_width: float = param(4.0, lo=0.0, lo_open=True, hi=1e3)
    """Lane width [m] (highway-env's ``StraightLane.DEFAULT_WIDTH``)."""
    lane0_y: float = param(492.0, lo=-1e7, hi=1e7)
    """Lateral position of lane 0's centre [m]; lane k's centre is ``lane0_y + k * lane_width`` (docs/MODEL.md section 2)."""
    altitude_m: float = param(100.0, lo=0.0, hi=1e5)
    """Altitude of every lane [m] when ``lane_altitudes_m`` is None."""
    lane_altitudes_m: tuple[float, ...] | None = param(None, lo=0.0, hi=1e5)
    """One altitude per lane [m] (stacked 3-D highway); the altitude follows the lateral position linearly."""
    vehicle_length: float = param(5.0, lo=0.0, lo_open=True, hi=1e3)
    """UAV body length [m] (highway-env's ``Vehicle.LENGTH``; also the bicycle model's wheelbase)."""
    vehicle_width: float = param(2.0, lo=0.0, lo_open=True, hi=1e3)
    """UAV body width [m] (highway-env's ``Vehicle.WIDTH``)."""
    target_speeds: tuple[float, ...] = param((5.0, 10.0, 15.0, 20.0), lo=0.0)
    """Evenly spaced set-points of FASTER / SLOWER [m/s] (``DiscreteMetaAction.target_speeds``)."""
    top_speed: float | None = param(None)
    """The highest set-point FASTER may reach [m/s], one of ``target_speeds`` (None: the last; skylane's
    ``uavs.target_speed_mode = "cap"``, not in highway-env). The speed grid itself stays whole, so speed_to_index
    and the speed reward see the same set-points."""
    simulation_frequency: int = param(15, lo=1, hi=10_000)
    """Physics rate [Hz]; dt = 1 / simulation_frequency."""
    policy_frequency: int = param(1, lo=1, hi=10_000)
    """Decision rate [Hz]; a slot runs simulation_frequency // policy_frequency substeps."""
    speed_limit: float = param(30.0, lo=0.0, lo_open=True, hi=1e4)
    """Lane speed limit [m/s]; IDM clips target speeds to [0, speed_limit] (highway-env's highway: 30)."""
    road_length: float = param(10_000.0, lo=0.0, lo_open=True, hi=1e9)
    """Lane length [m] from x = 0 (``RoadNetwork.straight_road_network`` default); bounds reachability."""
    enable_lane_change: bool = param(True)
    """Whether IDM-driven vehicles may change lanes with MOBIL (``IDMVehicle.enable_lane_change``)."""

    # ControlledVehicle (vehicle/controller.py)
    KP_A: float = param(1 / 0.6, lo=0.0, lo_open=True, hi=1e4)
    """Speed controller gain [1/s] (1 / TAU_ACC)."""
    KP_HEADING: float = param(1 / 0.2, lo=0.0, lo_open=True, hi=1e4)
    """Heading controller gain [1/s] (1 / TAU_HEADING)."""
    KP_LATERAL: float = param(1 / 0.6, lo=0.0, lo_open=True, hi=1e4)
    """Lateral position controller gain [1/s] (1 / TAU_LATERAL)."""
    MAX_STEERING_ANGLE: float = param(math.pi / 3, lo=0.0, lo_open=True, hi=math.pi / 2)
    """Steering saturation [rad]."""
    # Vehicle (vehicle/kinematics.py)
    MAX_SPEED: float = param(40.0, lo=0.0, lo_open=True, hi=1e4)
    """Speed above which acceleration is clipped [m/s]."""
    MIN_SPEED: float = param(-40.0, lo=-1e4, hi=0.0)
    """Speed below which deceleration is clipped [m/s]."""
    # IDMVehicle (vehicle/behavior.py)
    ACC_MAX: float = param(6.0, lo=0.0, lo_open=True, hi=1e4)
    """IDM maximum acceleration magnitude [m/s^2]."""
    COMFORT_ACC_MAX: float = param(3.0, lo=0.0, lo_open=True, hi=1e4)
    """IDM desired maximum acceleration [m/s^2]."""
    COMFORT_ACC_MIN: float = param(-5.0, lo=-1e4, lo_open=True, hi=0.0)
    """IDM desired maximum deceleration [m/s^2]."""
    DISTANCE_WANTED: float = param(5.0 + 5.0, lo=0.0, hi=1e4)
    """IDM jam distance [m] (5 + ControlledVehicle.LENGTH in highway-env)."""
    TIME_WANTED: float = param(1.5, lo=0.0, lo_open=True, hi=1e4)
    """IDM desired time gap [s]."""
    DELTA: float = param(4.0, lo=0.0, lo_open=True, hi=1e4)
    """IDM velocity exponent of UAVs flown by the autopilot."""
    DELTA_RANGE: tuple[float, float] = param((3.5, 4.5), lo=0.0, lo_open=True, hi=100.0, hi_open=True)
    """Range of the randomised exponent of background UAVs (``IDMVehicle.randomize_behavior``)."""
    POLITENESS: float = param(0.0, lo=0.0, hi=1.0)
    """MOBIL politeness in [0, 1]."""
    LANE_CHANGE_MIN_ACC_GAIN: float = param(0.2, lo=-1e4, hi=1e4)
    """MOBIL minimum acceleration gain [m/s^2]."""
    LANE_CHANGE_MAX_BRAKING_IMPOSED: float = param(2.0, lo=0.0, hi=1e4)
    """MOBIL maximum braking imposed on the new follower [m/s^2]."""
    LANE_CHANGE_DELAY: float = param(1.0, lo=0.0, hi=1e4)
    """Period of MOBIL decisions [s]."""

    _packed: np.ndarray = field(init=False, repr=False, compare=False)
    _target_speeds: np.ndarray = field(init=False, repr=False, compare=False)
    _top_index: int = field(init=False, repr=False, compare=False)

    def _check(self) -> None:
        """The checks no single field's range expresses (each field's own range is its ``param``)."""
        speeds = np.asarray(self.target_speeds, dtype=np.float64)
        steps = np.diff(speeds)
        if speeds.size < 2 or np.any(steps <= 0):
            raise ConfigError(
                "target_speeds",
                list(self.target_speeds),
                "at least 2 strictly increasing, evenly spaced speeds",
            )
        # highway-env's MDPVehicle.speed_to_index maps a speed to the nearest set-point by interpolation,
        # which is only the nearest entry when the set-points are evenly spaced.
        if not np.allclose(steps, steps[0], rtol=1e-9, atol=0.0):
            raise ConfigError(
                "target_speeds",
                list(self.target_speeds),
                "evenly spaced speeds (highway-env's MDPVehicle.speed_to_index assumes a uniform grid)",
            )
        if self.top_speed is not None and self.top_speed not in self.target_speeds:
            raise ConfigError("top_speed", self.top_speed, f"one of target_speeds {list(self.target_speeds)}")
        if self.lane_altitudes_m is not None and len(self.lane_altitudes_m) != self.lanes_count:
            raise ConfigError(
                "lane_altitudes_m",
                list(self.lane_altitudes_m),
                f"one altitude per lane (lanes_count = {self.lanes_count} values)",
            )
        if self.simulation_frequency % self.policy_frequency:
            raise ConfigError(
                "simulation_frequency",
                self.simulation_frequency,
                f"a multiple of policy_frequency = {self.policy_frequency} (whole substeps per slot)",
            )
        low, high = self.DELTA_RANGE
        if not low <= high:
            raise ConfigError("DELTA_RANGE", list(self.DELTA_RANGE), "[low, high] with low <= high")

    def __post_init__(self) -> None:
        super().__post_init__()  # every field against its param range, then _check
        speeds = np.asarray(self.target_speeds, dtype=np.float64)
        top = len(speeds) - 1 if self.top_speed is None else self.target_speeds.index(self.top_speed)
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
