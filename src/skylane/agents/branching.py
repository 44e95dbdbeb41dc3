"""The branching building blocks of the DQN family (docs/MODEL.md section 7): the masked greedy sub-action, the
dueling aggregation of Eq. 15, the per-branch gather, the branching TD target of Eq. 16 and the per-branch loss.

Each works on all branches at once, held as one padded tensor [B, D, width] (skylane.agents.dqn.ActionLayout), and is
shared by the learner's two gradient paths (autograd and skylane.agents.dqn_gradient), so each equation is written
once.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "branch_rewards",
    "branch_td_loss",
    "branching_target",
    "dueling_aggregate",
    "gather_branches",
    "masked_argmax",
]


def masked_argmax(q: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Greedy sub-action along the last axis of ``q`` [..., n] among the entries where ``mask`` is True (ties:
    lowest index).

    A masked sub-action never wins, however large its value: it is set to -inf before the argmax.
    """
    return q.masked_fill(~mask, float("-inf")).argmax(dim=-1)


def dueling_aggregate(
    value: torch.Tensor, advantage: torch.Tensor, mask: torch.Tensor, mode: str = "max"
) -> torch.Tensor:
    """Paper Eq. 15 (dueling aggregation of one branch): Q_d(s, a) = V(s) + A_d(s, a) - max_{a'} A_d(s, a').

    ``mode = "mean"`` subtracts the mean advantage instead (the BDQ paper's recommendation). Either baseline
    runs over the *unmasked* sub-actions only, so an invalid BS's advantage never shifts the valid Q-values.
    ``advantage`` and ``mask`` [..., n] (e.g. [B, D, width], all branches at once), ``value`` broadcastable
    to them -> Q [..., n] (masked entries are finite but meaningless).
    """
    if mode == "max":
        baseline = advantage.masked_fill(~mask, float("-inf")).amax(dim=-1, keepdim=True)
    elif mode == "mean":
        weight = mask.to(advantage.dtype)
        baseline = (advantage * weight).sum(dim=-1, keepdim=True) / weight.sum(dim=-1, keepdim=True)
    else:
        raise ValueError(f"dueling mode must be 'max' or 'mean', got {mode!r}")
    return value + advantage - baseline


def gather_branches(q: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Q_d(s, a_d) of each branch d at its sub-action: ``q`` [B, D, width], ``actions`` [B, D] -> [B, D]."""
    return q.gather(-1, actions[..., None]).squeeze(-1)


def branch_rewards(r_tran: torch.Tensor, r_comm: torch.Tensor, split: bool) -> torch.Tensor:
    """The reward each branch learns from: r_tran + r_comm [B] for all (Eq. 16), or, with ``split``
    (branch_rewards = "split"), [B, 2]: the transport branch r_tran, the comm branch r_comm."""
    return torch.stack([r_tran, r_comm], dim=1) if split else r_tran + r_comm


def branching_target(
    rewards: torch.Tensor,
    terminated: torch.Tensor,
    next_q: torch.Tensor,
    gamma: float | tuple[float, ...],
    split: bool = False,
) -> torch.Tensor:
    """Paper Eq. 16 (the branching TD target): y = r + gamma (1 - terminated) (1/D) sum_d Q_d^-(s', a*_d).

    ``next_q`` [B, D] holds Q_d^-(s', a*_d), the greedy next sub-action of each branch evaluated by the
    evaluation net; ``terminated`` [B] is 1 for a collided UAV only: a time-limit truncation still bootstraps.
    With ``split = False``, ``rewards`` [B] is r_tran + r_comm and every branch regresses on the same y
    ([B, 1]). With ``split = True`` (the branch_rewards = "split" ablation), ``rewards`` [B, D] holds each
    branch's own reward and each branch bootstraps from its own next value (the BDQ paper's independent-target
    variant), since a branch that learns only r_tran estimates a transport return that must not mix with the
    comm one. There, ``gamma`` may be one discount per branch (``agent.dqn.branch_gammas``).
    """
    not_done = 1.0 - terminated.to(next_q.dtype)
    if split:
        if isinstance(gamma, tuple):
            gamma = torch.tensor(gamma, dtype=next_q.dtype)
        return rewards + gamma * not_done[:, None] * next_q
    if isinstance(gamma, tuple):
        raise ValueError(f"per-branch discounts {gamma} need split branch rewards")
    return (rewards + gamma * not_done * next_q.mean(dim=1))[:, None]


def branch_td_loss(q_taken: torch.Tensor, target: torch.Tensor, kind: str = "mse") -> torch.Tensor:
    """Per-branch TD loss averaged over branches: (1/D) sum_d mean_b l(y_b - Q_d(s_b, a_{d,b})).

    ``kind`` "mse" (the paper; l(x) = x^2) or "huber" (l = Huber with delta 1). The mean over branches, not
    the sum, keeps the loss scale independent of the number of branches (the BDQ paper).
    """
    target = target.expand_as(q_taken)
    if kind == "mse":
        per_element = F.mse_loss(q_taken, target, reduction="none")
    elif kind == "huber":
        per_element = F.smooth_l1_loss(q_taken, target, reduction="none", beta=1.0)
    else:
        raise ValueError(f"loss must be 'mse' or 'huber', got {kind!r}")
    return per_element.mean(dim=0).mean()
