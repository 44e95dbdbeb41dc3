"""TorchRL env of skylane's PettingZoo view: :func:`make_torchrl_env` (needs the ``[marl]`` extra).

TorchRL's ``PettingZooWrapper`` takes the view once four of its defaults are set the way skylane's MDP needs:

- ``done_on_any=False``: the episode ends when every UAV is done, not at the first collision (with TorchRL's
  default for parallel envs a collision would silently reset the episode: 25 episodes of ~16 slots instead of 10
  of 40);
- ``use_mask=True``: a collided UAV leaves ``env.agents`` (PettingZoo's convention); TorchRL fills its entries with
  zeros, sets its done flags and gives the group a ``mask`` of the UAVs still flying;
- the view's ``flat_actions``: one Categorical of 5 * n_rf per UAV, so the joint action mask is TorchRL's
  ``("uav", "action_mask")`` [n_uavs, 5 * n_rf] and ``rand_action`` / masked distributions respect it (TorchRL's
  MultiDiscrete form, a Categorical of shape [2], wants a [2, 5] mask and is never updated when n_rf != 5);
- the view's ``ignore_done_actions``: TorchRL sends an action for every UAV of the group, done ones included.

The group is ``"uav"`` (agents ``uav_0`` .. ``uav_{n-1}``); ``"state"`` is the view's ``state()`` (every UAV's
observation stacked, for a centralised critic); ``("uav", "info")`` holds the per-UAV scalars ``r_tran``, ``r_comm``,
``serving_bs``, ``handover``. The episode's docs/MODEL.md section 8 metrics (the view's nested ``metrics`` info on the
last slot, which has no fixed spec) are kept out of the tensordict, in :attr:`SkylaneTorchRLEnv.episode_metrics`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
except ImportError as err:  # pragma: no cover - the extra is absent
    raise ImportError(
        f"skylane.integrations.torchrl needs TorchRL ({err}): pip install 'skylane[marl]'"
    ) from err

from skylane.env.parallel import AerialHighwayParallelEnv, ConfigLike

__all__ = ["GROUP", "SkylaneTorchRLEnv", "make_torchrl_env"]

GROUP = "uav"  # TorchRL's default group of agents named uav_<k>


class SkylaneTorchRLEnv(PettingZooWrapper):
    """TorchRL's PettingZooWrapper over skylane's view, with the episode metrics set aside (see the module
    docstring); build it with :func:`make_torchrl_env`."""

    episode_metrics: list[dict[str, Any]]

    def __init__(self, env: AerialHighwayParallelEnv, **kwargs: Any):
        self.episode_metrics = []
        super().__init__(env=env, **kwargs)

    def _step_parallel(self, tensordict: Any) -> tuple[dict, dict, dict, dict, dict]:
        obs, rewards, terms, truncs, infos = super()._step_parallel(tensordict)
        metrics = [info.pop("metrics") for info in infos.values() if "metrics" in info]
        if metrics:  # every agent of the last slot carries the same episode's metrics
            self.episode_metrics.append(metrics[0])
        for agent in self.possible_agents:
            if agent not in obs:  # done in an earlier slot: TorchRL reads every agent's entries
                obs[agent], rewards[agent] = self._done_obs, 0.0
                terms[agent], truncs[agent] = True, False  # only a collision ends a UAV before the others
                infos[agent] = dict(self._done_info)
        return obs, rewards, terms, truncs, infos

    def _init_env(self) -> None:
        # the entries of a UAV that is done (zeros, as TorchRL writes for an agent it masks; no BS)
        view = self._env
        self._done_obs = np.zeros(view.core.obs_dim, dtype=np.float32)
        self._done_info = {"r_tran": 0.0, "r_comm": 0.0, "serving_bs": -1, "handover": False}
        if view.radio_info:
            self._done_info.update(shadow_db=np.zeros(view.core.n_bs), los=np.zeros(view.core.n_bs))
        super()._init_env()


def make_torchrl_env(
    config: ConfigLike = None,
    *,
    seed: int | None = None,
    device: str | torch.device = "cpu",
    radio_info: bool = False,
    **overrides: Any,
) -> SkylaneTorchRLEnv:
    """The TorchRL env of scenario ``config`` (a SkylaneConfig, a dict, a TOML path or None, with
    ``section__field`` overrides, as ``skylane.parallel_env``): the module docstring's settings, the global state
    on, ``seed`` the first reset's (None: the config's seed), ``radio_info`` as the view's."""
    view = AerialHighwayParallelEnv(
        config, flat_actions=True, ignore_done_actions=True, radio_info=radio_info, **overrides
    )
    return SkylaneTorchRLEnv(
        view,
        return_state=True,
        use_mask=True,
        done_on_any=False,
        categorical_actions=True,
        seed=seed,
        device=device,
    )
