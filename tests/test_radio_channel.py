"""skylane.radio.channel against values worked out by hand from TR 36.777 Tables B-1 / B-2 (log = log10)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skylane.radio import (
    SCENARIO_NAMES,
    altitude_range,
    excess_pathloss_db,
    fspl_db,
    los_breakpoints,
    los_probability,
    mean_pathloss_db,
    pathloss_los_db,
    pathloss_nlos_db,
    shadowing_sigma_db,
    shadowing_sigmas_db,
)

# Shared terms at fc = 2.1 GHz: 20 log 2.1 = 6.444386, 20 log(40 pi 2.1 / 3) = 20 log 87.9646 = 38.886158.


def test_issue_anchor_uma_av():
    # h = 100 m, d2D = 500 m, h_bs = 25 m: d3D = sqrt(500^2 + 75^2) = 505.593710, log d3D = 2.703802.
    # LoS  = 28 + 22 * 2.703802 + 6.444386 = 93.9280
    # NLoS = -17.5 + (46 - 7 * 2) * 2.703802 + 38.886158 = 107.9078
    # d1 = max(460 * 2 - 700, 18) = 220, p1 = 4300 * 2 - 3800 = 4800 (h = 100 m is the formula branch)
    # P = 220/500 + exp(-500/4800) (1 - 220/500) = 0.44 + 0.901075 * 0.56 = 0.944602
    args = ("uma-av", 500.0, 100.0, 25.0, 2.1)
    assert pathloss_los_db(*args) == pytest.approx(93.9280, abs=5e-5)
    assert pathloss_nlos_db(*args) == pytest.approx(107.9078, abs=5e-5)
    assert los_probability("uma-av", 500.0, 100.0) == pytest.approx(0.944602, abs=5e-7)
    # Eq. 7: 0.944602 * 93.928022 + 0.055398 * 107.907811 = 94.702474
    assert mean_pathloss_db(*args) == pytest.approx(94.702474, abs=1e-6)
    # excess: FSPL = 20 * 2.703802 + 38.886158 = 92.962191; + 1 * 0.944602 + 20 * 0.055398 = 95.014752
    assert excess_pathloss_db(500.0, 100.0, 25.0, 2.1) == pytest.approx(95.014752, abs=1e-6)


def test_uma_av_at_50_m():
    # h = 50 m (log h = 1.698970), d2D = 300 m, h_bs = 0: d3D = sqrt(300^2 + 50^2) = 304.138127, log =
    # 2.483071
    # d1 = max(460 * 1.698970 - 700, 18) = 81.526202, p1 = 4300 * 1.698970 - 3800 = 3505.571019
    # P = 81.526202/300 + exp(-300/3505.571019) (1 - 81.526202/300) = 0.940270
    # LoS = 28 + 22 * 2.483071 + 6.444386 = 89.071945
    # NLoS = -17.5 + (46 - 7 * 1.698970) * 2.483071 + 38.886158 = 106.076777
    bp = los_breakpoints("uma-av", 50.0)
    assert bp.d1_m == pytest.approx(81.526202, abs=1e-6)
    assert bp.p1_m == pytest.approx(3505.571019, abs=1e-6)
    assert los_probability("uma-av", 300.0, 50.0) == pytest.approx(0.940270, abs=1e-6)
    assert pathloss_los_db("uma-av", 300.0, 50.0, 0.0, 2.1) == pytest.approx(89.071945, abs=1e-6)
    assert pathloss_nlos_db("uma-av", 300.0, 50.0, 0.0, 2.1) == pytest.approx(106.076777, abs=1e-6)


def test_uma_av_above_100_m_is_all_los_and_nlos_stays_finite():
    # Table B-1: 100 < h <= 300 gives P = 1 at any distance.
    assert np.all(los_probability("uma-av", np.array([0.0, 500.0, 5000.0]), 150.0) == 1.0)
    # Above 100 m the NLoS law is evaluated at h = 100 m: slope 46 - 7 * 2 = 32 dB per decade of d3D.
    d3d_a, d3d_b = math.hypot(1000.0, 200.0), math.hypot(100.0, 200.0)
    slope = (
        pathloss_nlos_db("uma-av", 1000.0, 200.0, 0.0, 2.1)
        - pathloss_nlos_db("uma-av", 100.0, 200.0, 0.0, 2.1)
    ) / (math.log10(d3d_a) - math.log10(d3d_b))
    assert slope == pytest.approx(32.0, abs=1e-9)
    # With P = 1 the mean model is the LoS law.
    args = ("uma-av", 800.0, 250.0, 0.0, 2.1)
    assert mean_pathloss_db(*args) == pytest.approx(pathloss_los_db(*args), abs=1e-12)


def test_umi_av_at_60_m():
    # h = 60 m (log h = 1.778151), d2D = 400 m, h_bs = 10 m: d3D = sqrt(400^2 + 50^2) = 403.112887, log =
    # 2.605427
    # d1 = max(294.05 * 1.778151 - 432.94, 18) = 89.925375, p1 = 233.98 * 1.778151 - 0.95 = 415.101830
    # P = 89.925375/400 + exp(-400/415.101830) (1 - 89.925375/400) = 0.520555
    # LoS = max(FSPL = 20 * 2.605427 + 38.886158 = 90.994692,
    #           30.9 + (22.25 - 0.5 * 1.778151) * 2.605427 + 6.444386 = 92.998708) = 92.998708
    # NLoS = max(LoS, 32.4 + (43.2 - 7.6 * 1.778151) * 2.605427 + 6.444386 = 116.189214) = 116.189214
    args = ("umi-av", 400.0, 60.0, 10.0, 2.1)
    assert los_probability("umi-av", 400.0, 60.0) == pytest.approx(0.520555, abs=1e-6)
    assert pathloss_los_db(*args) == pytest.approx(92.998708, abs=1e-6)
    assert pathloss_nlos_db(*args) == pytest.approx(116.189214, abs=1e-6)


def test_umi_av_los_is_floored_by_free_space():
    # h = 30 m, h_bs = 25 m, d2D = 5 m: d3D = sqrt(25 + 25) = 7.071068, log = 0.849485
    # law = 30.9 + (22.25 - 0.5 * 1.477121) * 0.849485 + 6.444386 = 55.618031 < FSPL = 20 * 0.849485 +
    # 38.886158
    #     = 55.875858, so LoS = 55.875858 (the max() of Table B-2).
    assert pathloss_los_db("umi-av", 5.0, 30.0, 25.0, 2.1) == pytest.approx(55.875858, abs=1e-6)
    assert fspl_db(math.sqrt(50.0), 2.1) == pytest.approx(55.875858, abs=1e-6)


def test_rma_av_at_30_m():
    # h = 30 m (log h = 1.477121), d2D = 1000 m, h_bs = 0: d3D = sqrt(1000^2 + 30^2) = 1000.449899, log =
    # 3.000195
    # d1 = max(1350.8 * 1.477121 - 1602, 18) = 393.295391, p1 = max(15021 * 1.477121 - 16053, 1000) =
    # 6134.838367
    # P = 393.295391/1000 + exp(-1000/6134.838367) (1 - 0.393295) = 0.908744
    # LoS = max(23.9 - 1.8 * 1.477121, 20) * 3.000195 + 38.886158 = 21.241182 * 3.000195 + 38.886158 =
    # 102.613853
    # NLoS = max(LoS, -12 + (35 - 5.3 * 1.477121) * 3.000195 + 38.886158 = 108.405238) = 108.405238
    args = ("rma-av", 1000.0, 30.0, 0.0, 2.1)
    assert los_probability("rma-av", 1000.0, 30.0) == pytest.approx(0.908744, abs=1e-6)
    assert pathloss_los_db(*args) == pytest.approx(102.613853, abs=1e-6)
    assert pathloss_nlos_db(*args) == pytest.approx(108.405238, abs=1e-6)
    # Above 40 m Table B-1 gives P = 1; at h = 200 m the LoS slope hits its floor: 23.9 - 1.8 log 200 = 19.76
    # < 20.
    assert los_probability("rma-av", 2000.0, 41.0) == 1.0
    slope = pathloss_los_db("rma-av", 1000.0, 200.0, 200.0, 2.1) - pathloss_los_db(
        "rma-av", 100.0, 200.0, 200.0, 2.1
    )
    assert slope == pytest.approx(20.0, abs=1e-9)  # d3D = d2D here: one decade


def test_fspl():
    # 20 log 1000 + 20 log(40 pi 2.1 / 3) = 60 + 38.886158
    assert fspl_db(1000.0, 2.1) == pytest.approx(98.886158, abs=1e-6)


def test_shadowing_sigmas():
    # UMa-AV LoS 4.64 exp(-0.0066 * 100) = 4.64 * 0.516851 = 2.398190; NLoS 6
    los, nlos = shadowing_sigmas_db("uma-av", 100.0)
    assert (los, nlos) == (pytest.approx(2.398190, abs=1e-6), 6.0)
    # UMi-AV LoS max(5 exp(-0.6), 2) = 2.744058, and at 300 m the floor 2; NLoS 8
    assert shadowing_sigmas_db("umi-av", 60.0).los_db == pytest.approx(2.744058, abs=1e-6)
    assert shadowing_sigmas_db("umi-av", 300.0) == (2.0, 8.0)
    # RMa-AV LoS 4.2 exp(-0.0046 * 30) = 3.658615
    assert shadowing_sigmas_db("rma-av", 30.0).los_db == pytest.approx(3.658615, abs=1e-6)
    # Mixture sigma with weight P = 0.25: sqrt(0.25 * 2.398190^2 + 0.75 * 36) = sqrt(1.437824 + 27) = 5.332713
    assert shadowing_sigma_db("uma-av", 100.0, 0.25) == pytest.approx(5.332713, abs=1e-6)
    assert shadowing_sigma_db("uma-av", 100.0, 0.0) == 6.0


def test_drawn_los_state_selects_one_law():
    args = ("umi-av", 700.0, 80.0, 0.0, 2.1)
    assert mean_pathloss_db(*args, p_los=1.0) == pytest.approx(pathloss_los_db(*args), abs=1e-12)
    assert mean_pathloss_db(*args, p_los=0.0) == pytest.approx(pathloss_nlos_db(*args), abs=1e-12)
    # excess with an NLoS draw: FSPL + 20
    d3d = math.hypot(700.0, 80.0)
    assert excess_pathloss_db(700.0, 80.0, 0.0, 2.1, "umi-av", p_los=0.0) == pytest.approx(
        fspl_db(d3d, 2.1) + 20.0
    )


def test_broadcasting_over_leading_shapes():
    d2d = np.linspace(0.0, 2000.0, 12).reshape(3, 4, 1)
    h = np.array([30.0, 60.0])
    assert mean_pathloss_db("uma-av", d2d, h, 0.0, 2.1).shape == (3, 4, 2)
    assert los_probability("uma-av", d2d, h).shape == (3, 4, 2)


def test_altitude_ranges():
    assert altitude_range("uma-av") == (22.5, 300.0)
    assert altitude_range("umi-av") == (22.5, 300.0)
    assert altitude_range("rma-av") == (10.0, 300.0)
    assert SCENARIO_NAMES == ("uma-av", "umi-av", "rma-av")


@pytest.mark.parametrize(
    ("scenario", "h"), [("uma-av", 22.5), ("uma-av", 300.5), ("umi-av", 10.0), ("rma-av", 10.0)]
)
def test_altitude_outside_the_table_is_a_clear_error(scenario, h):
    lo, hi = altitude_range(scenario)
    with pytest.raises(ValueError, match=rf"altitude {h!r} m .*{scenario} range {lo} < h <= {hi} m"):
        los_probability(scenario, 100.0, h)
    with pytest.raises(ValueError, match="outside"):
        pathloss_los_db(scenario, 100.0, np.array([100.0, h]), 0.0, 2.1)


def test_unknown_scenario_is_a_clear_error():
    with pytest.raises(ValueError, match=r"unknown .* scenario 'uma'.*'uma-av', 'umi-av', 'rma-av'"):
        los_probability("uma", 100.0, 100.0)
    with pytest.raises(ValueError, match="unknown"):
        altitude_range("UMa-AV")


# Property tests over the whole valid domain, including a UAV straight above a BS (d2D = 0) and a BS at the
# UAV's height (d3D below the 1 m floor).
_scenario = st.sampled_from(SCENARIO_NAMES)
_fraction = st.floats(0.0, 1.0)
_d2d = st.one_of(st.just(0.0), st.floats(0.0, 20_000.0))


def _height(scenario: str, fraction: float) -> float:
    lo, hi = altitude_range(scenario)
    return lo + (hi - lo) * max(fraction, 1e-6)


@settings(max_examples=150, deadline=None)
@given(_scenario, _d2d, _fraction, st.floats(0.0, 35.0), st.floats(0.7, 6.0))
def test_finite_everywhere_in_the_valid_domain(scenario, d2d, fraction, h_bs, fc):
    h = _height(scenario, fraction)
    args = (scenario, d2d, h, h_bs, fc)
    values = [
        pathloss_los_db(*args),
        pathloss_nlos_db(*args),
        mean_pathloss_db(*args),
        los_probability(scenario, d2d, h),
    ]
    values.append(excess_pathloss_db(d2d, h, h_bs, fc, scenario=scenario))
    values.append(shadowing_sigma_db(scenario, h, los_probability(scenario, d2d, h)))
    assert np.all(np.isfinite(values))
    assert pathloss_los_db(scenario, d2d, h, h, fc) > 0.0  # UAV at the BS antenna height: floored d3D


@settings(max_examples=150, deadline=None)
@given(_scenario, _d2d, _fraction)
def test_los_probability_is_a_probability_and_one_up_to_d1(scenario, d2d, fraction):
    h = _height(scenario, fraction)
    p = los_probability(scenario, d2d, h)
    assert 0.0 <= p <= 1.0
    d1 = los_breakpoints(scenario, h).d1_m
    assert los_probability(scenario, min(d2d, 18.0), h) == 1.0  # d1 >= 18 m always
    if d2d <= d1:
        assert p == 1.0


@settings(max_examples=150, deadline=None)
@given(_scenario, st.floats(0.0, 5000.0), st.floats(0.01, 3000.0), _fraction, st.floats(0.0, 35.0))
def test_path_loss_increases_with_distance(scenario, d2d, extra, fraction, h_bs):
    h = _height(scenario, fraction)
    near, far = (scenario, d2d, h, h_bs, 2.1), (scenario, d2d + extra, h, h_bs, 2.1)
    tol = 1e-9
    assert pathloss_los_db(*far) >= pathloss_los_db(*near) - tol
    assert pathloss_nlos_db(*far) >= pathloss_nlos_db(*near) - tol
    assert mean_pathloss_db(*far) >= mean_pathloss_db(*near) - tol
    assert (
        excess_pathloss_db(*far[1:], scenario=scenario)
        >= excess_pathloss_db(*near[1:], scenario=scenario) - tol
    )
    assert los_probability(scenario, d2d + extra, h) <= los_probability(scenario, d2d, h) + 1e-12
