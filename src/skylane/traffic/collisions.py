"""Rotated-rectangle collisions with highway-env's swept separating-axis test.

Follows ``highway_env.utils.are_polygons_intersecting`` and ``RoadObject.handle_collisions`` /
``_is_colliding``.
"""

from __future__ import annotations

import numpy as np

from .jit import inlined_kernel, kernel
from .layout import (
    B_ACTIVE,
    B_CRASHED,
    B_HAS_IMPACT,
    F_IMPACT_X,
    F_IMPACT_Y,
    F_SPEED,
    F_X,
    F_Y,
)
from .params import P_DT, P_LENGTH, P_WIDTH


@kernel
def vehicle_polygon(
    x: float, y: float, c: float, s: float, length: float, width: float, out: np.ndarray
) -> None:
    """Body rectangle with heading direction (c, s), closed: 5 x 2 corners (``RoadObject.polygon``)."""
    half_l = length / 2
    half_w = width / 2
    for k in range(4):
        px = -half_l if k < 2 else half_l
        py = -half_w if (k == 0 or k == 3) else half_w
        out[k, 0] = c * px + -s * py + x
        out[k, 1] = s * px + c * py + y
    out[4, 0] = out[0, 0]
    out[4, 1] = out[0, 1]


@kernel
def _project(polygon: np.ndarray, nx: float, ny: float) -> tuple[float, float]:
    lo = polygon[0, 0] * nx + polygon[0, 1] * ny
    hi = lo
    for k in range(1, 5):
        q = polygon[k, 0] * nx + polygon[k, 1] * ny
        if q < lo:
            lo = q
        if q > hi:
            hi = q
    return lo, hi


@kernel
def _interval_distance(min_a: float, max_a: float, min_b: float, max_b: float) -> float:
    return min_b - max_a if min_a < min_b else min_a - max_b


@kernel
def are_polygons_intersecting(
    a: np.ndarray, b: np.ndarray, dax: float, day: float, dbx: float, dby: float
) -> tuple[bool, bool, float, float]:
    """Separating-axis test of two convex polygons, static and swept (``utils.are_polygons_intersecting``).

    Returns (intersecting now, intersecting after the relative displacement a - b, translation vector
    that separates them along the axis of least overlap). The projections of ``a`` are widened by the
    relative displacement, which is how highway-env anticipates a collision within one step.
    """
    intersecting = True
    will_intersect = True
    min_distance = np.inf
    axis_x = 0.0
    axis_y = 0.0
    for which in range(2):
        polygon = a if which == 0 else b
        for k in range(4):
            nx = -polygon[k + 1, 1] + polygon[k, 1]
            ny = polygon[k + 1, 0] - polygon[k, 0]
            norm = np.sqrt(nx * nx + ny * ny)
            nx /= norm
            ny /= norm
            min_a, max_a = _project(a, nx, ny)
            min_b, max_b = _project(b, nx, ny)
            if _interval_distance(min_a, max_a, min_b, max_b) > 0:
                intersecting = False
            velocity_projection = nx * (dax - dbx) + ny * (day - dby)
            if velocity_projection < 0:
                min_a += velocity_projection
            else:
                max_a += velocity_projection
            distance = _interval_distance(min_a, max_a, min_b, max_b)
            if distance > 0:
                will_intersect = False
            if not intersecting and not will_intersect:
                break
            if abs(distance) < min_distance:
                min_distance = abs(distance)
                # centre difference: mean of the four corners, summed in order as numpy's mean(axis=0)
                cx = (((a[0, 0] + a[1, 0]) + a[2, 0]) + a[3, 0]) / 4 - (
                    ((b[0, 0] + b[1, 0]) + b[2, 0]) + b[3, 0]
                ) / 4
                cy = (((a[0, 1] + a[1, 1]) + a[2, 1]) + a[3, 1]) / 4 - (
                    ((b[0, 1] + b[1, 1]) + b[2, 1]) + b[3, 1]
                ) / 4
                if cx * nx + cy * ny > 0:
                    axis_x = nx
                    axis_y = ny
                else:
                    axis_x = -nx
                    axis_y = -ny
    if will_intersect:
        return intersecting, will_intersect, min_distance * axis_x, min_distance * axis_y
    return intersecting, will_intersect, 0.0, 0.0


@inlined_kernel
def handle_collisions(
    fe: np.ndarray,
    be: np.ndarray,
    cos_h: np.ndarray,
    sin_h: np.ndarray,
    p: np.ndarray,
    poly_a: np.ndarray,
    poly_b: np.ndarray,
) -> None:
    """Check every pair of active vehicles of one copy once, i < j, after all have moved (``Road.step``).

    Per pair (``RoadObject.handle_collisions``): a bounding-circle pre-check widened by the first vehicle's
    travel in one step; then the swept SAT. A predicted overlap stores an impact of half the separating
    translation on each body (applied at their next step, which marks them crashed); a current overlap
    marks both crashed at once. ``cos_h`` / ``sin_h`` are the directions of the current headings.
    """
    dt = p[P_DT]
    length = p[P_LENGTH]
    width = p[P_WIDTH]
    diagonal = np.sqrt(length**2 + width**2)
    n = fe.shape[1]
    for i in range(n):
        if not be[B_ACTIVE, i]:
            continue
        xi = fe[F_X, i]
        yi = fe[F_Y, i]
        si = fe[F_SPEED, i]
        reach = (diagonal + diagonal) / 2 + si * dt
        for j in range(i + 1, n):
            if not be[B_ACTIVE, j]:
                continue
            dx = fe[F_X, j] - xi
            dy = fe[F_Y, j] - yi
            # |dx| or |dy| beyond reach already puts the centre distance beyond it (sqrt(fl(a^2)) = |a|)
            if abs(dx) > reach or abs(dy) > reach or np.sqrt(dx * dx + dy * dy) > reach:
                continue
            sj = fe[F_SPEED, j]
            vehicle_polygon(xi, yi, cos_h[i], sin_h[i], length, width, poly_a)
            vehicle_polygon(fe[F_X, j], fe[F_Y, j], cos_h[j], sin_h[j], length, width, poly_b)
            intersecting, will_intersect, tx, ty = are_polygons_intersecting(
                poly_a,
                poly_b,
                si * cos_h[i] * dt,
                si * sin_h[i] * dt,
                sj * cos_h[j] * dt,
                sj * sin_h[j] * dt,
            )
            if will_intersect:
                fe[F_IMPACT_X, i] = tx / 2
                fe[F_IMPACT_Y, i] = ty / 2
                fe[F_IMPACT_X, j] = -tx / 2
                fe[F_IMPACT_Y, j] = -ty / 2
                be[B_HAS_IMPACT, i] = True
                be[B_HAS_IMPACT, j] = True
            if intersecting:
                be[B_CRASHED, i] = True
                be[B_CRASHED, j] = True
