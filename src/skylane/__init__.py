"""skylane: joint transport and communication control of cellular-connected UAVs on an aerial highway."""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

ENV_ID = "skylane/AerialHighway-v0"


def parallel_env(config: Any = None, render_mode: str | None = None, **overrides: Any) -> Any:
    """The PettingZoo ParallelEnv of the paper's multi-UAV MDP (AerialHighwayParallelEnv).

    ``config``: a skylane.config.SkylaneConfig, a TOML path, or None (the defaults of docs/MODEL.md). ``overrides`` use
    ``section__field`` names for skylane.config.with_overrides' dotted paths, e.g. ``parallel_env(bs__n_bs=10,
    uavs__target_speed=20.0)`` is ``{"bs.n_bs": 10, "uavs.target_speed": 20.0}``; top-level fields by bare
    name.
    """
    from skylane.env.parallel import AerialHighwayParallelEnv  # lazy: `import skylane` stays light

    return AerialHighwayParallelEnv(config, render_mode=render_mode, **overrides)


def _register_gymnasium_envs() -> None:
    """``gymnasium.make("skylane/AerialHighway-v0")`` and its make_vec vector entry point (entry points are
    strings, so nothing of skylane's simulator is imported here).
    """
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:  # a re-import (importlib.reload) must not register twice
        register(
            id=ENV_ID,
            entry_point="skylane.env.gym:AerialHighwayEnv",
            vector_entry_point="skylane.env.gym:AerialHighwayVectorEnv",
        )


_register_gymnasium_envs()
