"""PettingZoo ``ParallelEnv`` view over the batched core (one env copy): agents ``uav_0 .. uav_{n-1}``.

The view has no logic of its own: it maps agent dicts to the core's [1, U, 2] action array and the core's
arrays back to per-agent dicts. Unlike highway-env's multi-agent mode (its issues #273, #505, #656), every UAV
gets its own reward, termination and truncation. A UAV that collides is terminated and leaves ``agents``; the
others are truncated together at the time limit. There is no autoreset here: after the last agent is done,
``reset()`` starts the next episode, and a ``reset()`` without a seed continues the env copy's generator
exactly as the batched core's autoreset does, so the view and ``AerialHighwayCore`` give the same episodes
from the same seed.

This module also holds what the Gymnasium views (``skylane.env.gym``) share with it: config resolution, action
checks and :class:`ViewCore`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from skylane.config import SkylaneConfig, load_config, with_overrides
from skylane.env.core import AerialHighwayCore, StepResult

__all__ = ["AerialHighwayParallelEnv", "ViewCore", "check_actions", "resolve_config"]

ACTION_BRANCHES = ("transport", "communication")


def resolve_config(
    config: SkylaneConfig | str | os.PathLike[str] | None = None, **overrides: Any
) -> SkylaneConfig:
    """The scenario of a view: ``config`` (a SkylaneConfig, a TOML path, or None for SPEC.md's defaults) with
    overrides.

    Overrides use ``section__field`` names, the keyword-argument spelling of skylane.config.with_overrides'
    dotted paths: ``bs__n_bs=10`` is ``{"bs.n_bs": 10}``, ``uavs__target_speed=20.0`` is
    ``{"uavs.target_speed": 20.0}``; a top-level field is its bare name (``seed=3``). Unknown names and bad
    values raise skylane.config.ConfigError.
    """
    if config is None:
        config = SkylaneConfig()
    elif isinstance(config, (str, os.PathLike)):
        config = load_config(config)
    elif not isinstance(config, SkylaneConfig):
        raise TypeError(f"config is a {type(config).__name__}: expected a SkylaneConfig, a TOML path or None")
    if not overrides:
        return config
    return with_overrides(config, {name.replace("__", "."): value for name, value in overrides.items()})


class ViewCore(AerialHighwayCore):
    """The core, optionally without autoreset, plus ``new_episodes()``: what the single-episode views need.

    With ``autoreset=False`` an env copy whose episode ended keeps its final state (``obs`` equals
    ``next_obs``) so that the final frame can be rendered and the final observation handed out;
    ``new_episodes()`` then does what the autoreset would have done, drawing from the same generators in the
    same order, so episode n of a view equals episode n of an autoresetting core with the same seed.
    """

    def __init__(self, config: SkylaneConfig | None = None, n_envs: int = 1, autoreset: bool = True):
        super().__init__(config, n_envs)
        self.autoreset = autoreset
        self._deferring = False  # inside step() of a copy that must not autoreset
        self._skip_observe = False

    def step(self, actions: np.ndarray, autopilot: np.ndarray | None = None) -> StepResult:
        self._deferring = not self.autoreset
        try:
            return super().step(actions, autopilot)
        finally:
            self._deferring = self._skip_observe = False

    def _reset_envs(self, envs: np.ndarray) -> None:
        if self._deferring:  # the core's autoreset: leave the final state in place (and do not re-observe it)
            self._skip_observe = True
            return
        super()._reset_envs(envs)

    def _observe(self, envs: np.ndarray) -> None:
        if self._skip_observe:
            self._skip_observe = False
            return
        super()._observe(envs)

    def new_episodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Start the next episode of every env copy from its running generator; (obs, mask) as reset()."""
        if not self.rngs:
            return self.reset()
        envs = np.arange(self.n_envs)
        self._reset_envs(envs)
        self._observe(envs)
        return self._obs.copy(), self.action_mask()


def check_actions(actions: np.ndarray, live: np.ndarray, action_dims: Sequence[int]) -> np.ndarray:
    """Validate int actions [E, U, 2] of the ``live`` [E, U] UAVs against MultiDiscrete(action_dims); returns
    int64.

    The error names the env copy, the UAV and the branch, which the core's own check cannot do for a view's
    user. Actions of UAVs that are not live are ignored (by the core), so they are not checked.
    """
    actions = np.asarray(actions)
    if actions.dtype == np.bool_ or not np.issubdtype(actions.dtype, np.integer):
        raise ValueError(
            f"actions have dtype {actions.dtype}: expected integers (meta-action, candidate index)"
        )
    for d, (branch, n) in enumerate(zip(ACTION_BRANCHES, action_dims, strict=True)):
        bad = live & ((actions[..., d] < 0) | (actions[..., d] >= n))
        if bad.any():
            e, k = np.argwhere(bad)[0]
            raise ValueError(
                f"{branch} action {int(actions[e, k, d])} of UAV {k} (env copy {e}) is out of range: "
                f"allowed 0..{n - 1}"
            )
    return actions.astype(np.int64, copy=False)


class AerialHighwayParallelEnv(ParallelEnv):
    """The paper's multi-UAV MDP as a PettingZoo ParallelEnv (see the module docstring).

    - ``observation_space(agent)``: Box(obs_low, obs_high) float32 (skylane.env.observation's layout);
    - ``action_space(agent)``: MultiDiscrete([5, n_rf]) = (highway-env meta-action, index into the candidate
      list);
    - rewards: r_tran + r_tele (Eqs. 13-14, the learning target's sum); infos per agent: ``r_tran``,
      ``r_tele``, ``serving_bs`` (-1: disconnected), ``handover`` (eta_k), ``action_mask`` (int8 [5 + n_rf],
      the PettingZoo convention; tele indices past the candidate list are 0) and, on the episode's last step,
      ``episode`` (SPEC.md section 8 metrics). ``reset()`` infos carry ``serving_bs`` and ``action_mask``
      only.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "skylane_aerial_highway_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 4,
    }

    def __init__(
        self,
        config: SkylaneConfig | str | os.PathLike[str] | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r} is unknown: allowed None, 'rgb_array'")
        self.config = resolve_config(config, **overrides)
        self.core = ViewCore(self.config, n_envs=1, autoreset=False)
        self.render_mode = render_mode
        self.possible_agents = [f"uav_{k}" for k in range(self.core.n_uavs)]
        self.agents: list[str] = []
        self._index = {agent: k for k, agent in enumerate(self.possible_agents)}
        # the same space object on every call (the API test requires it; action-space seeding relies on it)
        self._obs_spaces = {
            a: gymnasium.spaces.Box(self.core.obs_low, self.core.obs_high, dtype=np.float32)
            for a in self.possible_agents
        }
        self._action_spaces = {
            a: gymnasium.spaces.MultiDiscrete(list(self.core.action_dims)) for a in self.possible_agents
        }
        self._handover = np.zeros(self.core.n_uavs, dtype=bool)
        self._renderer = None

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        self._check_known(agent)
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.MultiDiscrete:
        self._check_known(agent)
        return self._action_spaces[agent]

    def _check_known(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(
                f"agent {agent!r} is unknown: agents are uav_0..uav_{len(self.possible_agents) - 1}"
            )

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """A new episode: ``seed`` reseeds the core; None continues its generator (config.seed at first)."""
        obs, mask = self.core.reset(seed) if seed is not None else self.core.new_episodes()
        self.agents = self.possible_agents[:]
        self._handover[:] = False
        serving = self.core.serving[0]
        infos = {
            a: {"serving_bs": int(serving[k]), "action_mask": mask[0, k].astype(np.int8)}
            for k, a in enumerate(self.agents)
        }
        return {a: obs[0, k] for k, a in enumerate(self.agents)}, infos

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One slot; ``actions`` maps every live agent to its (meta-action, candidate index)."""
        if not self.agents:
            raise RuntimeError("no live agents: call reset() to start an episode")
        for agent in actions:
            self._check_known(agent)
        dead = sorted(set(actions) - set(self.agents))
        if dead:
            raise ValueError(f"actions for agents that are done: {dead}; live agents: {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(
                f"no action for the live agents {missing}: give one for every agent in env.agents"
            )

        U = self.core.n_uavs
        batch = np.zeros((1, U, 2), dtype=np.int64)
        live = np.zeros((1, U), dtype=bool)
        for agent, action in actions.items():
            a = np.asarray(action)
            if a.shape != (2,):
                raise ValueError(
                    f"action of {agent} has shape {a.shape}: expected (2,) = (meta-action, candidate index)"
                )
            if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"action of {agent} has dtype {a.dtype}: expected integers")
            k = self._index[agent]
            batch[0, k], live[0, k] = a, True
        res = self.core.step(check_actions(batch, live, self.core.action_dims))

        stepped = self.agents
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for agent in stepped:
            k = self._index[agent]
            obs[agent] = res.next_obs[0, k]  # the true successor, never an autoreset's first observation
            rewards[agent] = float(res.r_tran[0, k]) + float(res.r_tele[0, k])
            terms[agent] = bool(res.terminated[0, k])
            truncs[agent] = bool(res.truncated[0, k])
            infos[agent] = {
                "r_tran": float(res.r_tran[0, k]),
                "r_tele": float(res.r_tele[0, k]),
                "serving_bs": int(res.serving[0, k]),
                "handover": bool(res.handover[0, k]),
                "action_mask": res.next_mask[0, k].astype(np.int8),
            }
            if res.episodes:
                infos[agent]["episode"] = dict(res.episodes[0])
        self._handover = res.handover[0].copy()
        self.agents = [a for a in stepped if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def render(self) -> np.ndarray | None:
        """The paper's Fig. 1 top view of the current slot as an RGB array (render_mode "rgb_array")."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() without a render_mode: create the env with render_mode='rgb_array'"
            )
            return None
        if self._renderer is None:
            from skylane.env.render import AerialHighwayRenderer

            self._renderer = AerialHighwayRenderer(self.config)
        return self._renderer.render(self.core, 0, handover=self._handover)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
