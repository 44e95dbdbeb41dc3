"""skylane.radio.antenna against TR 38.901 Table 7.3-1 values worked out by hand (comments in degrees)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skylane.radio import (
    AF_FLOOR_DB,
    array_gain_db,
    bs_gain_db,
    element_gain_dbi,
    horizontal_pattern_db,
    link_geometry,
    vertical_pattern_db,
)

HORIZON = math.pi / 2  # zenith angle of the horizon
TILT = math.radians(10.0)


def test_element_boresight_is_8_dbi():
    assert element_gain_dbi(HORIZON, 0.0) == pytest.approx(8.0, abs=1e-12)


def test_element_half_power_and_floors():
    # 65 deg off boresight in azimuth: A_H = -12 (65/65)^2 = -12, so 8 - 12 = -4 dBi (both sides).
    assert element_gain_dbi(HORIZON, math.radians(65.0)) == pytest.approx(-4.0, abs=1e-12)
    assert element_gain_dbi(HORIZON, math.radians(-65.0)) == pytest.approx(-4.0, abs=1e-12)
    # Behind the sector: A_H = -min(12 (180/65)^2 = 92.0, 30) = -30, so 8 - 30 = -22 dBi.
    assert element_gain_dbi(HORIZON, math.pi) == pytest.approx(-22.0, abs=1e-12)
    # Straight up: A_V = -min(12 (90/65)^2, 30) = -23.005917, so 8 - 23.005917 = -15.005917 dBi.
    assert vertical_pattern_db(0.0) == pytest.approx(-23.005917, abs=1e-6)
    assert element_gain_dbi(0.0, 0.0) == pytest.approx(-15.005917, abs=1e-6)
    # Up and 90 deg aside: A_V + A_H = -46.0 exceeds the 30 dB floor: 8 - 30 = -22 dBi.
    assert element_gain_dbi(0.0, math.radians(90.0)) == pytest.approx(-22.0, abs=1e-12)


def test_azimuth_wraps():
    # 30 deg: A_H = -12 (30/65)^2 = -2.556213, gain 5.443787; 30 + 360 and 30 - 360 are the same direction.
    for azimuth_deg in (30.0, 390.0, -330.0):
        assert element_gain_dbi(HORIZON, math.radians(azimuth_deg)) == pytest.approx(5.443787, abs=1e-6)
    # 190 deg wraps to -170 deg.
    assert horizontal_pattern_db(math.radians(190.0)) == pytest.approx(
        horizontal_pattern_db(math.radians(-170.0))
    )


def test_array_factor_limit_at_psi_zero_is_n():
    # Elevation = -tilt gives psi = 0: |AF|^2 = N, 10 log10 8 = 9.030900 dB.
    assert array_gain_db(-TILT, 8, TILT) == pytest.approx(10.0 * math.log10(8.0), abs=1e-12)
    assert array_gain_db(-TILT, 1, TILT) == pytest.approx(0.0, abs=1e-12)
    assert np.isfinite(array_gain_db(-TILT, 8, TILT))


def test_array_factor_by_hand():
    # Elevation 0, tilt 10 deg: psi = pi sin 10 = 0.545532; |AF|^2 = sin^2(4 psi) / (8 sin^2(psi / 2))
    # = sin^2(2.182127) / (8 sin^2(0.272766)) = 0.671556 / (8 * 0.072681) = 1.154976 -> 0.625729 dB
    assert array_gain_db(0.0, 8, TILT) == pytest.approx(0.625729, abs=1e-6)
    # A UAV at 100 m, 1 km away: elev = atan(0.1) = 5.710593 deg, sin = 0.099504, psi = pi (0.099504 +
    # 0.173648)
    # = 0.858132; |AF|^2 = sin^2(3.432528) / (8 sin^2(0.429066)) = 0.059427 -> -12.260171 dB
    assert array_gain_db(math.atan(0.1), 8, TILT) == pytest.approx(-12.260171, abs=1e-6)


def test_array_factor_null_is_floored():
    # psi = 2 pi / N is the first null: sin(elev) = 2/8 - sin(tilt). Exactly -inf without the floor.
    elev = math.asin(0.25 - math.sin(TILT))
    assert array_gain_db(elev, 8, TILT) == pytest.approx(AF_FLOOR_DB, abs=1e-9)


def test_bs_gain_best_of_three_sectors():
    # UAV at 100 m, d2D = 1 km from a BS at ground level: A_V = -12 (5.710593/65)^2 = -0.092623,
    # AF = -12.260171 dB (above). At a boresight azimuth (0, 120, 240 deg): 8 - 0.092623 - 12.260171 =
    # -4.352794.
    bs = np.zeros((1, 2))
    angles = np.radians([0.0, 120.0, 240.0, 60.0, 180.0, -60.0, 30.0])
    uav = np.stack([1000 * np.cos(angles), 1000 * np.sin(angles), np.full(angles.shape, 100.0)], axis=-1)
    gain = bs_gain_db(bs, 0.0, uav, 8, TILT)[:, 0]
    np.testing.assert_allclose(gain[:3], -4.352794, atol=1e-6)
    # Half-way between two sectors (60, 180, 300 deg) the best sector is 60 deg off:
    # A_H = -12 (60/65)^2 = -10.224852 -> -4.352794 - 10.224852 = -14.577646.
    np.testing.assert_allclose(gain[3:6], -14.577646, atol=1e-6)
    # 30 deg off sector 0: -4.352794 - 2.556213 = -6.909007.
    assert gain[6] == pytest.approx(-6.909007, abs=1e-6)


def test_bs_gain_shapes_and_per_bs_heights():
    rng = np.random.default_rng(0)
    bs_xy = rng.uniform(0.0, 1000.0, size=(2, 15, 2))
    uav = np.concatenate([rng.uniform(0.0, 1000.0, size=(2, 5, 2)), np.full((2, 5, 1), 100.0)], axis=-1)
    assert bs_gain_db(bs_xy, 25.0, uav, 8, TILT).shape == (2, 5, 15)
    per_bs = np.full((2, 15), 25.0)
    np.testing.assert_allclose(bs_gain_db(bs_xy, per_bs, uav, 8, TILT), bs_gain_db(bs_xy, 25.0, uav, 8, TILT))
    # One fixed layout [n_bs, 2] broadcast against a batch of UAVs [E, n_uav, 3].
    assert bs_gain_db(bs_xy[0], 0.0, uav, 8, TILT).shape == (2, 5, 15)


def test_uav_straight_above_a_bs():
    # d2D = 0: elevation 90 deg, A_V = -23.005917 at azimuth 0 (atan2(0, 0) = 0), AF at psi = pi (1 + sin 10)
    # = 3.687124: sin^2(14.748498) / (8 sin^2(1.843562)) = 0.670572 / (8 * 0.927426) = 0.090381 -> -10.439235
    # dB
    geo = link_geometry(np.zeros((1, 2)), 0.0, np.array([[0.0, 0.0, 100.0]]))
    assert geo.d2d_m[0, 0] == 0.0
    assert geo.elevation_rad[0, 0] == pytest.approx(math.pi / 2)
    gain = bs_gain_db(np.zeros((1, 2)), 0.0, np.array([[0.0, 0.0, 100.0]]), 8, TILT)
    assert gain[0, 0] == pytest.approx(8.0 - 23.005917 - 10.439235, abs=1e-5)


def test_bad_element_count():
    with pytest.raises(ValueError, match="n_elements"):
        array_gain_db(0.0, 0, TILT)


_angle = st.floats(-10.0, 10.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, math.pi), _angle, st.integers(1, 32), st.floats(-math.pi / 2, math.pi / 2))
def test_gains_are_finite_and_bounded(zenith, azimuth, n, tilt):
    element = element_gain_dbi(zenith, azimuth)
    assert -22.0 - 1e-12 <= element <= 8.0 + 1e-12
    array = array_gain_db(math.pi / 2 - zenith, n, tilt)
    assert AF_FLOOR_DB - 1e-12 <= array <= 10.0 * math.log10(n) + 1e-9
