"""The speed grid of controlled UAVs: a speed's nearest set-point (a leaf kernel of the traffic package, used by the
meta-actions, the state's set-point derivation and the spawn)."""

from __future__ import annotations

import numpy as np

from .jit import kernel

__all__ = ["speed_to_index"]


@kernel
def speed_to_index(speed: float, target_speeds: np.ndarray) -> int:
    """Index of the set-point nearest to ``speed`` on the evenly spaced grid (``MDPVehicle.speed_to_index``).

    Rounds half to even, as numpy's ``round``.
    """
    n = target_speeds.size
    x = (speed - target_speeds[0]) / (target_speeds[n - 1] - target_speeds[0])
    return int(min(max(np.rint(x * (n - 1)), 0.0), n - 1.0))
