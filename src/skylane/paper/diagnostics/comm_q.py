"""How precise is a myopic comm branch? Its Q-values against the rewards they estimate, and against the margins that
decide.

With ``agent.dqn.branch_gammas = [g, 0]`` the comm branch learns the present slot's reward alone, so its Q-value of
candidate i should be that reward: w3 R~(SIR_i) (1 - min(1, H_i / t)) under the cumulative handover cost (Eq. 14),
with H_i counting the handover that choosing i makes (the myopic rule's score, skylane.baselines.MyopicPolicy). On
evaluation episodes flown by the trained policy this prints, over the UAV-slots with at least two candidates, the
error of Q (and of Q_i - Q_stay, what a handover decision reads) against that reward, the true margin between the
best and the second-best candidate, and how often the branch's best candidate is not the reward's. Q-values are read
in Eq. 14's units (divided by ``reward.comm_scale``).

    skylane diagnose comm-q POLICY_OR_CHECKPOINT [--episodes 32] [--seed 7]
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from skylane.agents.evaluation import evaluation_seed
from skylane.baselines import myopic_score
from skylane.config import SkylaneConfig
from skylane.env.core import AerialHighwayCore
from skylane.paper import diagnostics


def present_reward(state: Any, config: SkylaneConfig) -> np.ndarray:
    """[E, U, K] Eq. 14's reward of choosing each candidate now (the myopic rule's score; padding: NaN)."""
    return config.reward.w3 * myopic_score(state, config.reward.sir_ref_db)


def diagnose(agent: Any, episodes: int, seed: int) -> dict[str, float]:
    """The comm branch's Q-values of ``agent`` (a loaded policy) against Eq. 14's present-slot reward over
    ``episodes`` evaluation episodes (one batch of env copies, evaluation seed ``seed``); ValueError where the branch
    is not myopic."""
    config, learner = agent.config, agent.learner
    if config.reward.handover_cost != "cumulative" or tuple(config.agent.dqn.branch_gammas)[1:] != (0.0,):
        raise ValueError(
            "the policy's comm branch is not myopic under Eq. 14 (it needs agent.dqn.branch_gammas = [g, 0] and "
            f"reward.handover_cost = 'cumulative'; it has {list(config.agent.dqn.branch_gammas)} and "
            f"{config.reward.handover_cost!r})"
        )
    core = AerialHighwayCore(config, episodes, autoreset=False)
    obs, mask = core.reset(evaluation_seed(seed, 0))
    K = config.association.n_rf
    error, step_error, margin, wrong = [], [], [], []
    while core.flying.any():
        state = core.state
        with torch.no_grad():
            flat = torch.from_numpy(obs.reshape(-1, obs.shape[-1]))
            masks = learner.layout.branch_masks(torch.from_numpy(mask.reshape(-1, mask.shape[-1])))
            q = learner.q_values(learner.online, flat, masks)[:, 1].numpy()
        q = q.reshape(*obs.shape[:2], -1)[..., :K] / config.reward.comm_scale  # in Eq. 14's units
        r = present_reward(state, config)
        valid = state.cand >= 0
        for e, k in zip(*np.nonzero(core.flying & (valid.sum(-1) >= 2)), strict=True):
            v = valid[e, k]
            error.extend(np.abs(q[e, k][v] - r[e, k][v]))
            stay = np.flatnonzero(v & (state.cand[e, k] == state.serving[e, k]))
            if len(stay):
                j = stay[0]
                step_error.extend(np.abs((q[e, k] - q[e, k, j]) - (r[e, k] - r[e, k, j]))[v])
            top = np.sort(r[e, k][v])[::-1]
            margin.append(top[0] - top[1])
            wrong.append(np.argmax(q[e, k][v]) != np.argmax(r[e, k][v]))
        res = core.step(*agent.act(core, obs, mask))
        obs, mask = res.obs, res.mask
    return {
        "|Q - r| median": float(np.median(error)),
        "|Q - r| p90": float(np.quantile(error, 0.9)),
        "|dQ - dr| vs staying, median": float(np.median(step_error)),
        "|dQ - dr| vs staying, p90": float(np.quantile(step_error, 0.9)),
        "true margin best - 2nd, median": float(np.median(margin)),
        "wrong best candidate": float(np.mean(wrong)),
        "UAV-slots": float(len(wrong)),
    }


def main(argv: list[str] | None = None) -> None:
    parser = diagnostics.parser("comm-q", __doc__)
    parser.add_argument(
        "policy",
        help="a skylane policy file (policy.safetensors, or an older policy.pt) or training checkpoint.pt",
    )
    parser.add_argument("--episodes", type=int, default=32, help="evaluation episodes (env copies)")
    parser.add_argument("--seed", type=int, default=7, help="evaluation seed")
    args = parser.parse_args(argv)
    try:
        rows = diagnose(diagnostics.load_agent(parser, args.policy), args.episodes, args.seed)
    except ValueError as err:
        parser.error(str(err))
    for name, value in rows.items():
        print(f"{name}: {value:.4g}")
