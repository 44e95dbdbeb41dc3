"""Evaluation of a policy on episodes never used in training (docs/MODEL.md sections 8-9), one path for every
policy.

A *policy* is any object with ``act(core, obs, mask) -> (actions, autopilot)``, actions int64 [E, U, 2] and
autopilot bool [E, U] or None: the greedy learned agents (:func:`load_policy`, e.g. skylane.agents.dqn.GreedyPolicy) and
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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import torch

from skylane.agents.algorithm import Policy, algorithm_module
from skylane.agents.checkpoint import (
    CheckpointError,
    fingerprint,
    load_checkpoint,
    save_weights,
)
from skylane.config import SkylaneConfig, flat_table, from_dict, with_overrides

__all__ = [
    "EVAL_BATCH",
    "EvalResult",
    "Policy",
    "evaluate",
    "evaluation_seed",
    "load_policy",
    "policy_scenario",
    "save_policy",
]

EVAL_BATCH = 32  # env copies per evaluation chunk
_EVAL_STREAM = 0xE7A1_5EED  # SeedSequence entropy word of evaluation seeds
# the bounds of skylane.oracle on the trajectories the policy flew (see _Trajectories)
# (comm_upper, comm_lower, comm_gap: skylane.oracle.comm_bracket's, only where a BS can overflow)
BOUND_KEYS = (
    "comm_oracle",
    "comm_optimality",
    "min_ho_rate",
    "oracle_exact",
    "comm_upper",
    "comm_lower",
    "comm_gap",
)
SUMMARY_KEYS = (
    "transport_return", "comm_return", "total_return", "handovers", "ho_rate", "ping_pongs", "link_failures",
    "outage", "collisions", "collision_rate", "mean_speed", "mean_rate_mbps", "mean_sir_db", "length",
    *BOUND_KEYS,
)  # fmt: skip


def evaluation_seed(seed: int, chunk: int) -> int:
    """The core's reset seed of evaluation chunk ``chunk`` of evaluation seed ``seed`` (>= 2**63, see
    above)."""
    word = np.random.SeedSequence([_EVAL_STREAM, int(seed), int(chunk)]).generate_state(1, np.uint64)[0]
    return int(word) | (1 << 63)


def save_policy(policy: Any, path: str | Path) -> Path:
    """Write a learned greedy policy alone (DQN: the online network's weights, the config and architecture; no
    optimiser, target net or replay: about 0.9 MB at the paper's sizes) as a safetensors file
    (skylane.agents.checkpoint.save_weights: no pickle, the same policy gives the same bytes), atomically.

    :func:`load_policy` reads it like a training checkpoint, so a finished sweep cell can be re-evaluated without
    retraining; name it ``*.safetensors``.
    """
    arch = policy.architecture
    state = {
        "architecture": arch,
        "architecture_fingerprint": fingerprint(arch),
        "config": policy.config.to_dict(),
        **policy.state_dict(),
    }
    return save_weights(state, path)


def _non_finite(state: Any, path: str = "") -> list[str]:
    """The tensors of ``state`` (nested containers) that hold a NaN or an infinity, each with its count."""
    if isinstance(state, torch.Tensor):
        if state.is_floating_point() or state.is_complex():
            bad = int((~torch.isfinite(state)).sum())
            return [f"{path} ({bad} of {state.numel()} values)"] if bad else []
        return []
    if isinstance(state, dict):
        return [name for k, v in state.items() for name in _non_finite(v, f"{path}/{k}" if path else str(k))]
    return []


def load_policy(checkpoint_path: str | Path, device: str | torch.device = "cpu") -> Any:
    """The greedy policy of a training checkpoint or a :func:`save_policy` file (``policy.config`` is the config
    it was trained under), built by the module of its algorithm (skylane.agents.algorithm). A policy whose weights
    hold a NaN or an infinity (a diverged run, a damaged file) raises CheckpointError: it would act on garbage."""
    state = load_checkpoint(checkpoint_path, map_location=device)
    config = from_dict(SkylaneConfig, state["config"])
    recorded = state["architecture"].get("algo", config.agent.algo)
    if recorded != config.agent.algo:  # the network is built from the config: the two must name one learner
        raise CheckpointError(
            f"{checkpoint_path}: its architecture records algorithm {recorded!r}, its config {config.agent.algo!r}: "
            "an edited or damaged file"
        )
    try:
        policy = algorithm_module(config.agent.algo).load_policy(state, config, device)
    except RuntimeError as err:
        raise CheckpointError(
            f"{checkpoint_path}: weights do not fit the recorded architecture {state['architecture']}: {err}"
        ) from err
    bad = _non_finite(policy.state_dict())
    if bad:
        raise CheckpointError(f"{checkpoint_path}: non-finite weights in {', '.join(bad)}: refused")
    return policy


# what a policy observes (its input and the meaning of its comm actions): a checkpoint's own values are kept
OBSERVED = ("observation.", "association.candidate_order", "association.n_rf")


def _observed(key: str) -> bool:
    return any(key == o or (o.endswith(".") and key.startswith(o)) for o in OBSERVED)


def policy_scenario(
    policy_config: SkylaneConfig,
    scenario: SkylaneConfig,
    given: Mapping[str, Any] = MappingProxyType({}),
    override_observation: bool = False,
) -> SkylaneConfig:
    """The scenario a policy trained under ``policy_config`` is evaluated in: ``scenario`` with what the policy
    observes (``OBSERVED``: the observation table, the candidate order, n_rf) taken from ``policy_config``, so that
    a scenario file's defaults never replace them. ``given``: the dotted keys the user set (a file, an option); one
    of them that changes what the policy observes raises ValueError naming it, unless ``override_observation``
    (then ``scenario`` is taken as it is)."""
    if override_observation:
        return scenario
    mine, theirs = flat_table(policy_config.to_dict()), flat_table(scenario.to_dict())
    changed = {k: (mine[k], theirs.get(k)) for k in mine if _observed(k) and theirs.get(k) != mine[k]}
    asked = sorted(k for k in changed if k in given)
    if asked:
        diffs = "; ".join(f"{k} = {changed[k][1]!r} (the policy's: {changed[k][0]!r})" for k in asked)
        raise ValueError(
            f"the scenario changes what the policy observes: {diffs}; the policy was trained with its own values "
            "(give --override-observation to evaluate it under these anyway)"
        )
    return with_overrides(scenario, {k: mine[k] for k in changed}) if changed else scenario


@dataclass(frozen=True)
class EvalResult:
    """``rows``: one dict per evaluation episode (docs/MODEL.md section 8 metrics, ``episode``, ``seed``);
    ``summary``: the mean of each metric over the episodes, and ``episodes``."""

    rows: list[dict[str, Any]]
    summary: dict[str, Any] = field(default_factory=dict)

    def to_frame(self) -> Any:
        """The episodes as a pandas DataFrame, one row per evaluation episode (index ``episode``, a column per
        metric of ``rows``): ``result.to_frame().describe()``, ``.to_markdown()``, ``.to_csv()``. Needs pandas
        (an optional dependency: ``pip install pandas``)."""
        try:
            import pandas as pd
        except ImportError as err:
            raise ImportError("EvalResult.to_frame needs pandas: pip install pandas") from err
        return pd.DataFrame.from_records(self.rows, index="episode")


class _Trajectories:
    """What each UAV observed slot by slot during one evaluation chunk: the input of skylane.oracle.

    Only each env copy's first episode counts (the core auto-resets the others), so a copy's slots after its
    episode ended are recorded as not flying.
    """

    def __init__(self, core: Any, slots: int) -> None:
        E, U = core.n_envs, core.n_uavs
        self.slots = 0
        self.cand = np.empty((slots, E, U, core.n_rf), dtype=np.int64)
        self.sir_db = np.empty((slots, E, U, core.n_rf))
        self.flying = np.empty((slots, E, U), dtype=bool)
        self._rows = (np.arange(E * U) * core.n_bs).reshape(E, U, 1)  # flat index of link (e, k, BS 0)

    def record(self, core: Any, counted: np.ndarray) -> None:
        """The candidate lists, their SIR and who is flying, as the core shows them before its step."""
        t = self.slots
        self.cand[t] = core.cand
        self.sir_db[t] = core.sir_db.reshape(-1)[
            self._rows + np.maximum(core.cand, 0)
        ]  # padding: read, unused
        np.logical_and(core.flying, counted[:, None], out=self.flying[t])
        self.slots += 1

    def bounds(self, config: SkylaneConfig) -> list[dict[str, Any]]:
        """Per env copy: the oracle's comm return (per-UAV mean, as ``comm_return``) and the fewest handovers per
        UAV per slot (as ``ho_rate``); exact where no BS can overflow. Where one can (n_uavs > quota), also the
        bracket of the optimum under the quota (skylane.oracle.comm_bracket; per-UAV means, the gap relative to
        the upper bound)."""
        from skylane.oracle import best_comm_return, comm_bracket, fewest_handovers

        T = self.slots
        cand, flying = self.cand[:T], self.flying[:T]
        best, _ = best_comm_return(cand, self.sir_db[:T], flying, config.reward.sir_ref_db, config.reward.w3)
        fewest = fewest_handovers(cand, flying)
        # exact where no BS can overflow (else an upper bound), and without exit hysteresis: with it a UAV's
        # candidate set depends on its own serving history, which the oracle does not control (neither exact nor
        # a bound)
        exact = config.uavs.n_uavs <= config.association.quota and config.association.exit_hysteresis_db == 0
        oracle = best.mean(axis=1).tolist()
        min_rate = (fewest.sum(axis=1) / np.maximum(flying.sum(axis=(0, 2)), 1)).tolist()
        rows = [
            {"comm_oracle": c, "min_ho_rate": m, "oracle_exact": exact}
            for c, m in zip(oracle, min_rate, strict=True)
        ]
        if config.uavs.n_uavs > config.association.quota:
            q, reward = config.association.quota, config.reward
            bracket = comm_bracket(cand, self.sir_db[:T], flying, q, reward.sir_ref_db, reward.w3)
            n = cand.shape[2]
            for row, lo, up, gap in zip(rows, bracket.lower, bracket.upper, bracket.gap, strict=True):
                row.update(comm_upper=float(up) / n, comm_lower=float(lo) / n, comm_gap=float(gap))
        return rows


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
    bounds: bool = True,
) -> EvalResult:
    """Run ``policy`` for ``episodes`` evaluation episodes of scenario ``config`` from evaluation seed ``seed``.

    With ``bounds`` each row also carries skylane.oracle's bounds on the trajectories the policy flew:
    ``comm_oracle`` (the best comm return of any association on them), ``comm_optimality`` = comm_return /
    comm_oracle, ``min_ho_rate`` (the fewest handovers per UAV per slot that keep every UAV served whenever it has a
    candidate) and ``oracle_exact`` (False where a BS can overflow; False under association.exit_hysteresis_db > 0,
    where it is neither exact nor a bound). Where a BS can overflow (n_uavs > quota) the quota-free optimum is no
    bound (a forced outage frees the next attachment of its handover), so rows also carry the bracket of the
    optimum under the quota (skylane.oracle.comm_bracket): ``comm_upper`` and ``comm_lower`` (per-UAV means),
    ``comm_gap`` = (upper - lower) / upper, and ``comm_optimality`` is then comm_return / comm_upper.
    """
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
            trajectories = _Trajectories(core, config.episode.duration) if bounds else None
            obs, mask = core.reset(evaluation_seed(seed, chunk))
            if hasattr(
                policy, "reseed"
            ):  # a random rule: episode i's actions whatever the number of episodes
                policy.reseed(evaluation_seed(seed, chunk), n_envs)
            counted = np.ones(n_envs, dtype=bool)  # the env copy is still in its first episode
            while counted.any():
                if trajectories is not None:
                    trajectories.record(core, counted)
                actions, autopilot = policy.act(core, obs, mask)
                res = core.step(actions, autopilot)
                # an env copy that finished is auto-reset by the core: only its first episode counts
                for e, metrics in zip(np.flatnonzero(res.episode_done), res.episodes, strict=True):
                    if finished[e] is None:
                        finished[e] = metrics
                        counted[e] = False
                obs, mask = res.obs, res.mask
            oracle = trajectories.bounds(config) if trajectories is not None else [{}] * n_envs
            for e, (metrics, bound) in enumerate(zip(finished, oracle, strict=True)):
                assert metrics is not None
                row = {"episode": chunk * EVAL_BATCH + e, "seed": seed, **metrics, **bound}
                row["total_return"] = row["transport_return"] + row["comm_return"]
                if bound:  # against the bracket's upper bound where a BS can overflow
                    best = bound.get("comm_upper", bound["comm_oracle"])
                    row["comm_optimality"] = row["comm_return"] / best if best > 0 else float("nan")
                rows.append(row)
    return EvalResult(rows, summarise(rows))


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean over episodes of each docs/MODEL.md section 8 metric (NaN-aware: mean_sir_db is NaN for a
    never-connected episode), plus ``episodes``."""
    summary: dict[str, Any] = {}
    for key in SUMMARY_KEYS:
        if key == "oracle_exact":  # a flag, not a metric: exact only if exact in every episode
            if any(key in row for row in rows):
                summary[key] = all(bool(row.get(key)) for row in rows)
            continue
        values = np.array([row[key] for row in rows if key in row], dtype=np.float64)
        if len(values):
            finite = values[~np.isnan(values)]
            summary[key] = float(finite.mean()) if len(finite) else float("nan")
    summary["episodes"] = len(rows)
    return summary
