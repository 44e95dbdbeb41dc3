"""BS antenna of 3GPP TR 38.901 Table 7.3-1 (the paper's Eqs. 1-5, signs corrected as in docs/MODEL.md section 3).

Each BS has 3 sectors (boresights 0, 120, 240 degrees from +x); each sector is a vertical uniform linear
array of ``n_elements`` elements spaced lambda/2 with an electrical down-tilt. Angles are radians:
zenith theta (0 = straight up, pi/2 = horizon), azimuth phi in the ground plane, elevation = pi/2 - theta.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skylane.radio.geometry import link_geometry

# TR 38.901 Table 7.3-1 element pattern.
G_MAX_DBI = 8.0  # boresight element gain
THETA_3DB_RAD = np.deg2rad(65.0)  # vertical half-power beamwidth
PHI_3DB_RAD = np.deg2rad(65.0)  # horizontal half-power beamwidth
SLA_V_DB = 30.0  # vertical side-lobe attenuation
A_MAX_DB = 30.0  # front-to-back ratio, also the floor of the combined element pattern
SECTOR_BORESIGHTS_RAD: tuple[float, ...] = (0.0, 2.0 * np.pi / 3.0, 4.0 * np.pi / 3.0)

# The ideal array factor has exact nulls (|AF|^2 = 0, -inf dB) at psi = 2 pi m / N. Real arrays fill them
# in; skylane floors the array gain at -30 dB, i.e. 39 dB below the 8-element main lobe (+9.03 dB), about
# the null depth of a practical panel, so that a UAV flying through a null sees a deep but finite fade.
AF_FLOOR_DB = -30.0


def wrap_angle_rad(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def vertical_pattern_db(zenith_rad: ArrayLike) -> NDArray[np.float64]:
    """A_V(theta) = -min(12 ((theta - 90 deg) / 65 deg)^2, 30) (paper Eq. 2 corrected; TR 38.901 Table 7.3-1).

    ``zenith_rad`` is theta.
    """
    off = (np.asarray(zenith_rad, dtype=np.float64) - 0.5 * np.pi) / THETA_3DB_RAD
    return -np.minimum(12.0 * off * off, SLA_V_DB)


def horizontal_pattern_db(azimuth_rad: ArrayLike) -> NDArray[np.float64]:
    """A_H(phi) = -min(12 (phi / 65 deg)^2, 30), phi wrapped to [-180, 180) deg (paper Eq. 1 corrected;
    TR 38.901 Table 7.3-1)."""
    off = wrap_angle_rad(azimuth_rad) / PHI_3DB_RAD
    return -np.minimum(12.0 * off * off, A_MAX_DB)


def element_gain_dbi(zenith_rad: ArrayLike, azimuth_rad: ArrayLike) -> NDArray[np.float64]:
    """Element gain A = 8 dBi - min(-(A_V + A_H), 30) (paper Eq. 3 corrected; TR 38.901 Table 7.3-1).

    ``azimuth_rad`` is measured from the sector boresight.
    """
    combined = -(vertical_pattern_db(zenith_rad) + horizontal_pattern_db(azimuth_rad))
    return G_MAX_DBI - np.minimum(combined, A_MAX_DB)


def array_gain_db(elevation_rad: ArrayLike, n_elements: int, tilt_rad: ArrayLike) -> NDArray[np.float64]:
    """Power gain of the vertical ULA, 10 log |AF|^2 in dB (paper Eq. 4, squared to a power gain).

    psi = pi (sin(elev) + sin(tilt)), |AF|^2 = sin^2(N psi/2) / (N sin^2(psi/2)), lambda/2 spacing, so the
    main lobe points ``tilt_rad`` below the horizon. At psi = 0 (and the grating lobes psi = 2 pi k) the limit
    N is used (10 log10 N dB); the nulls are floored at ``AF_FLOOR_DB``, so the result is finite everywhere.
    """
    if n_elements < 1:
        raise ValueError(f"n_elements must be >= 1, got {n_elements}")
    half_psi = 0.5 * np.pi * (np.sin(np.asarray(elevation_rad, dtype=np.float64)) + np.sin(tilt_rad))
    den = np.sin(half_psi)
    at_limit = np.abs(den) < 1e-12
    num = np.sin(n_elements * half_psi)
    safe_den = np.where(at_limit, 1.0, den)
    af2 = np.where(at_limit, float(n_elements), num * num / (n_elements * safe_den * safe_den))
    return 10.0 * np.log10(np.maximum(af2, 10.0 ** (AF_FLOOR_DB / 10.0)))


def sector_gain_db(
    elevation_rad: ArrayLike, azimuth_rad: ArrayLike, n_elements: int, tilt_rad: ArrayLike
) -> NDArray[np.float64]:
    """BS gain G_ik toward a UAV, the best of the 3 sectors of element + array gain (paper Eq. 5).

    ``azimuth_rad`` is the direction BS -> UAV from +x; elements follow TR 38.901 Table 7.3-1. The array
    factor depends on elevation only, so it is the same for every sector.
    """
    elevation = np.asarray(elevation_rad, dtype=np.float64)
    azimuth = np.asarray(azimuth_rad, dtype=np.float64)
    zenith = 0.5 * np.pi - elevation
    best = np.max([element_gain_dbi(zenith, azimuth - b) for b in SECTOR_BORESIGHTS_RAD], axis=0)
    return best + array_gain_db(elevation, n_elements, tilt_rad)


def bs_gain_db(
    bs_xy: ArrayLike, bs_h: ArrayLike, uav_xyz: ArrayLike, n_elements: int, tilt_rad: float
) -> NDArray[np.float64]:
    """``sector_gain_db`` (paper Eq. 5) on the geometry of every UAV-BS pair, shape [..., n_uav, n_bs].

    ``bs_xy`` [..., n_bs, 2], ``bs_h`` scalar or [..., n_bs], ``uav_xyz`` [..., n_uav, 3].
    """
    geo = link_geometry(bs_xy, bs_h, uav_xyz)
    return sector_gain_db(geo.elevation_rad, geo.azimuth_rad, n_elements, tilt_rad)
