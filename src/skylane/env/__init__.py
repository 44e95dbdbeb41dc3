"""The multi-UAV environment: the batched core (``core``) and thin standard-API views over it.

- ``skylane.env.core.AerialHighwayCore``: arrays in, arrays out over [n_envs, n_uavs];
- ``skylane.env.parallel.AerialHighwayParallelEnv``: PettingZoo ParallelEnv (``skylane.parallel_env()``);
- ``skylane.env.gym.AerialHighwayEnv`` / ``AerialHighwayVectorEnv``: Gymnasium single-agent (centralised) and
  native batched views (``gymnasium.make("skylane/AerialHighway-v0")``, ``gymnasium.make_vec``);
- ``skylane.env.render``: the paper's Fig. 1 top view and episode videos (for the ``skylane render`` command).

The views are imported on first use, so ``import skylane.env`` does not pull in PettingZoo, Gymnasium or
matplotlib.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "AerialHighwayCore",
    "AerialHighwayEnv",
    "AerialHighwayParallelEnv",
    "AerialHighwayRenderer",
    "AerialHighwayVectorEnv",
    "StepResult",
]

_LAZY = {
    "AerialHighwayCore": "skylane.env.core",
    "StepResult": "skylane.env.core",
    "AerialHighwayParallelEnv": "skylane.env.parallel",
    "AerialHighwayEnv": "skylane.env.gym",
    "AerialHighwayVectorEnv": "skylane.env.gym",
    "AerialHighwayRenderer": "skylane.env.render",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'skylane.env' has no attribute {name!r}")
