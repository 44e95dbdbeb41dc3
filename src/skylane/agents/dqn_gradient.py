"""The DQN family's TD-loss gradient written out by hand: the same numbers as autograd, bit for bit, in fewer
operations (docs/MODEL.md section 7; the paper's Eqs. 15-16).

At the paper's sizes (batch 32, a 2 x 256 trunk) an update is short enough that autograd's bookkeeping (a graph
node, saved tensors and a gradient buffer per operation, an accumulation into each parameter's ``.grad``) costs about
as much as the arithmetic. The gradient of the per-branch TD loss through the dueling heads is sparse and known in
closed form, and the dense layers' backward is two GEMMs each, so :func:`td_loss_and_gradient` computes the loss with
the very functions :class:`skylane.agents.dqn.Learner` uses (the forward is shared, not re-implemented) and writes the
gradient straight into the learner's flat gradient buffer.

"Bit for bit" is kept by replaying autograd's own arithmetic: each backward formula below is the one PyTorch's
derivative of that operation evaluates, in the same order (``tests/test_agents_gradient.py`` holds the two paths
equal, losses, parameters, optimiser state and target nets, over 60 updates of every learner and head option). Where a gradient
entry is a sum of one non-zero term and zeros, the order of the zeros cannot matter, which is what lets the sparse
head gradient be assembled directly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba as nb
import numpy as np
import torch

from skylane.agents.branching import (
    branch_rewards,
    branch_td_loss,
    branching_target,
    dueling_aggregate,
    gather_branches,
    masked_argmax,
)
from skylane.agents.networks import BranchingDuelingNet

if TYPE_CHECKING:
    from skylane.agents.dqn import Learner
    from skylane.agents.replay import Batch

__all__ = ["branch_mask_rows", "greedy_rows", "td_loss_and_gradient"]


def _dense_backward(
    net: BranchingDuelingNet, inputs: list[torch.Tensor], output_weight: torch.Tensor, d_out: torch.Tensor
) -> None:
    """Backpropagate d loss / d output [B, n_out] through the dense layers into their ``.grad`` (views of the
    learner's flat buffer, overwritten). ``inputs``: each layer's input, the output layer's last. addmm's backward
    (dX = dY W^T, dW = X^T dY, db = sum_b dY), ReLU's (zero where its output is zero), the block mask's (dW * mask);
    the first layer's dX is never needed."""
    grad = d_out
    out_weight, out_bias = net.layer_params[-1]
    torch.mul(inputs[-1].t().mm(grad), net.block_mask, out=out_weight.grad)
    torch.sum(grad, 0, out=out_bias.grad)
    weight = output_weight
    for i in range(len(net.layer_params) - 2, -1, -1):
        layer_weight, layer_bias = net.layer_params[i]
        grad = torch.ops.aten.threshold_backward(grad.mm(weight.t()), inputs[i + 1], 0)
        torch.mm(inputs[i].t(), grad, out=layer_weight.grad)
        torch.sum(grad, 0, out=layer_bias.grad)
        weight = layer_weight


def _loss_gradient(
    q_taken: torch.Tensor, target: torch.Tensor, kind: str, batch_size: int | None = None
) -> torch.Tensor:
    """d loss / d Q_d(s_b, a_{d,b}) [B, D] of ``branch_td_loss`` (mean over branches of the batch mean): the two
    means' backward (1/D, then /B) and MSE's 2 (q - y) g or Huber's (delta 1) clamp(q - y, -1, 1) g. ``batch_size``:
    B, where the rows are several batches' (a population's stacked heads; default: all rows are one batch)."""
    rows, d = q_taken.shape
    scale = torch.full((d,), 1.0, dtype=q_taken.dtype, device=q_taken.device) / d
    scale = scale.expand(rows, d) / (rows if batch_size is None else batch_size)
    error = q_taken - target.expand_as(q_taken)
    if kind == "mse":
        return error * 2.0 * scale
    return error.clamp(-1.0, 1.0) * scale


def _head_gradient(
    net: BranchingDuelingNet,
    advantage: torch.Tensor,
    masks: torch.Tensor,
    actions: torch.Tensor,
    g: torch.Tensor,
    mode: str,
) -> torch.Tensor:
    """d loss / d output [B, n_out] through Eq. 15 and the per-branch gather, given ``g`` = d loss / d Q_d(s, a_d)
    [B, D]: V(s) receives the sum of its branches' g, A_d(s, a_d) receives g_d, and the dueling baseline passes -g_d
    to the maximising sub-actions (split evenly among ties, as amax's derivative does) or, for the mean, -g_d / n_d
    to every valid one."""
    if mode == "max":
        masked = advantage.masked_fill(~masks, float("-inf"))
        is_max = masked == masked.amax(dim=-1, keepdim=True)
        d_adv = (-g[..., None] / is_max.sum(dim=-1, keepdim=True)) * is_max
    else:
        weight = masks.to(advantage.dtype)
        d_adv = (-g[..., None] / weight.sum(dim=-1, keepdim=True)) * weight
    d_adv.scatter_add_(-1, actions[..., None], g[..., None])
    d_value = g if net.n_values > 1 else g.sum(dim=1, keepdim=True)
    # each output column is one (branch, sub-action) entry of the padded advantages: read it back from there
    return torch.cat([d_value, d_adv.reshape(g.shape[0], -1)[:, net.advantage_column]], dim=1)


@nb.njit(cache=True)
def _branch_mask(mask: np.ndarray, b: int, n_tran: int, n_comm: int, joint: bool, out: np.ndarray) -> None:
    """Row ``b`` of ``ActionLayout.branch_masks`` into ``out`` [D, width]: a part with no valid sub-action counts as
    all-valid; DDQN's joint index a_tran * n_comm + a_comm is valid when both parts are."""
    any_tran = False
    any_comm = False
    for a in range(n_tran):
        any_tran |= mask[b, a]
    for a in range(n_comm):
        any_comm |= mask[b, n_tran + a]
    out[:] = False
    for t in range(n_tran):
        tran = mask[b, t] or not any_tran
        if not joint:
            out[0, t] = tran
        for c in range(n_comm):
            comm = mask[b, n_tran + c] or not any_comm
            if joint:
                out[0, t * n_comm + c] = tran and comm
            else:
                out[1, c] = comm


@nb.njit(cache=True)
def _max_baseline(out: np.ndarray, b: int, d: int, index: np.ndarray, valid: np.ndarray) -> np.float32:
    """Eq. 15's max baseline of row ``b``, branch ``d``: the largest valid advantage."""
    base = np.float32(-np.inf)
    for w in range(index.shape[1]):
        if valid[d, w] and out[b, index[d, w]] > base:
            base = out[b, index[d, w]]
    return base


@nb.njit(cache=True)
def _q(
    out: np.ndarray, b: int, d: int, w: int, n_values: int, index: np.ndarray, base: np.float32
) -> np.float32:
    """Eq. 15, Q_d(s, w) = (V + A_d(w)) - baseline, in torch's order."""
    return (out[b, d if n_values > 1 else 0] + out[b, index[d, w]]) - base


@nb.njit(cache=True)
def _greedy(out: np.ndarray, b: int, d: int, n_values: int, index: np.ndarray, valid: np.ndarray) -> int:
    """The greedy sub-action of row ``b``, branch ``d``: the lowest index of the largest Q among the valid ones."""
    base = _max_baseline(out, b, d, index, valid)
    best = -1
    best_q = np.float32(-np.inf)
    for w in range(index.shape[1]):
        if valid[d, w]:
            q = _q(out, b, d, w, n_values, index, base)
            if best < 0 or q > best_q:
                best, best_q = w, q
    return best


@nb.njit(cache=True)
def branch_mask_rows(mask: np.ndarray, n_tran: int, n_comm: int, joint: bool, out: np.ndarray) -> None:
    """``ActionLayout.branch_masks`` of every row of the env ``mask`` [N, n_tran + n_comm] into ``out`` [N, D, width]
    (:func:`_branch_mask` row by row), in one compiled call (acting)."""
    for b in range(mask.shape[0]):
        _branch_mask(mask, b, n_tran, n_comm, joint, out[b])


@nb.njit(cache=True)
def greedy_rows(
    out: np.ndarray, masks: np.ndarray, n_values: int, index: np.ndarray, actions: np.ndarray
) -> None:
    """The greedy sub-actions [N, D] of the output columns ``out`` [N, n_out] under branch ``masks`` [N, D, width]
    (max baseline) into ``actions``: :func:`_greedy` of every row and branch, the Q-values of Eq. 15 in torch's
    order, ties to the lowest index (acting, skylane.agents.dqn.Learner.greedy_numpy)."""
    for b in range(out.shape[0]):
        for d in range(index.shape[0]):
            actions[b, d] = _greedy(out, b, d, n_values, index, masks[b])


@nb.njit(cache=True)
def _head_max(
    out: np.ndarray,
    next_out: np.ndarray,
    eval_out: np.ndarray,
    mask: np.ndarray,
    next_mask: np.ndarray,
    actions: np.ndarray,
    r_tran: np.ndarray,
    r_comm: np.ndarray,
    terminated: np.ndarray,
    gammas: np.ndarray,
    n_tran: int,
    n_comm: int,
    joint: bool,
    n_values: int,
    index: np.ndarray,
    split: bool,
    huber: bool,
    d_out: np.ndarray,
    q_taken: np.ndarray,
    target: np.ndarray,
) -> None:
    """The CPU kernel of the max-dueling head, forward and backward, row by row: Eq. 15 on the online net's s and s'
    outputs and the evaluation net's s' (``eval_out``; BDQN passes ``next_out``), Eq. 16's target, the loss gradient
    and d loss / d output (as :func:`_loss_gradient` and :func:`_head_gradient`), in float32 with torch's operation
    order, so that every number is the torch path's. ``actions``: the branch sub-actions [B, D]
    (``ActionLayout.to_branches``); ``gammas``: each branch's discount [D] (equal unless ``agent.dqn.branch_gammas``
    sets them). Writes ``d_out`` [B, n_out], ``q_taken`` and ``target`` [B, D] (for the loss
    value)."""
    n = out.shape[0]
    n_branches, width = index.shape
    valid = np.zeros((n_branches, width), np.bool_)
    scale = (np.float32(1.0) / np.float32(n_branches)) / np.float32(n)
    g = np.zeros(n_branches, np.float32)
    d_out[:] = 0.0
    for b in range(n):
        not_done = np.float32(1.0) - np.float32(terminated[b])
        _branch_mask(next_mask, b, n_tran, n_comm, joint, valid)
        next_sum = np.float32(0.0)
        for d in range(n_branches):
            a_next = _greedy(next_out, b, d, n_values, index, valid)
            next_q = _q(eval_out, b, d, a_next, n_values, index, _max_baseline(eval_out, b, d, index, valid))
            if split:
                reward = r_tran[b] if d == 0 else r_comm[b]
                target[b, d] = reward + (gammas[d] * not_done) * next_q
            next_sum += next_q
        if not split:
            y = (r_tran[b] + r_comm[b]) + (gammas[0] * not_done) * (next_sum / np.float32(n_branches))
            target[b, :] = y
        _branch_mask(mask, b, n_tran, n_comm, joint, valid)
        for d in range(n_branches):
            base = _max_baseline(out, b, d, index, valid)
            a = actions[b, d]
            q_taken[b, d] = _q(out, b, d, a, n_values, index, base)
            error = q_taken[b, d] - target[b, d]
            if huber:
                g[d] = min(max(error, np.float32(-1.0)), np.float32(1.0)) * scale
            else:
                g[d] = (error * np.float32(2.0)) * scale
            # the baseline's share: -g split evenly over the maximising valid sub-actions (amax's derivative)
            count = 0
            for w in range(width):
                if valid[d, w] and out[b, index[d, w]] == base:
                    count += 1
            share = -g[d] / np.float32(count)
            for w in range(width):
                if valid[d, w] and out[b, index[d, w]] == base:
                    d_out[b, index[d, w]] = share
            d_out[b, index[d, a]] = d_out[b, index[d, a]] + g[d]
            if n_values > 1:
                d_out[b, d] = g[d]
        if n_values == 1:
            total = g[0]
            for d in range(1, n_branches):
                total += g[d]
            d_out[b, 0] = total


Heads = tuple[
    torch.Tensor, torch.Tensor, torch.Tensor
]  # d loss / d output [B, n_out], Q_d(s, a_d) and y [B, D]


def _head_torch(
    learner: Learner,
    batch: Batch,
    out: torch.Tensor,
    next_out: torch.Tensor,
    eval_out: torch.Tensor | None,
    batch_size: int | None = None,
) -> Heads:
    """The heads' forward and backward with torch operations (any device, either dueling baseline): the online
    net's rows for s and s' and the evaluation net's for s' run stacked, which cannot change an elementwise result.
    ``batch_size``: the rows of one minibatch where ``batch`` holds several members' (skylane.agents.population)."""
    dqn = learner.agent.dqn
    net = learner.online
    n = out.shape[0]
    rows = [out, next_out] if eval_out is None else [out, next_out, eval_out]
    masks = learner.layout.branch_masks(torch.cat([batch.mask, *[batch.next_mask] * (len(rows) - 1)]))
    value, advantage = net.heads(torch.cat(rows))
    q = dueling_aggregate(value, advantage, masks, dqn.dueling)
    next_actions = masked_argmax(q[n : 2 * n], masks[n : 2 * n])
    split = dqn.branch_rewards == "split"
    rewards = branch_rewards(batch.r_tran, batch.r_comm, split)
    next_q = gather_branches(q[(len(rows) - 1) * n :], next_actions)
    target = branching_target(rewards, batch.terminated, next_q, dqn.discount(), split)
    actions = learner.layout.to_branches(batch.actions)
    q_taken = gather_branches(q[:n], actions)
    g = _loss_gradient(q_taken, target, dqn.loss, batch_size)
    return _head_gradient(net, advantage[:n], masks[:n], actions, g, dqn.dueling), q_taken, target


def _gammas(dqn, n_branches: int) -> np.ndarray:
    """Eq. 16's discount of each branch, float32 [n_branches], as the compiled head reads it."""
    gamma = dqn.discount()
    return np.asarray(gamma if isinstance(gamma, tuple) else (gamma,) * n_branches, dtype=np.float32)


def _head_cpu(
    learner: Learner, batch: Batch, out: torch.Tensor, next_out: torch.Tensor, eval_out: torch.Tensor | None
) -> Heads:
    """:func:`_head_torch` for the max baseline on the CPU, as one compiled call (about 40 tensor operations
    fewer)."""
    dqn = learner.agent.dqn
    net = learner.online
    layout = learner.layout
    n = out.shape[0]
    d_out = torch.empty_like(out)
    q_taken = torch.empty(n, net.advantage_index.shape[0])
    target = torch.empty_like(q_taken)
    _head_max(
        out.numpy(), next_out.numpy(), (next_out if eval_out is None else eval_out).numpy(),
        batch.mask.numpy(), batch.next_mask.numpy(), layout.to_branches(batch.actions).numpy(), batch.r_tran.numpy(),
        batch.r_comm.numpy(), batch.terminated.numpy(), _gammas(dqn, net.advantage_index.shape[0]), layout.action_dims[0],
        layout.action_dims[1], layout.joint, net.n_values, net.advantage_index.numpy(),
        dqn.branch_rewards == "split", dqn.loss == "huber", d_out.numpy(), q_taken.numpy(), target.numpy(),
    )  # fmt: skip
    return d_out, q_taken, target


def _stacked_forward(
    net: BranchingDuelingNet, batch: Batch, weight: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
    """The online net's outputs for s and s' from one product of 2B rows per layer (``agent.dqn.stacked_forward``),
    and each layer's input for s (what :func:`_dense_backward` needs): the first B rows of the stacked tensors, views.
    Each row of a product is the same dot products, but a BLAS may block or vectorise a 2B-row product differently
    from a B-row one, so it equals the two products to rounding, bit for bit only where the library treats rows
    independently."""
    n = batch.obs.shape[0]
    inputs: list[torch.Tensor] = []
    hidden = net.hidden(torch.cat([batch.obs, batch.next_obs]), inputs)
    inputs.append(hidden)
    out = net.output(hidden, weight)
    return out[:n], out[n:], [x[:n] for x in inputs]


@torch.no_grad()
def td_loss_and_gradient(learner: Learner, batch: Batch) -> torch.Tensor:
    """The TD loss of ``batch`` (as :meth:`Learner.loss`) and its gradient w.r.t. the online net's parameters, written
    into their ``.grad``; returns the loss."""
    dqn = learner.agent.dqn
    net, target_net = learner.online, learner.target
    # s and s' through the online net, s' through the target net (double Q), as separate GEMMs: the calls
    # autograd's path makes, so that they agree bit for bit on any BLAS (one stacked GEMM, the option
    # agent.dqn.stacked_forward, relies on the library treating rows independently)
    weight = net.output_weight()
    if dqn.stacked_forward:
        out, next_out, inputs = _stacked_forward(net, batch, weight)
    else:
        inputs = []
        hidden = net.hidden(batch.obs, inputs)
        inputs.append(hidden)
        out = net.output(hidden, weight)
        next_out = net.output(net.hidden(batch.next_obs), weight)
    eval_out = None if target_net is None else target_net.output(target_net.hidden(batch.next_obs))
    head = _head_cpu if out.device.type == "cpu" and dqn.dueling == "max" else _head_torch
    d_out, q_taken, target = head(learner, batch, out, next_out, eval_out)
    _dense_backward(net, inputs, weight, d_out)
    return branch_td_loss(q_taken, target, dqn.loss)
