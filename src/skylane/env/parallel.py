"""PettingZoo ``ParallelEnv`` view over the batched core (one env copy): agents ``uav_0 .. uav_{n-1}``.

The view has no logic of its own: it maps agent dicts to the core's [1, U, 2] action array and the core's
arrays back to per-agent dicts. Unlike highway-env's multi-agent mode (its issues #273, #505, #656), every UAV
gets its own reward, termination and truncation. A UAV that collides is terminated and leaves ``agents``; the
others are truncated together at the time limit. There is no autoreset here: after the last agent is done,
``reset()`` starts the next episode, and a ``reset()`` without a seed continues the env copy's generator
exactly as the batched core's autoreset does, so the view and ``AerialHighwayCore`` give the same episodes
from the same seed.

This module also holds the config resolution that the Gymnasium views (``skylane.env.gym``) share with it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from skylane.config import SkylaneConfig, load_config, with_overrides, with_table
from skylane.env.core import N_TRANSPORT_ACTIONS, AerialHighwayCore

__all__ = ["AerialHighwayParallelEnv", "RenderedView", "resolve_config"]


ConfigLike = SkylaneConfig | Mapping[str, Any] | str | os.PathLike[str] | None


def resolve_config(config: ConfigLike = None, **overrides: Any) -> SkylaneConfig:
    """The scenario of a view: ``config`` (a SkylaneConfig; a dict as highway-env users write it, nested tables
    and / or dotted keys, applied to the defaults: ``{"bs": {"n_bs": 10}}`` or ``{"bs.n_bs": 10}``; a TOML path;
    or None for the defaults) with overrides.

    Overrides use ``section__field`` names, the keyword-argument spelling of skylane.config.with_overrides'
    dotted paths: ``bs__n_bs=10`` is ``{"bs.n_bs": 10}``, ``uavs__target_speed=20.0`` is
    ``{"uavs.target_speed": 20.0}``; a top-level field is its bare name (``seed=3``). Unknown names and bad
    values raise skylane.config.ConfigError.
    """
    if config is None:
        config = SkylaneConfig()
    elif isinstance(config, (str, os.PathLike)):
        config = load_config(config)
    elif isinstance(config, Mapping):
        config = with_table(SkylaneConfig(), config)
    elif not isinstance(config, SkylaneConfig):
        raise TypeError(
            f"config is a {type(config).__name__}: expected a SkylaneConfig, a dict, a TOML path or None"
        )
    if not overrides:
        return config
    return with_overrides(config, {name.replace("__", "."): value for name, value in overrides.items()})


class RenderedView:
    """What the three views share: the Fig. 1 renderer of their core's env copies, built on first use."""

    render_mode: str | None
    config: SkylaneConfig
    core: AerialHighwayCore
    _renderer: Any = None

    def _open(
        self,
        config: ConfigLike,
        render_mode: str | None,
        overrides: Mapping[str, Any],
        n_envs: int = 1,
        autoreset: bool = False,
    ) -> None:
        """Resolve the scenario and build the core (the single-episode views keep the final state: no autoreset)."""
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is unknown: allowed None, 'rgb_array'")
        self.config = resolve_config(config, **overrides)
        self.core = AerialHighwayCore(self.config, n_envs=n_envs, autoreset=autoreset)
        self.render_mode = render_mode
        self._renderer = None

    @staticmethod
    def default_config() -> dict[str, Any]:
        """The default scenario as a nested dict (highway-env's ``default_config``): edit it and pass it back as
        ``config`` or to :meth:`configure`."""
        return SkylaneConfig().to_dict()

    def configure(self, config: Mapping[str, Any]) -> None:
        """Apply a (nested or dotted) table to this view's scenario, as highway-env's ``configure``: the view is
        rebuilt under the new config (its spaces too, if they change); call ``reset()`` before the next step."""
        new = with_table(self.config, config)
        self._close_renderer()
        self._rebuild(new)

    def _rebuild(self, config: SkylaneConfig) -> None:
        self.__init__(config, render_mode=self.render_mode, dict_obs=self.dict_obs)  # type: ignore[misc]

    def _frames(self, handovers: Sequence[np.ndarray | None]) -> list[np.ndarray] | None:
        """One RGB frame per env copy (render_mode "rgb_array"), or None with a warning without a render_mode."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() without a render_mode: create the env with render_mode='rgb_array'"
            )
            return None
        if self._renderer is None:
            from skylane.env.render import AerialHighwayRenderer

            self._renderer = AerialHighwayRenderer(self.config)
        return [self._renderer.render(self.core, e, handover=h) for e, h in enumerate(handovers)]

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _with_mask_space(
    box: gymnasium.spaces.Box,
    core: AerialHighwayCore,
    dict_obs: bool,
    split: bool = False,
    joint: bool = False,
) -> gymnasium.Space:
    """``box``, or with ``dict_obs`` the dict {"observation": box, "action_mask": int8 0/1}: the mask in the canonical
    layout (the meta-actions, then the candidate indices; repeated per UAV in the single-agent view), or with
    ``split`` (the PettingZoo view) as the tuple ([5] meta-action mask, [n_rf] candidate mask) that
    ``MultiDiscrete([5, n_rf]).sample(mask=...)`` takes, or with ``joint`` (the PettingZoo view's flat actions) as
    the [5 * n_rf] mask of the pairs that ``Discrete(5 * n_rf).sample(mask=...)`` takes."""
    if not dict_obs:
        return box
    n_meta, n_rf = core.action_dims
    if joint:
        mask: gymnasium.Space = gymnasium.spaces.Box(0, 1, (n_meta * n_rf,), dtype=np.int8)
    elif split:
        mask = gymnasium.spaces.Tuple(
            (
                gymnasium.spaces.Box(0, 1, (n_meta,), dtype=np.int8),
                gymnasium.spaces.Box(0, 1, (n_rf,), dtype=np.int8),
            )
        )
    else:
        mask = gymnasium.spaces.Box(0, 1, ((n_meta + n_rf) * (box.shape[0] // core.obs_dim),), dtype=np.int8)
    return gymnasium.spaces.Dict({"observation": box, "action_mask": mask})


def _branch_masks(masks: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each UAV's flat int8 [5 + n_rf] mask (``masks`` [U, 5 + n_rf]) as (meta-action mask, candidate mask) views:
    what ``MultiDiscrete([5, n_rf]).sample(mask=...)`` (and PettingZoo's API test, which samples with it) expects."""
    meta, cand = masks[:, :N_TRANSPORT_ACTIONS], masks[:, N_TRANSPORT_ACTIONS:]
    return [(meta[k], cand[k]) for k in range(len(masks))]  # indexing makes views faster than iterating does


def _joint_masks(masks: np.ndarray) -> np.ndarray:
    """Each UAV's mask of the flat action a = meta * n_rf + candidate (``masks`` [U, 5 + n_rf] int8 -> [U, 5 * n_rf]
    int8): a pair is allowed when its meta-action and its candidate index both are."""
    meta, cand = masks[:, :N_TRANSPORT_ACTIONS], masks[:, N_TRANSPORT_ACTIONS:]
    return (meta[:, :, None] & cand[:, None, :]).reshape(len(masks), -1)


def _check_flag(name: str, value: Any) -> bool:
    """A view's on / off keyword, refused unless it is a bool (a string "False" would read as on)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} = {value!r} is invalid: allowed True or False")
    return bool(value)


def radio_infos(core: AerialHighwayCore) -> dict[str, np.ndarray]:
    """The ``radio_info`` entries of the views: each link's shadowing (dB) and LoS weight, [E, U, B] copies."""
    return {"shadow_db": core.shadow_db.copy(), "los": core.los.copy()}


class AerialHighwayParallelEnv(RenderedView, ParallelEnv):
    """The paper's multi-UAV MDP as a PettingZoo ParallelEnv (see the module docstring).

    - ``observation_space(agent)``: Box(obs_low, obs_high) float32 (skylane.env.observation's layout);
    - ``action_space(agent)``: MultiDiscrete([5, n_rf]) = (highway-env meta-action, index into the candidate
      list);
    - rewards: r_tran + r_comm (Eqs. 13-14, the learning target's sum); infos per agent: ``r_tran``,
      ``r_comm``, ``serving_bs`` (-1: disconnected), ``handover`` (eta_k), ``action_mask`` (a tuple of int8
      masks, [5] for the meta-action and [n_rf] for the candidate index, the form Gymnasium's
      ``MultiDiscrete.sample(mask=...)`` takes; comm indices past the candidate list are 0) and, on the episode's last step,
      ``metrics`` (docs/MODEL.md section 8 metrics; not ``episode``, which Gymnasium's RecordEpisodeStatistics and SB3's
      Monitor write). ``reset()`` infos carry the same scalar keys (``r_tran`` and ``r_comm`` 0.0, ``handover``
      False: no slot has run), so a wrapper that builds its info spec from the reset infos (TorchRL's) takes the
      step infos; the nested ``metrics`` is the one key such a wrapper drops (skylane.integrations.torchrl does).
    - ``state()`` / ``state_space``: every UAV's observation stacked (for a centralised critic);
    - ``dict_obs=True``: observations are ``{"observation", "action_mask"}`` dicts, the mask the info's tuple
      (int8 [5] and [n_rf]: ``action_space(agent).sample(mask=obs[agent]["action_mask"])`` works, and PettingZoo's
      API test samples with it; ``np.concatenate`` gives the canonical [5 + n_rf] layout); ``max_cycles``: the episode
      length (PettingZoo's name).
    - ``radio_info=True``: reset and step infos also carry the agent's links' large-scale state at the returned
      observation's geometry, ``shadow_db`` (dB) and ``los`` (P_LoS, or the state 0 / 1), float [n_bs].
    - ``flat_actions=True``: ``action_space(agent)`` is Discrete(5 * n_rf), action a the pair (a // n_rf, a % n_rf),
      and ``action_mask`` (info and ``dict_obs``) the joint int8 [5 * n_rf] mask of the pairs (a pair is allowed
      when both its parts are): the form of one Categorical per agent, which BenchMARL's discrete models and
      TorchRL's masked categorical specs take.
    - ``ignore_done_actions=True``: actions for agents that are done are dropped (TorchRL sends one for every
      agent of a group). Off by default: PettingZoo's contract (an action for each agent in ``env.agents``, no
      other) stands, and an action for a done agent is a ValueError.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "skylane_aerial_highway_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 4,
    }

    def __init__(
        self,
        config: ConfigLike = None,
        render_mode: str | None = None,
        *,
        dict_obs: bool = False,
        max_cycles: int | None = None,
        radio_info: bool = False,
        flat_actions: bool = False,
        ignore_done_actions: bool = False,
        **overrides: Any,
    ):
        self.dict_obs, self.radio_info = (
            _check_flag("dict_obs", dict_obs),
            _check_flag("radio_info", radio_info),
        )
        self.flat_actions = _check_flag("flat_actions", flat_actions)
        self.ignore_done_actions = _check_flag("ignore_done_actions", ignore_done_actions)
        if max_cycles is not None:  # PettingZoo's name for the episode length
            overrides = {**overrides, "episode__duration": max_cycles}
        self._open(config, render_mode, overrides)
        self.possible_agents = [f"uav_{k}" for k in range(self.core.n_uavs)]
        self.agents: list[str] = []
        self._flying_set: set[str] = set()
        self._index = {agent: k for k, agent in enumerate(self.possible_agents)}
        # the same space object on every call (the API test requires it; action-space seeding relies on it)
        box = gymnasium.spaces.Box(self.core.obs_low, self.core.obs_high, dtype=np.float32)
        self._obs_spaces = {
            a: _with_mask_space(box, self.core, dict_obs, split=True, joint=self.flat_actions)
            for a in self.possible_agents
        }
        # the centralised state (a centralised critic's input): every UAV's observation, stacked
        self.state_space = gymnasium.spaces.Box(
            np.tile(self.core.obs_low, self.core.n_uavs),
            np.tile(self.core.obs_high, self.core.n_uavs),
            dtype=np.float32,
        )
        n_meta, n_rf = self.core.action_dims
        self._action_spaces = {
            a: gymnasium.spaces.Discrete(n_meta * n_rf)
            if self.flat_actions
            else gymnasium.spaces.MultiDiscrete([n_meta, n_rf])
            for a in self.possible_agents
        }
        self._handover = np.zeros(self.core.n_uavs, dtype=bool)

    def _rebuild(self, config: SkylaneConfig) -> None:
        self.__init__(  # type: ignore[misc]
            config,
            render_mode=self.render_mode,
            dict_obs=self.dict_obs,
            radio_info=self.radio_info,
            flat_actions=self.flat_actions,
            ignore_done_actions=self.ignore_done_actions,
        )

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        self._check_known(agent)
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.MultiDiscrete | gymnasium.spaces.Discrete:
        self._check_known(agent)
        return self._action_spaces[agent]

    def _masks(self, mask: np.ndarray) -> Sequence[Any]:
        """Each UAV's action mask as this view gives it, from the core's [U, 5 + n_rf] mask: the joint [5 * n_rf]
        mask (``flat_actions``) or the (meta-action, candidate) pair."""
        mask = mask.astype(np.int8)
        return _joint_masks(mask) if self.flat_actions else _branch_masks(mask)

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
        self._set_agents(self.possible_agents[:])
        self._handover[:] = False
        serving, branches = self.core.serving[0], self._masks(mask[0])
        # the step infos' scalar keys, before any slot has run
        infos = {
            a: {
                "r_tran": 0.0,
                "r_comm": 0.0,
                "serving_bs": int(serving[k]),
                "handover": False,
                "action_mask": branches[k],
            }
            for k, a in enumerate(self.agents)
        }
        self._add_radio_infos(infos, range(len(self.agents)))
        return dict(
            zip(self.agents, self._obs(obs[0], branches, range(len(self.agents))), strict=True)
        ), infos

    def _obs(self, obs: np.ndarray, branches: Sequence[Any], ks: Sequence[int]) -> list[Any]:
        """The observations of UAVs ``ks``, from obs [U, D] and each UAV's (meta-action, candidate) int8 masks."""
        if self.dict_obs:
            return [{"observation": obs[k], "action_mask": branches[k]} for k in ks]
        return [obs[k] for k in ks]

    def state(self) -> np.ndarray:
        """Every UAV's current observation, stacked [U * obs_dim] (zeros for a UAV that is done)."""
        return self.core.observations()[0].reshape(-1)

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One slot; ``actions`` maps every flying agent to its (meta-action, candidate index)."""
        flying = self.agents
        if not flying:
            raise RuntimeError("no flying agents: call reset() to start an episode")
        if actions.keys() != self._flying_set and not self._only_done_extra(actions):
            self._explain_agents(actions)
        try:
            a = np.array([actions[agent] for agent in flying])
        except ValueError:  # ragged: some agent's action has another shape
            a = None
        # signed or unsigned integers (bool is kind "b"); np.issubdtype costs more than the rest of the test
        shape = (len(flying),) if self.flat_actions else (len(flying), 2)
        if a is None or a.shape != shape or a.dtype.kind not in "iu":
            self._explain_action(actions)
        if self.flat_actions:
            a = self._pairs(a, flying)
        if (
            len(flying) == self.core.n_uavs
        ):  # everyone flies (most slots): the actions are the batch, in order
            ks: Sequence[int] = range(len(flying))
            batch = a[None]
        else:  # the core ignores the actions of UAVs that are done
            ks = [self._index[agent] for agent in flying]
            batch = np.zeros((1, self.core.n_uavs, 2), dtype=np.int64)
            batch[0, ks] = a
        res = self.core.step(batch)

        # Python scalars once per array, not per agent: this loop is most of the view's cost per slot
        r_tran, r_comm = res.r_tran[0].tolist(), res.r_comm[0].tolist()
        term, trunc = res.terminated[0].tolist(), res.truncated[0].tolist()
        serving, handover = res.serving[0].tolist(), res.handover[0].tolist()
        branches = self._masks(res.next_mask[0])
        # the true successor, never an autoreset's first
        obs = dict(zip(flying, self._obs(res.next_obs[0], branches, ks), strict=True))
        rewards, terms, truncs, infos = {}, {}, {}, {}
        for agent, k in zip(flying, ks, strict=True):
            rewards[agent] = r_tran[k] + r_comm[k]
            terms[agent], truncs[agent] = term[k], trunc[k]
            infos[agent] = {
                "r_tran": r_tran[k],
                "r_comm": r_comm[k],
                "serving_bs": serving[k],
                "handover": handover[k],
                "action_mask": branches[k],
            }
            if res.episodes:
                infos[agent]["metrics"] = dict(res.episodes[0])
        self._add_radio_infos(infos, ks)
        self._handover = res.handover[0]  # this step's own array: nothing else holds it
        if any(term) or any(trunc):  # (of all UAVs: those done before are neither)
            self._set_agents([agent for agent in flying if not (terms[agent] or truncs[agent])])
        return obs, rewards, terms, truncs, infos

    def _add_radio_infos(self, infos: dict[str, dict[str, Any]], ks: Sequence[int]) -> None:
        """With ``radio_info``, each agent's links' ``shadow_db`` and ``los`` [n_bs] (of agents ``ks``, in order)."""
        if self.radio_info:
            radio = radio_infos(self.core)
            for agent, k in zip(infos, ks, strict=True):
                infos[agent].update({key: v[0, k] for key, v in radio.items()})

    def _set_agents(self, agents: list[str]) -> None:
        self.agents = agents
        self._flying_set = set(agents)

    def _only_done_extra(self, actions: Mapping[str, Any]) -> bool:
        """With ``ignore_done_actions``: whether ``actions`` holds every flying agent and, beyond them, only agents
        that are done (whose actions step() then drops)."""
        if not self.ignore_done_actions or not self._flying_set <= actions.keys():
            return False
        return all(agent in self._index for agent in actions)

    def _pairs(self, a: np.ndarray, flying: Sequence[str]) -> np.ndarray:
        """Flat actions [n] -> (meta-action, candidate index) pairs [n, 2]; one outside 0..5 * n_rf - 1 is refused."""
        n = self._action_spaces[flying[0]].n
        bad = np.flatnonzero((a < 0) | (a >= n))
        if len(bad):
            k = int(bad[0])
            raise ValueError(f"action of {flying[k]} = {int(a[k])} is invalid: allowed 0..{n - 1}")
        return np.stack(np.divmod(a.astype(np.int64), self.core.n_rf), axis=-1)

    def _explain_agents(self, actions: Mapping[str, Any]) -> None:
        """Raise the error for an action dict whose keys are not exactly the flying agents."""
        for agent in actions:
            self._check_known(agent)
        dead = sorted(set(actions) - self._flying_set)
        if dead and not self.ignore_done_actions:
            raise ValueError(
                f"actions for agents that are done: {dead}; flying agents: {self.agents} "
                "(ignore_done_actions=True drops them)"
            )
        missing = [agent for agent in self.agents if agent not in actions]
        raise ValueError(f"no action for the flying agents {missing}: give one for every agent in env.agents")

    def _explain_action(self, actions: Mapping[str, Any]) -> None:
        """Raise the error for the first flying agent whose action is not two integers (one, ``flat_actions``)."""
        for agent in self.agents:
            a = np.asarray(actions[agent])
            if self.flat_actions and a.shape != ():
                raise ValueError(
                    f"action of {agent} has shape {a.shape}: expected one integer (flat_actions: "
                    "meta-action * n_rf + candidate index)"
                )
            if not self.flat_actions and a.shape != (2,):
                raise ValueError(
                    f"action of {agent} has shape {a.shape}: expected (2,) = (meta-action, candidate index)"
                )
            if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"action of {agent} has dtype {a.dtype}: expected integers")
        raise ValueError("actions are not one (meta-action, candidate index) pair of integers per agent")

    def render(self) -> np.ndarray | None:
        """The paper's Fig. 1 top view of the current slot as an RGB array (render_mode "rgb_array")."""
        frames = self._frames([self._handover])
        return None if frames is None else frames[0]

    def close(self) -> None:
        self._close_renderer()
