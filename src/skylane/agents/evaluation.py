"""Evaluation of a policy on episodes never used in training (SPEC.md sections 8-9), one path for every
policy.

A *policy* is any object with ``act(core, obs, mask) -> (actions, autopilot)``, actions int64 [E, U, 2] and
autopilot bool [E, U] or None: the greedy learned agents (:class:`GreedyPolicy`, from :func:`load_policy`) and
skylane.baselines' rules alike.

Seed scheme: evaluation episodes are run in chunks of ``EVAL_BATCH`` env copies; chunk c of evaluation seed S
resets the core with ``evaluation_seed(S, c)``, a 64-bit integer derived from (S, c) by NumPy's SeedSequence
with its top bit set. Training resets the core with ``config.seed`` (< 2**63), so no training env stream is
ever an evaluation stream, whatever S. Episode i of seed S is the same episode whatever the number of episodes
asked for (env copy e's stream is ``SeedSequence(evaluation_seed(S, i // B)).spawn(...)[i % B]``, B =
EVAL_BATCH), and every policy evaluated with seed S meets the same episodes (common random numbers).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from skylane.agents.checkpoint import CheckpointError, load_checkpoint
from skylane.agents.learner import Learner
from skylane.config import SkylaneConfig, from_dict

__all__ = ["EVAL_BATCH", "EvalResult", "GreedyPolicy", "Policy", "evaluate", "evaluation_seed", "load_policy"]

EVAL_BATCH = 32  # env copies per evaluation chunk
_EVAL_STREAM = 0xE7A1_5EED  # SeedSequence entropy word of evaluation seeds
SUMMARY_KEYS = (
    "transport_return", "comm_return", "total_return", "handovers", "ho_rate", "ping_pongs", "link_failures",
    "outage", "collisions", "collision_rate", "mean_speed", "mean_rate_mbps", "mean_sir_db", "length",
)  # fmt: skip


class Policy(Protocol):
    def act(self, core: Any, obs: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]: ...


def evaluation_seed(seed: int, chunk: int) -> int:
    """The core's reset seed of evaluation chunk ``chunk`` of evaluation seed ``seed`` (>= 2**63, see
    above)."""
    word = np.random.SeedSequence([_EVAL_STREAM, int(seed), int(chunk)]).generate_state(1, np.uint64)[0]
    return int(word) | (1 << 63)


class GreedyPolicy:
    """A learned agent acting greedily (no exploration): the masked argmax of each branch of the online
    net."""

    def __init__(self, learner: Learner, config: SkylaneConfig):
        self.learner = learner
        self.config = config
        self.obs_dim = learner.online.obs_dim
        self.action_dims = learner.layout.action_dims

    def act(self, core: Any, obs: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, None]:
        n_envs, n_uavs = obs.shape[:2]
        if obs.shape[2] != self.obs_dim or tuple(core.action_dims) != self.action_dims:
            raise ValueError(
                f"this agent was trained with obs_dim {self.obs_dim} and action dims {self.action_dims}; "
                f"the scenario has {obs.shape[2]} and {tuple(core.action_dims)} "
                "(n_rf and the observation settings must match)"
            )
        device = self.learner.device
        obs_t = torch.from_numpy(obs.reshape(n_envs * n_uavs, -1)).to(device)
        masks = self.learner.layout.branch_masks(
            torch.from_numpy(mask.reshape(n_envs * n_uavs, -1)).to(device)
        )
        branch_actions = self.learner.greedy(obs_t, masks)
        return self.learner.layout.to_env(branch_actions).cpu().numpy().reshape(n_envs, n_uavs, 2), None


def load_policy(checkpoint_path: str | Path, device: str | torch.device = "cpu") -> GreedyPolicy:
    """The greedy policy of a training checkpoint (``policy.config`` is the config it was trained under)."""
    state = load_checkpoint(checkpoint_path, map_location=device)
    config = from_dict(SkylaneConfig, state["config"])
    arch = state["architecture"]
    learner = Learner(config.agent, arch["obs_dim"], tuple(arch["action_dims"]), device)
    try:
        learner.online.load_state_dict(state["learner"]["online"])
    except RuntimeError as err:
        raise CheckpointError(
            f"{checkpoint_path}: weights do not fit the recorded architecture {arch}: {err}"
        ) from err
    learner.online.eval()
    return GreedyPolicy(learner, config)


@dataclass(frozen=True)
class EvalResult:
    """``rows``: one dict per evaluation episode (SPEC.md section 8 metrics, ``episode``, ``seed``);
    ``summary``: the mean of each metric over the episodes, and ``episodes``."""

    rows: list[dict[str, Any]]
    summary: dict[str, Any] = field(default_factory=dict)


def _default_core(config: SkylaneConfig, n_envs: int) -> Any:
    from skylane.env.core import AerialHighwayCore

    return AerialHighwayCore(config, n_envs)


def evaluate(
    config: SkylaneConfig,
    policy: Policy,
    episodes: int,
    seed: int,
    *,
    core_factory: Callable[[SkylaneConfig, int], Any] | None = None,
) -> EvalResult:
    """Run ``policy`` for ``episodes`` evaluation episodes of scenario ``config`` from evaluation seed
    ``seed``."""
    if episodes < 1:
        raise ValueError(f"episodes = {episodes} is invalid: allowed >= 1")
    make_core = core_factory or _default_core
    cores: dict[int, Any] = {}
    rows: list[dict[str, Any]] = []
    with torch.no_grad():
        for chunk in range(math.ceil(episodes / EVAL_BATCH)):
            n_envs = min(EVAL_BATCH, episodes - chunk * EVAL_BATCH)
            core = cores.setdefault(n_envs, make_core(config, n_envs))
            finished: list[dict[str, Any] | None] = [None] * n_envs
            obs, mask = core.reset(evaluation_seed(seed, chunk))
            while any(f is None for f in finished):
                actions, autopilot = policy.act(core, obs, mask)
                res = core.step(actions, autopilot)
                # an env copy that finished is auto-reset by the core: only its first episode counts
                for e, metrics in zip(np.flatnonzero(res.episode_done), res.episodes, strict=True):
                    if finished[e] is None:
                        finished[e] = metrics
                obs, mask = res.obs, res.mask
            for e, metrics in enumerate(finished):
                assert metrics is not None
                row = {"episode": chunk * EVAL_BATCH + e, "seed": seed, **metrics}
                row["total_return"] = row["transport_return"] + row["comm_return"]
                rows.append(row)
    return EvalResult(rows, summarise(rows))


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean over episodes of each SPEC.md section 8 metric (NaN-aware: mean_sir_db is NaN for a
    never-connected episode), plus ``episodes``."""
    summary: dict[str, Any] = {}
    for key in SUMMARY_KEYS:
        values = np.array([row[key] for row in rows if key in row], dtype=np.float64)
        if len(values):
            finite = values[~np.isnan(values)]
            summary[key] = float(finite.mean()) if len(finite) else float("nan")
    summary["episodes"] = len(rows)
    return summary
