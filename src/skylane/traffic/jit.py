"""The numba decorator of the traffic kernels."""

from __future__ import annotations

from collections.abc import Callable

from numba import njit


def kernel(function: Callable) -> Callable:
    """Compile a traffic kernel: nopython, cached on disk, without numba's reference counting.

    The kernels never allocate (callers pass scratch arrays), so the runtime's per-call increments and
    decrements of every array argument are pure overhead: with many small helper calls per vehicle and
    substep they cost more than the physics (measured: ~50 ns per call of a 4-array helper).
    """
    return njit(cache=True, _nrt=False)(function)


def inlined_kernel(function: Callable) -> Callable:
    """A :func:`kernel` that numba inlines into its callers (for the per-vehicle steps of the slot loop).

    LLVM declines to inline these larger helpers, and each call then copies its five array descriptors
    (~45 machine words): measured, that is half the cost of a bicycle step.
    """
    return njit(cache=True, _nrt=False, inline="always")(function)
