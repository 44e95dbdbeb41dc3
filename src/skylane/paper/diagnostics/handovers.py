"""Why does a learned agent hand over so often? A look inside the handovers of a trained checkpoint.

For every handover on evaluation episodes it records whether the old BS was still in the UAV's candidate list
B_k when the UAV chose (a *voluntary* handover) or had left it (*forced*), the SIR of the new serving link minus
the old one's (both on the geometry the UAV observed, docs/MODEL.md section 4), and, for the learned agent, how much
the comm branch's Q-value of the chosen candidate exceeds that of staying (Eq. 15 Q-values). The rule-based
baselines run on the same episodes for comparison.

    skylane diagnose handovers CHECKPOINT [--episodes 32] [--seed 7]

A voluntary handover to a *weaker* BS, chosen by a Q-value margin that is small against the spread of the
Q-values, points at a comm branch that is nearly indifferent between staying and switching.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from skylane.agents.evaluation import evaluation_seed
from skylane.baselines import make_policy
from skylane.config import SkylaneConfig
from skylane.env.core import AerialHighwayCore
from skylane.paper import diagnostics


def diagnose(
    policy: Any, config: SkylaneConfig, episodes: int, seed: int, learner: Any = None
) -> dict[str, float]:
    """Handover statistics of ``policy`` over ``episodes`` evaluation episodes (one batch of env copies)."""
    core = AerialHighwayCore(config, episodes, autoreset=False)
    obs, mask = core.reset(evaluation_seed(seed, 0))
    slots = voluntary = forced = 0
    sir_gain, q_margin, q_spread = [], [], []
    while core.flying.any():
        flying, old, cand, sir = core.flying.copy(), core.serving.copy(), core.cand.copy(), core.sir_db.copy()
        actions, autopilot = policy.act(core, obs, mask)
        q = None
        if learner is not None:
            with torch.no_grad():
                flat_obs = torch.from_numpy(obs.reshape(-1, obs.shape[-1]))
                masks = learner.layout.branch_masks(torch.from_numpy(mask.reshape(-1, mask.shape[-1])))
                q = (
                    learner.q_values(learner.online, flat_obs, masks)[:, 1]
                    .numpy()
                    .reshape(*obs.shape[:2], -1)
                )
            # the scale a margin is read against: max - min comm Q over the valid candidates of each flying UAV
            valid = mask[..., -cand.shape[-1] :]
            for e, k in zip(*np.nonzero(flying & (valid.sum(-1) >= 2)), strict=True):
                values = q[e, k, : cand.shape[-1]][valid[e, k]]
                q_spread.append(values.max() - values.min())
        res = core.step(actions, autopilot)
        for e, k in zip(*np.nonzero(flying), strict=True):
            slots += 1
            if not res.handover[e, k]:
                continue
            if old[e, k] >= 0 and old[e, k] in cand[e, k]:
                voluntary += 1
                sir_gain.append(sir[e, k, res.serving[e, k]] - sir[e, k, old[e, k]])
                if q is not None:
                    stay = int(np.flatnonzero(cand[e, k] == old[e, k])[0])
                    q_margin.append(q[e, k, actions[e, k, 1]] - q[e, k, stay])
            else:
                forced += 1
        obs, mask = res.obs, res.mask
    gain = np.array(sir_gain)
    out = {
        "HO per UAV-slot": (voluntary + forced) / max(slots, 1),
        "voluntary share": voluntary / max(voluntary + forced, 1),
        "median SIR gain, dB": float(np.median(gain)) if gain.size else float("nan"),
        "to a weaker BS": float((gain < 0).mean()) if gain.size else float("nan"),
    }
    if q_margin:
        out["median Q margin over staying"] = float(np.median(q_margin))
        out["p90 Q margin over staying"] = float(np.quantile(q_margin, 0.9))
        out["median Q spread over candidates"] = float(np.median(q_spread))
    return out


# the rules at their own speed, and A3 and sticky at the learned agents' speed (v_max)
RULES = ("sdb", "max-sir", "a3", "greedy-wr", "a3@vmax", "sticky@vmax")


def main(argv: list[str] | None = None) -> None:
    parser = diagnostics.parser("handovers", __doc__)
    parser.add_argument("checkpoint", help="a skylane training checkpoint (checkpoint.pt) or policy file")
    parser.add_argument("--episodes", type=int, default=32, help="evaluation episodes (env copies)")
    parser.add_argument("--seed", type=int, default=7, help="evaluation seed")
    args = parser.parse_args(argv)
    agent = diagnostics.load_agent(parser, args.checkpoint)
    rows = {"agent": diagnose(agent, agent.config, args.episodes, args.seed, learner=agent.learner)}
    for name in RULES:
        rows[name] = diagnose(
            make_policy(name, agent.config, seed=args.seed), agent.config, args.episodes, args.seed
        )
    keys = list(rows["agent"])
    print("| policy | " + " | ".join(keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    for name, row in rows.items():
        print(f"| {name} | " + " | ".join(f"{row[k]:.3g}" if k in row else "" for k in keys) + " |")
