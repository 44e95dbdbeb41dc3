"""UAV-BS link geometry: distances and angles seen from each BS, shape [..., n_uav, n_bs]."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

# The 3GPP path-loss laws are logarithmic in d3D; a UAV exactly at a BS's antenna height straight above
# it would give log(0). One metre is far inside every table's validity range (TR 36.777 assumes
# d2D >= 10 m), so the floor only keeps that corner finite and never changes a realistic link.
D3D_MIN_M = 1.0


class LinkGeometry(NamedTuple):
    """Geometry of every UAV-BS pair, each field [..., n_uav, n_bs], SI units, radians."""

    d2d_m: NDArray[np.float64]
    d3d_m: NDArray[np.float64]
    azimuth_rad: NDArray[np.float64]  # direction BS -> UAV in the ground plane, from +x, in (-pi, pi]
    elevation_rad: NDArray[np.float64]  # angle above the BS's horizontal plane, in [-pi/2, pi/2]


def distance_3d_m(d2d_m: ArrayLike, h_uav_m: ArrayLike, h_bs_m: ArrayLike) -> NDArray[np.float64]:
    """d3D = sqrt(d2D^2 + (h_uav - h_bs)^2) (docs/MODEL.md section 3), floored at ``D3D_MIN_M``."""
    d2d = np.asarray(d2d_m, dtype=np.float64)
    dh = np.asarray(h_uav_m, dtype=np.float64) - np.asarray(h_bs_m, dtype=np.float64)
    return np.maximum(np.sqrt(d2d * d2d + dh * dh), D3D_MIN_M)


def link_geometry(bs_xy: ArrayLike, bs_h: ArrayLike, uav_xyz: ArrayLike) -> LinkGeometry:
    """Distances and angles from every BS to every UAV.

    ``bs_xy`` is [..., n_bs, 2], ``bs_h`` a scalar or [..., n_bs], ``uav_xyz`` [..., n_uav, 3] (z = altitude
    above ground); leading shapes broadcast. Returns fields of shape [..., n_uav, n_bs].
    """
    bs = np.asarray(bs_xy, dtype=np.float64)
    uav = np.asarray(uav_xyz, dtype=np.float64)
    h_bs = np.asarray(bs_h, dtype=np.float64)
    if bs.shape[-1] != 2 or uav.shape[-1] != 3:
        raise ValueError(
            f"bs_xy must be [..., n_bs, 2] and uav_xyz [..., n_uav, 3], got {bs.shape} and {uav.shape}"
        )
    dx = uav[..., :, None, 0] - bs[..., None, :, 0]
    dy = uav[..., :, None, 1] - bs[..., None, :, 1]
    # bs_h is per BS (last axis) or scalar; [..., None, :] puts it on the n_bs axis of [..., n_uav, n_bs].
    dh = uav[..., :, None, 2] - (h_bs[..., None, :] if h_bs.ndim else h_bs)
    d2d = np.hypot(dx, dy)
    return LinkGeometry(
        d2d_m=d2d,
        d3d_m=np.maximum(np.hypot(d2d, dh), D3D_MIN_M),
        # Straight over a BS (d2D = 0) the direction is undefined; "+ 0.0" turns a -0.0 offset into +0.0 so that
        # it is 0 (sector 1's boresight) whatever the sign of the zero, as in the fast kernel (arctan2(0, -0) = pi).
        azimuth_rad=np.arctan2(dy, dx + 0.0),
        elevation_rad=np.arctan2(dh, d2d),
    )
