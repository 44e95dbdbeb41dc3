"""Unit tests of skylane.traffic against values worked out by hand from highway-env's formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skylane.traffic import (
    FASTER,
    IDLE,
    LANE_LEFT,
    LANE_RIGHT,
    NO_ACTION,
    SLOWER,
    TrafficParams,
    TrafficState,
    altitude_m,
    apply_meta_actions,
    reference_trace,
    spawn_env,
    step_slot,
    step_substeps,
    velocities,
)
from skylane.traffic.collisions import are_polygons_intersecting, vehicle_polygon
from skylane.traffic.controllers import steering_control
from skylane.traffic.idm import desired_gap, free_road_acceleration, idm_acceleration, neighbour_vehicles
from skylane.traffic.kinematics import wrap_to_pi
from skylane.traffic.spawn import spawn_envs
from skylane.traffic.speeds import speed_to_index
from skylane.validation import ConfigError

P = TrafficParams()  # lane k centre at y = 492 + 4 k, target speeds 5, 10, 15, 20


def _state(params: TrafficParams = P, n_envs: int = 1, **arrays) -> TrafficState:
    n = len(arrays["x"])
    state = TrafficState.empty(n_envs, n)
    for e in range(n_envs):
        state.write_env(e, {k: np.asarray(v) for k, v in arrays.items()}, params)
    return state


def _directions(state: TrafficState) -> tuple[np.ndarray, np.ndarray]:
    return np.cos(state.heading[0]), np.sin(state.heading[0])


def _idm(st: TrafficState, ego: int, front: int, delta: float = 4.0) -> float:
    c, s = _directions(st)
    free = free_road_acceleration(st.f[0], ego, delta, P._packed) if ego >= 0 else 0.0
    return idm_acceleration(st.f[0], c, s, ego, front, free, P._packed)


# ---------------------------------------------------------------- IDM


def test_idm_free_road_and_interaction() -> None:
    # ego 20 m/s wanting 30 m/s, leader 30 m ahead at 20 m/s, same lane
    st = _state(x=[0.0, 30.0], y=[500.0, 500.0], speed=[20.0, 20.0], target_speed=[30.0, 20.0])
    c, s = _directions(st)
    p = P._packed
    free = _idm(st, 0, -1)
    # 3 * (1 - (20/30)^4) = 3 * 65/81 = 2.407407...
    assert free == pytest.approx(195 / 81, abs=1e-12)
    # d* = 10 + 20 * 1.5 + 0 = 40 (no closing speed); 3 * (40/30)^2 = 16/3
    assert desired_gap(st.f[0], c, s, 0, 1, p) == pytest.approx(40.0, abs=1e-12)
    assert _idm(st, 0, 1) == pytest.approx(195 / 81 - 16 / 3, abs=1e-12)
    # no ego vehicle (-1): highway-env returns 0
    assert _idm(st, -1, 1) == 0.0


def test_idm_desired_gap_closing_speed_and_speed_limit() -> None:
    # ego 20 m/s closing on a 15 m/s leader: d* = 10 + 30 + 20 * 5 / (2 sqrt(15)) = 40 + 12.9099...
    st = _state(x=[0.0, 50.0], y=[500.0, 500.0], speed=[20.0, 15.0], target_speed=[45.0, 15.0])
    c, s = _directions(st)
    assert desired_gap(st.f[0], c, s, 0, 1, P._packed) == pytest.approx(
        40 + 100 / (2 * math.sqrt(15)), abs=1e-12
    )
    # a 45 m/s wish is clipped to the 30 m/s speed limit: 3 * (1 - (20/30)^4)
    assert _idm(st, 0, -1) == pytest.approx(195 / 81, abs=1e-12)


def test_neighbours_use_a_one_metre_margin_and_skip_inactive() -> None:
    # lane 2 centre y = 500. Vehicle 1 at y = 502.9 is within 4/2 + 1 = 3 m of it, vehicle 2 at 503.1 is not.
    st = _state(
        x=[100.0, 120.0, 110.0, 90.0, 140.0],
        y=[500.0, 502.9, 503.1, 500.0, 500.0],
        speed=[10.0] * 5,
        active=[True, True, True, True, False],
    )
    front, rear = neighbour_vehicles(st.f[0], st.b[0], 0, 2, P._packed)
    assert (front, rear) == (1, 3)  # vehicle 4 would be ahead too but is inactive
    # the lanes start at x = 0: a vehicle more than one body length before it is on no lane (on_lane)
    st.x[0, 3] = -5.5
    assert neighbour_vehicles(st.f[0], st.b[0], 0, 2, P._packed) == (1, -1)


# ---------------------------------------------------------------- controllers and kinematics


def test_steering_control_small_offset_by_hand() -> None:
    # 0.3 m left of the target lane centre (y - y_target = -0.3) at 10 m/s, heading 0
    lateral_speed = -(1 / 0.6) * -0.3  # 0.5 m/s
    heading_ref = math.asin(lateral_speed / 10)  # 0.05002 rad, inside +-pi/4
    heading_rate = 5.0 * heading_ref  # 0.25010 rad/s
    sin_slip = 5.0 / 2 / 10 * heading_rate  # 0.062526
    got = steering_control(500.0 - 0.3, 0.0, 10.0, 2, P._packed)
    assert got == pytest.approx(sin_slip, abs=1e-12)  # y - y_target = -0.3 up to rounding of 499.7 - 500
    # the steering angle highway-env would store: atan(2 tan(asin(0.062526))) = 0.1246477 rad
    st = _state(x=[0.0], y=[500.0], speed=[10.0], sin_beta=[got])
    assert st.steering[0, 0] == pytest.approx(math.atan(2 * math.tan(math.asin(sin_slip))), abs=1e-12)
    assert st.steering[0, 0] == pytest.approx(0.1246477, abs=1e-7)


def test_steering_saturates_for_a_full_lane_change() -> None:
    # 4 m offset at 10 m/s: asin(6.67 / 10) = 0.7297 rad -> slip asin(0.912) -> atan(2 tan) = 1.35 > pi/3;
    # saturated delta = pi/3 gives beta = atan(tan(pi/3) / 2) = atan(sqrt(3) / 2), sin(beta) = sqrt(3/7)
    assert steering_control(496.0, 0.0, 10.0, 2, P._packed) == pytest.approx(math.sqrt(3 / 7), abs=1e-15)


def test_substep_matches_highway_env_formulas_to_rounding() -> None:
    """One controlled substep against highway-env's literal chain (asin / atan / tan), random poses."""
    rng = np.random.default_rng(11)
    dt, half_length, kp_lat, kp_heading = 1 / 15, 2.5, 1 / 0.6, 5.0
    for _ in range(200):
        offset, heading, speed = rng.uniform(-4.5, 4.5), rng.uniform(-0.6, 0.6), rng.uniform(0.5, 25.0)
        st = _state(x=[300.0], y=[500.0 + offset], heading=[heading], speed=[speed], controlled=[True])
        st.target_lane[0, 0] = 2  # centre y = 500
        # ControlledVehicle.steering_control, then Vehicle.step
        heading_ref = float(
            np.clip(math.asin(np.clip(-kp_lat * offset / speed, -1, 1)), -math.pi / 4, math.pi / 4)
        )
        rate = kp_heading * (((heading_ref - heading + math.pi) % (2 * math.pi)) - math.pi)
        slip = math.asin(np.clip(half_length / speed * rate, -1, 1))
        delta = float(np.clip(math.atan(2 * math.tan(slip)), -math.pi / 3, math.pi / 3))
        beta = math.atan(0.5 * math.tan(delta))
        x = 300.0 + speed * math.cos(heading + beta) * dt
        y = 500.0 + offset + speed * math.sin(heading + beta) * dt
        new_heading = heading + speed * math.sin(beta) / half_length * dt
        step_substeps(st, P, 1)
        assert st.x[0, 0] == pytest.approx(x, abs=1e-12)
        assert st.y[0, 0] == pytest.approx(y, abs=1e-12)
        assert st.heading[0, 0] == pytest.approx(new_heading, abs=1e-13)
        assert st.steering[0, 0] == pytest.approx(delta, abs=1e-12)


def test_wrap_to_pi() -> None:
    assert wrap_to_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2, abs=1e-12)
    assert wrap_to_pi(-3 * math.pi / 2) == pytest.approx(math.pi / 2, abs=1e-12)
    assert wrap_to_pi(0.25) == pytest.approx(0.25, abs=1e-15)


def test_controlled_substep_straight_by_hand() -> None:
    # centred, heading 0, 10 m/s, set-point 15 m/s: a = (1/0.6) * 5 = 8.333 m/s^2, dt = 1/15
    st = _state(x=[300.0], y=[500.0], speed=[10.0], target_speed=[15.0], controlled=[True])
    step_substeps(st, P, 1)
    assert st.x[0, 0] == pytest.approx(300.0 + 10.0 / 15, abs=1e-12)  # old speed times dt
    assert st.y[0, 0] == 500.0 and st.heading[0, 0] == 0.0
    assert st.speed[0, 0] == pytest.approx(10.0 + (5 / 0.6) / 15, abs=1e-12)  # 10.5556
    assert st.acceleration[0, 0] == pytest.approx(5 / 0.6, abs=1e-12)


def test_lane_change_moves_to_the_next_lane_centre() -> None:
    st = _state(x=[300.0], y=[500.0], speed=[10.0], controlled=[True])
    apply_meta_actions(st, P, np.array([[LANE_RIGHT]]))
    assert st.target_lane[0, 0] == 3
    for _ in range(5):
        step_slot(st, P)
    assert st.lane[0, 0] == 3
    assert st.y[0, 0] == pytest.approx(504.0, abs=5e-3)  # 503.9986 after 5 s
    assert abs(st.heading[0, 0]) < 1e-3


def test_velocities_ignore_slip_like_highway_env() -> None:
    st = _state(x=[0.0], y=[500.0], heading=[0.1], speed=[10.0])
    vx, vy = velocities(st)
    assert vx[0, 0] == pytest.approx(10 * math.cos(0.1)) and vy[0, 0] == pytest.approx(10 * math.sin(0.1))


# ---------------------------------------------------------------- meta-actions


def test_speed_to_index_rounds_half_to_even() -> None:
    speeds = P._target_speeds  # 5, 10, 15, 20: index = round((v - 5) / 15 * 3)
    assert speed_to_index(12.5, speeds) == 2  # 1.5 -> 2
    assert speed_to_index(7.5, speeds) == 0  # 0.5 -> 0
    assert speed_to_index(17.5, speeds) == 2  # 2.5 -> 2
    assert speed_to_index(-3.0, speeds) == 0 and speed_to_index(40.0, speeds) == 3


def test_faster_slower_start_from_the_current_speed() -> None:
    # vehicle 0 flies 10 m/s but already targets 20 m/s: FASTER -> index(10) + 1 = 2 -> 15 m/s (down!)
    st = _state(
        x=[0.0, 50.0],
        y=[500.0, 500.0],
        speed=[10.0, 12.4],
        target_speed=[20.0, 20.0],
        controlled=[True, True],
    )
    assert st.speed_index[0].tolist() == [3, 3]
    apply_meta_actions(st, P, np.array([[FASTER, SLOWER]]))
    assert st.target_speed[0].tolist() == [15.0, 5.0]  # 12.4 -> index 1 -> 0
    assert st.speed_index[0].tolist() == [2, 0]
    apply_meta_actions(st, P, np.array([[SLOWER, SLOWER]]))  # clipped at index 0
    assert st.target_speed[0].tolist() == [5.0, 5.0]


def test_lane_changes_clip_at_outer_lanes_and_chain_on_target() -> None:
    y = [492.0, 508.0, 496.0]  # lanes 0, 4, 1
    st = _state(x=[0.0, 0.0, 50.0], y=y, speed=[10.0] * 3, controlled=[True] * 3)
    apply_meta_actions(st, P, np.array([[LANE_LEFT, LANE_RIGHT, LANE_RIGHT]]))
    assert st.target_lane[0].tolist() == [0, 4, 2]
    apply_meta_actions(st, P, np.array([[LANE_RIGHT, LANE_LEFT, LANE_RIGHT]]))
    # relative to the targeted lane: vehicle 2 (in lane 1, targeting 2) now targets 3
    assert st.target_lane[0].tolist() == [1, 3, 3]


def test_meta_actions_ignored_for_background_autopilot_inactive_and_none() -> None:
    st = _state(
        x=[0.0, 20.0, 40.0, 60.0, 80.0],
        y=[500.0] * 5,
        speed=[10.0] * 5,
        controlled=[False, True, True, True, True],
        autopilot=[False, True, False, False, False],
        active=[True, True, False, True, True],
    )
    apply_meta_actions(st, P, np.array([[LANE_RIGHT, LANE_RIGHT, LANE_RIGHT, NO_ACTION, LANE_RIGHT]]))
    assert st.target_lane[0].tolist() == [2, 2, 2, 2, 3]
    apply_meta_actions(st, P, np.array([[IDLE] * 5]))
    assert st.target_lane[0].tolist() == [2, 2, 2, 2, 3]


def test_bad_meta_action_raises_and_changes_nothing() -> None:
    st = _state(x=[0.0, 20.0], y=[500.0, 500.0], speed=[10.0, 10.0], controlled=[True, True])
    with pytest.raises(ValueError, match=r"outside \[-1, 4\]"):
        apply_meta_actions(st, P, np.array([[LANE_RIGHT, 5]]))
    assert st.target_lane[0].tolist() == [2, 2]
    with pytest.raises(ValueError, match="shape"):
        apply_meta_actions(st, P, np.array([[1, 1, 1]]))


# ---------------------------------------------------------------- collisions


def test_sat_static_overlap_translation_by_hand() -> None:
    a, b = np.empty((5, 2)), np.empty((5, 2))
    vehicle_polygon(0.0, 0.0, 1.0, 0.0, 5.0, 2.0, a)
    vehicle_polygon(4.0, 0.0, 1.0, 0.0, 5.0, 2.0, b)
    # x-extents [-2.5, 2.5] and [1.5, 6.5] overlap by 1 m (y fully by 2 m): push a back by 1 m along -x
    intersecting, will, tx, ty = are_polygons_intersecting(a, b, 0.0, 0.0, 0.0, 0.0)
    assert intersecting and will
    assert (tx, ty) == pytest.approx((-1.0, 0.0), abs=1e-12)


def test_sat_swept_check_predicts_a_collision() -> None:
    a, b = np.empty((5, 2)), np.empty((5, 2))
    vehicle_polygon(0.0, 0.0, 1.0, 0.0, 5.0, 2.0, a)
    vehicle_polygon(6.0, 0.0, 1.0, 0.0, 5.0, 2.0, b)  # 1 m gap
    # a moves 2 m towards b within the step: extents [-2.5, 4.5] vs [3.5, 8.5] -> 1 m predicted overlap
    intersecting, will, tx, ty = are_polygons_intersecting(a, b, 2.0, 0.0, 0.0, 0.0)
    assert not intersecting and will
    assert (tx, ty) == pytest.approx((-1.0, 0.0), abs=1e-12)
    # moving apart: nothing
    assert are_polygons_intersecting(a, b, -2.0, 0.0, 0.0, 0.0)[:2] == (False, False)


def test_crash_is_reported_once_and_the_wreck_brakes() -> None:
    # lane changes off: 30 m/s into a stopped vehicle 12 m ahead cannot be avoided
    params = TrafficParams(enable_lane_change=False)
    st = _state(params, x=[300.0, 312.0], y=[500.0, 500.0], speed=[30.0, 0.0], target_speed=[30.0, 0.01])
    crashed_now = step_slot(st, params)
    assert crashed_now.tolist() == [[True, True]]
    assert step_slot(st, params).tolist() == [[False, False]]
    assert st.crashed.all()
    # a wreck brakes with a = -v: v_{k+1} = v_k (1 - dt), 15 substeps per slot
    v0 = st.speed[0, 0]
    step_slot(st, params)
    assert st.speed[0, 0] == pytest.approx(v0 * (14 / 15) ** 15, rel=1e-9)


def test_inactive_vehicles_are_neither_obstacles_nor_neighbours() -> None:
    params = TrafficParams(enable_lane_change=False)
    # vehicle 1 sits inside vehicle 0's path but is inactive (overlap allowed for inactive slots)
    st = _state(
        params,
        x=[300.0, 303.0],
        y=[500.0, 500.0],
        speed=[20.0, 0.0],
        target_speed=[30.0, 0.0],
        active=[True, False],
    )
    lone = _state(params, x=[300.0], y=[500.0], speed=[20.0], target_speed=[30.0])
    assert not step_slot(st, params).any()
    step_slot(lone, params)
    assert st.x[0, 0] == lone.x[0, 0] and st.speed[0, 0] == lone.speed[0, 0]
    assert st.x[0, 1] == 303.0  # untouched


# ---------------------------------------------------------------- engine structure


def test_slot_is_fifteen_substeps_and_envs_are_independent() -> None:
    rng = np.random.default_rng(3)
    arrays = [spawn_env(P, rng, 3, 4) for _ in range(3)]
    batch = TrafficState.empty(3, 7)
    for e, arr in enumerate(arrays):
        batch.write_env(e, arr, P)
    by_substeps = batch.copy()
    for _ in range(4):
        step_slot(batch, P)
        step_substeps(by_substeps, P, 15)
    np.testing.assert_array_equal(batch.f, by_substeps.f)
    for e, arr in enumerate(arrays):
        alone = TrafficState.empty(1, 7)
        alone.write_env(0, arr, P)
        for _ in range(4):
            step_slot(alone, P)
        np.testing.assert_array_equal(alone.f[0], batch.f[e])


def test_autopilot_flies_like_a_background_idm_vehicle() -> None:
    # vehicle 0 (15 m/s, wants 20) is 30 m behind a 10 m/s leader in lane 2; lane 1 is free, lane 3 has a
    # 12 m/s vehicle just ahead: MOBIL moves it left within the first slot, without MOBIL it stays stuck
    common = {
        "x": [300.0, 330.0, 315.0],
        "y": [500.0, 500.0, 504.0],
        "speed": [15.0, 10.0, 12.0],
        "target_speed": [20.0, 10.0, 12.0],
    }
    auto = _state(**common, controlled=[True, False, False], autopilot=[True, False, False])
    background = _state(**common)
    auto.target_speed[0, 0] = 20.0  # write_env snapped it to the set-point grid (20 is on it)
    for _ in range(6):
        apply_meta_actions(auto, P, np.array([[SLOWER, -1, -1]]))  # ignored: autopilot
        step_slot(auto, P)
        step_slot(background, P)
    np.testing.assert_array_equal(auto.f, background.f)
    assert auto.lane[0].tolist() == [1, 2, 3] and auto.x[0, 0] > auto.x[0, 1]  # overtook on the left

    no_mobil = TrafficParams(enable_lane_change=False)
    stuck = _state(no_mobil, **common)
    for _ in range(6):
        step_slot(stuck, no_mobil)
    assert stuck.lane[0].tolist() == [2, 2, 3] and stuck.x[0, 0] < stuck.x[0, 1] - 10.0
    assert stuck.speed[0, 0] < 10.0  # follows the leader's 10 m/s at the IDM gap


def test_lane_is_rescored_after_a_jump_of_several_lanes() -> None:
    # the kernel scores only the previous lane and its neighbours, and falls back to all lanes at the edge
    st = _state(x=[300.0], y=[492.0], speed=[10.0], controlled=[True])
    st.y[0, 0] = 508.0  # moved by hand from lane 0 to lane 4
    st.target_lane[0, 0] = 4
    step_substeps(st, P, 1)
    assert st.lane[0, 0] == 4


# ---------------------------------------------------------------- construction and validation


def test_write_env_rejects_bad_input() -> None:
    st = TrafficState.empty(1, 3)
    with pytest.raises(ValueError, match="speed"):
        st.write_env(0, {"x": [0.0], "y": [500.0], "speed": [-1.0]}, P)
    with pytest.raises(ValueError, match="target_lane = 5"):
        st.write_env(0, {"x": [0.0], "y": [500.0], "speed": [1.0], "target_lane": [5]}, P)
    with pytest.raises(ValueError, match="lane = 7"):
        st.write_env(0, {"x": [0.0], "y": [500.0], "speed": [1.0], "lane": [7]}, P)
    with pytest.raises(ValueError, match="overlap"):
        st.write_env(0, {"x": [0.0, 4.9], "y": [500.0, 500.0], "speed": [1.0, 1.0]}, P)
    st.write_env(0, {"x": [0.0, 5.1], "y": [500.0, 500.0], "speed": [1.0, 1.0]}, P)  # 0.1 m apart is fine
    assert st.active[0].tolist() == [True, True, False]


def test_reference_trace_rejects_bad_input() -> None:
    ok = {"lane": 0, "x": 0.0, "speed": 20.0, "target_speed": 25.0, "timer": 0.0}
    with pytest.raises(ValueError, match="lane = 3"):
        reference_trace(3, [{**ok, "lane": 3}], 5)
    with pytest.raises(ValueError, match="speed"):
        reference_trace(3, [{**ok, "speed": -2.0}], 5)
    with pytest.raises(ValueError, match="overlap"):
        reference_trace(3, [ok, {**ok, "x": 3.0}], 5)
    with pytest.raises(ValueError, match="lacks keys"):
        reference_trace(3, [{"lane": 0, "x": 0.0}], 5)


def test_params_validation_names_the_field() -> None:
    # one mechanism with the config tree (skylane.validation): a ConfigError (a ValueError) naming field and value
    for kwargs, message in (
        ({"lanes_count": 0}, r"config field 'lanes_count' = 0 is invalid: allowed \[1, 1000\]"),
        ({"lanes_count": 2.0}, r"config field 'lanes_count' = 2.0 is invalid: allowed an integer"),
        (
            {"target_speeds": (5.0, 10.0, 20.0)},
            r"config field 'target_speeds' = \[5.0, 10.0, 20.0\].*evenly spaced",
        ),
        ({"target_speeds": (10.0,)}, r"config field 'target_speeds' = \[10.0\].*at least 2"),
        ({"target_speeds": (-5.0, 0.0, 5.0)}, r"config field 'target_speeds\[0\]' = -5.0"),
        ({"top_speed": 12.0}, r"config field 'top_speed' = 12.0 is invalid: allowed one of target_speeds"),
        (
            {"simulation_frequency": 15, "policy_frequency": 2},
            r"config field 'simulation_frequency' = 15 .*multiple of policy_frequency = 2",
        ),
        ({"lane_altitudes_m": (100.0, 110.0)}, r"config field 'lane_altitudes_m' = \[100.0, 110.0\]"),
        ({"lane_altitudes_m": (100.0,) * 4 + (-1.0,)}, r"config field 'lane_altitudes_m\[4\]' = -1.0"),
        ({"POLITENESS": 1.5}, r"config field 'POLITENESS' = 1.5 is invalid: allowed \[0.0, 1.0\]"),
        ({"MAX_STEERING_ANGLE": 2.0}, r"config field 'MAX_STEERING_ANGLE' = 2.0"),
        ({"COMFORT_ACC_MIN": 1.0}, r"config field 'COMFORT_ACC_MIN' = 1.0 .*\(-10000.0, 0.0\]"),
        ({"DELTA_RANGE": (4.0, 100.0)}, r"config field 'DELTA_RANGE\[1\]' = 100.0 .*\(0.0, 100.0\)"),
        ({"DELTA_RANGE": (4.5, 3.5)}, r"config field 'DELTA_RANGE' = \[4.5, 3.5\]"),
        ({"speed_limit": math.inf}, r"config field 'speed_limit' = inf .*a finite number"),
    ):
        with pytest.raises(ConfigError, match=message):
            TrafficParams(**kwargs)
    assert issubclass(ConfigError, ValueError)
    assert TrafficParams(simulation_frequency=20, policy_frequency=2).substeps_per_slot == 10
    # validated values are normalised as in the config tree: ints for floats, lists to tuples
    params = TrafficParams(lane_width=4, target_speeds=[5, 10, 15], top_speed=10)
    assert params.lane_width == 4.0 and isinstance(params.lane_width, float)
    assert params.target_speeds == (5.0, 10.0, 15.0) and params._top_index == 1


def test_altitude_follows_the_lateral_progress() -> None:
    params = TrafficParams(lane_altitudes_m=(100.0, 110.0, 120.0, 130.0, 140.0))
    # lane 1 centre y = 496; 1 m to the right is a quarter of the way to lane 2: 110 + 0.25 * 10
    st = _state(params, x=[0.0, 20.0, 40.0], y=[497.0, 492.0, 509.5], speed=[10.0] * 3)
    assert altitude_m(st, params)[0].tolist() == pytest.approx([112.5, 100.0, 140.0])
    assert altitude_m(st, P)[0].tolist() == [100.0, 100.0, 100.0]


def test_spawn_env_spacing_and_reproducibility() -> None:
    a = spawn_env(P, np.random.default_rng(7), 5, 0)
    b = spawn_env(P, np.random.default_rng(7), 5, 0)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    # highway-env's create_random gap: ego_spacing (2) * (12 + 10) * exp(-5/40 * 5) * U(0.9, 1.1)
    gap = 2 * 22 * math.exp(-0.625)  # 23.55 m
    gaps = np.diff(a["x"])
    assert a["x"][0] == 300.0 and np.all(gaps >= 0.9 * gap) and np.all(gaps <= 1.1 * gap)
    assert a["speed"].tolist() == [10.0] * 5 and a["speed_index"].tolist() == [1] * 5
    assert np.all(a["y"] == 492.0 + 4.0 * a["lane"])
    mixed = spawn_env(P, np.random.default_rng(8), 5, 5)
    assert mixed["controlled"].tolist() == [True] * 5 + [False] * 5
    assert np.all((mixed["x"] >= 300.0) & (mixed["x"] <= 500.0))
    bg = ~mixed["controlled"]
    assert np.all((mixed["speed"][bg] >= 21.0) & (mixed["speed"][bg] <= 24.0))  # [0.7, 0.8] * 30 m/s
    assert np.all((mixed["delta"][bg] >= 3.5) & (mixed["delta"][bg] <= 4.5))
    st = TrafficState.empty(1, 10)
    st.write_env(0, mixed, P)  # would raise on overlaps


def test_batched_spawn_and_write_replay_the_one_copy_path() -> None:
    # copy b of a batch draws from its own generator only: it equals spawn_env / write_env on that generator
    batch = spawn_envs(P, [np.random.default_rng(s) for s in (4, 5, 6)], 3, 4)
    envs = np.array([2, 0, 3])
    together = TrafficState.empty(4, 8)
    together.write_envs(envs, batch, P)
    alone = TrafficState.empty(4, 8)
    for b, seed in enumerate((4, 5, 6)):
        one = spawn_env(P, np.random.default_rng(seed), 3, 4)
        for key in one:
            np.testing.assert_array_equal(batch[key][b], one[key])
        alone.write_env(int(envs[b]), one, P)
    for got, want in ((together.f, alone.f), (together.i, alone.i), (together.b, alone.b)):
        np.testing.assert_array_equal(got, want)
    assert not together.active[1].any()  # copy 1 was not in envs: left untouched (empty)
    assert together.speed_index[2, :3].tolist() == [1, 1, 1]  # 10 m/s is set-point 1 of 5, 10, 15, 20


def test_write_envs_checks_every_copy_before_writing() -> None:
    st = TrafficState.empty(3, 2)
    x = np.array([[0.0, 20.0], [0.0, 4.9]])  # copy 2's bodies overlap: 4.9 m < 5 m apart in lane 2
    with pytest.raises(ValueError, match="env copy 2: vehicles 0 and 1 overlap"):
        st.write_envs([0, 2], {"x": x, "y": 500.0, "speed": [1.0, 1.0]}, P)
    assert not st.active.any()  # nothing written, not even the valid copy 0
    with pytest.raises(ValueError, match=r"env copy 1, vehicle 1: speed = -2\.0"):
        apart = np.array([[0.0, 20.0], [0.0, 10.0]])
        st.write_envs([0, 1], {"x": apart, "y": 500.0, "speed": [[1.0, 1.0], [1.0, -2.0]]}, P)
    with pytest.raises(ValueError, match="outside"):
        st.write_envs([3], {"x": x[:1], "y": 500.0, "speed": 1.0}, P)


def test_spawn_env_refuses_an_impossible_layout() -> None:
    with pytest.raises(ValueError, match="without overlapping"):
        spawn_env(TrafficParams(lanes_count=1), np.random.default_rng(0), 5, 5, x_range=(300.0, 320.0))
