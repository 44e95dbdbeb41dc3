"""The DQN family: BDQN, BDDQN and DDQN (docs/MODEL.md section 7; the paper's Eqs. 15-16, Algorithm 1).

Read top to bottom: the action layout, then :class:`Learner`, whose :meth:`Learner.update` is target -> loss -> step
on one screen, and :class:`DQN`, the algorithm the training loop drives (skylane.agents.algorithm: epsilon-greedy
``act``, replay ``observe``, ``update``), with its greedy policy. The masked building blocks (argmax, dueling
aggregation, per-branch gather, the target of Eq. 16, the per-branch loss) live in skylane.agents.branching and the
loss's gradient, written out by hand and equal to autograd's bit for bit, in skylane.agents.dqn_gradient.

The three algorithms differ in two switches only:

- the *action layout*: BDQN / BDDQN have two branches (5 transport meta-actions, n_rf candidate BSs); DDQN has
  one branch over the 5 * n_rf joint actions, with the joint mask (a joint action is valid when both parts
  are), so the branching code with D = 1 *is* dueling double DQN;
- the *evaluation network* of the target: BDDQN and DDQN pick a' with the online net and evaluate it with a
  target net (double Q-learning); BDQN does both with the online net and has no target net (the paper's
  footnote to Eq. 16).

At batch 32 an update costs more in per-operation overhead than in arithmetic, so the branches are held as one
padded tensor [B, D, width] (no loop over branches) and the parameters as one flat buffer (one zero, clip and
Adam operation each).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from skylane.agents.algorithm import Progress
from skylane.agents.branching import (
    branch_rewards,
    branch_td_loss,
    branching_target,
    dueling_aggregate,
    gather_branches,
    masked_argmax,
)
from skylane.agents.dqn_gradient import branch_mask_rows, greedy_rows, td_loss_and_gradient
from skylane.agents.exploration import epsilon_greedy, linear_epsilon
from skylane.agents.networks import BranchingDuelingNet
from skylane.agents.replay import Batch, ReplayBuffer
from skylane.config import AgentConfig, SkylaneConfig

__all__ = [
    "AGENT_STREAM",
    "DQN",
    "ActionLayout",
    "GreedyPolicy",
    "Learner",
    "architecture",
    "branch_td_loss",
    "branching_target",
    "dueling_aggregate",
    "gather_branches",
    "load_policy",
    "make",
    "masked_argmax",
]

AGENT_STREAM = (
    0x5C1A_A6E7  # SeedSequence entropy word that separates the agent's generators from the env copies'
)

Array = Any  # a numpy array or a torch tensor (ActionLayout's action conversions accept either)


@dataclass(frozen=True)
class ActionLayout:
    """How one UAV's environment action (a_tran, a_comm) and its mask map onto the learner's branches.

    ``action_dims`` = (5, n_rf), the environment's. Branching (BDQN / BDDQN): two branches, the action itself.
    Joint (DDQN): one branch, joint index a_tran * n_rf + a_comm, valid when both parts are valid.

    Branches of unequal sizes are held as one padded tensor [N, D, width], width = the largest branch; the
    entries past a branch's size are masked like invalid sub-actions, so every branch is handled by the same
    few tensor operations (no Python loop over branches).
    """

    action_dims: tuple[int, int]
    joint: bool = False

    @property
    def branch_sizes(self) -> tuple[int, ...]:
        n_tran, n_comm = self.action_dims
        return (n_tran * n_comm,) if self.joint else (n_tran, n_comm)

    @property
    def width(self) -> int:
        return max(self.branch_sizes)

    def branch_masks(self, mask: Array) -> Array:
        """Env mask bool [N, n_tran + n_comm] -> branch masks bool [N, D, width] (padding False); torch or numpy.

        A dimension with no valid sub-action at all (a UAV with no candidate BS) is treated as all-valid, so
        its argmax and dueling baseline stay defined; whatever it picks, the core disconnects that UAV anyway.
        """
        n_tran, n_comm = self.action_dims
        if not isinstance(mask, torch.Tensor):  # acting: one compiled call instead of about ten NumPy ones
            out = np.empty((mask.shape[0], len(self.branch_sizes), self.width), dtype=bool)
            branch_mask_rows(np.asarray(mask, dtype=bool), n_tran, n_comm, self.joint, out)
            return out
        tran, comm = mask[:, :n_tran], mask[:, n_tran : n_tran + n_comm]
        tran = tran | ~tran.any(dim=1, keepdim=True)
        comm = comm | ~comm.any(dim=1, keepdim=True)
        if self.joint:
            return (tran[:, :, None] & comm[:, None, :]).reshape(-1, 1, n_tran * n_comm)
        out = torch.zeros(mask.shape[0], 2, self.width, dtype=torch.bool, device=mask.device)
        out[:, 0, :n_tran] = tran
        out[:, 1, :n_comm] = comm
        return out

    def to_branches(self, actions: Array) -> Array:
        """Env actions [N, 2] -> branch sub-actions [N, D]."""
        if self.joint:
            return actions[:, :1] * self.action_dims[1] + actions[:, 1:2]
        return actions

    def to_env(self, branch_actions: Array) -> Array:
        """Branch sub-actions [N, D] -> env actions [N, 2] (a_tran, a_comm); numpy or torch."""
        if not self.joint:
            return branch_actions
        n_comm = self.action_dims[1]
        joint = branch_actions[:, 0]
        parts = [joint // n_comm, joint % n_comm]
        if isinstance(joint, torch.Tensor):
            return torch.stack(parts, dim=1)
        return np.stack(parts, axis=1)


def _flatten_parameters(module: torch.nn.Module) -> torch.nn.Parameter:
    """Move all of ``module``'s parameters, and their gradients, into one contiguous buffer each.

    The module's parameters become views of the returned flat parameter, whose ``.grad`` holds theirs (autograd
    accumulates into an existing ``.grad`` in place). Zeroing, clipping and Adam are then one operation each
    instead of one per tensor, which matters at the paper's sizes, where an update is dominated by
    per-operation overhead. The rule is unchanged: Adam is elementwise, and the clip uses the global norm.
    """
    params = list(module.parameters())
    flat = torch.nn.Parameter(torch.cat([p.detach().reshape(-1) for p in params]))
    flat.grad = torch.zeros_like(flat)
    offset = 0
    for p in params:
        n = p.numel()
        p.data = flat.data[offset : offset + n].view_as(p)
        p.grad = flat.grad[offset : offset + n].view_as(p)
        offset += n
    return flat


def _adam(params: Any, lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel where this torch has it for the device; the plain implementation otherwise.
    Same update rule either way."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr)


def _adam_step(*optimizers: torch.optim.Adam) -> None:
    """``optimizer.step()`` for fused Adams over skylane's one flat parameter each, by the kernel itself, in one
    multi-tensor call (a population's members, skylane.agents.population: one kernel launch for all on a GPU).

    torch.optim's step spends more time in Python (hooks, grouping tensors by device, per-step checks) than the
    kernel spends on the learner's ~190k parameters; this calls the same kernel with the same state as
    ``Adam._fused_adam`` does, so the numbers are the same bit for bit (the learner's tests compare it with
    ``optimizer.step()``). The first step, which creates the state, optimisers that are not fused, and optimisers
    whose hyper-parameters differ from the first's go through ``step()``.
    """
    groups = [opt.param_groups[0] for opt in optimizers]
    params = [group["params"][0] for group in groups]
    states = [opt.state.get(param) for opt, param in zip(optimizers, params, strict=True)]
    kernel = getattr(torch, "_fused_adam_", None)
    hyper = ("lr", "betas", "eps", "weight_decay")
    first = groups[0]
    if (
        kernel is None
        or not all(states)
        or not all(g.get("fused") and not g["amsgrad"] and not g["maximize"] for g in groups)
        or any(g[k] != first[k] for g in groups for k in hyper)
    ):
        for opt in optimizers:
            opt.step()
        return
    beta1, beta2 = first["betas"]
    for state in states:
        state["step"].add_(1)
    kernel(
        params, [p.grad for p in params], [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], [],
        [s["step"] for s in states], amsgrad=False, lr=first["lr"], beta1=beta1, beta2=beta2,
        weight_decay=first["weight_decay"], eps=first["eps"], maximize=False, grad_scale=None, found_inf=None,
    )  # fmt: skip


class Learner:
    """One shared Q-network for all UAVs (parameter sharing) and its update rule, for ``agent.algo`` in
    {"bdqn", "bddqn", "ddqn"}.

    ``obs_dim`` and ``action_dims`` = (5, n_rf) come from the environment core. ``seed`` fixes the weight
    initialisation without touching torch's global generator (the learner draws no other torch randomness).
    """

    def __init__(
        self,
        agent: AgentConfig,
        obs_dim: int,
        action_dims: tuple[int, int],
        device: str | torch.device = "cpu",
        seed: int = 0,
        autograd: bool = False,
    ):
        self.agent = agent
        self.device = torch.device(device)
        self.layout = ActionLayout((int(action_dims[0]), int(action_dims[1])), joint=agent.algo == "ddqn")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            net = BranchingDuelingNet(
                obs_dim,
                self.layout.branch_sizes,
                agent.dqn.hidden,
                agent.dqn.value_hidden,
                agent.dqn.advantage_hidden,
                per_branch_value=agent.dqn.value_streams == "per_branch",
            )
        self.online = net.to(self.device)
        # BDQN has no target network (the paper's footnote to Eq. 16): the online net also evaluates a'.
        self.target: BranchingDuelingNet | None = None
        if agent.algo != "bdqn":
            self.target = copy.deepcopy(self.online).requires_grad_(False)
        self.flat = _flatten_parameters(self.online)
        # the trunk is registered first, so its parameters open the flat buffer and its gradient is one slice
        self.trunk_size = sum(p.numel() for p in self.online.trunk.parameters())
        self.optimizer = _adam([self.flat], agent.dqn.lr)
        # for acting: the block mask and the advantages' output columns, held (not looked up through nn.Module)
        self._block_mask, self._advantage_index = net.block_mask, net.advantage_index.cpu().numpy()
        self.updates = 0
        # the reference path (autograd through :meth:`loss`, torch.optim's step) instead of the hand-written gradient
        # (skylane.agents.dqn_gradient) and the direct Adam kernel: the same numbers, slower; for tests and benchmarks
        self.autograd = autograd

    def q_values(self, net: BranchingDuelingNet, obs: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """Masked dueling Q-values [B, D, width] of every branch (Eq. 15 per branch); ``masks`` from
        :meth:`ActionLayout.branch_masks`."""
        value, advantages = net(obs)
        return dueling_aggregate(value, advantages, masks, self.agent.dqn.dueling)

    @torch.no_grad()
    def greedy(self, obs: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """Greedy branch sub-actions [N, D] of the online net for ``obs`` [N, obs_dim] and branch ``masks``
        (``layout.branch_masks(env_mask)``)."""
        return masked_argmax(self.q_values(self.online, obs, masks), masks)

    def greedy_numpy(self, obs: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """:meth:`greedy` for NumPy ``obs`` [N, obs_dim] and branch ``masks`` [N, D, width] -> int64 [N, D], the same
        sub-actions bit for bit, with a few torch calls instead of about twenty (acting costs more in torch's
        per-call overhead than in arithmetic at a handful of UAVs).

        The network's matrix products are torch's, the same calls as :meth:`greedy`'s; the dueling aggregation
        (Eq. 15) and the masked argmax after them are float32 additions, a maximum and an argmax (ties: lowest
        index, as torch) in one compiled call (skylane.agents.dqn_gradient.greedy_rows, the kernel that computes the
        update's targets), which IEEE 754 rounds as torch does, so the actions are the same bit for bit
        (tests/test_agents_dqn.py compares them). The "mean" baseline, a sum whose order may differ, stays in torch.
        """
        net = self.online
        with torch.no_grad():
            if self.agent.dqn.dueling != "max" or self.device.type != "cpu":
                obs_t, masks_t = (
                    torch.from_numpy(obs).to(self.device),
                    torch.from_numpy(masks).to(self.device),
                )
                return masked_argmax(self.q_values(net, obs_t, masks_t), masks_t).cpu().numpy()
            # net.output(net.hidden(obs)): the same addmm and ReLU calls, on the held layer_params and block mask
            x = torch.from_numpy(obs)
            for weight, bias in net.layer_params[:-1]:
                x = torch.addmm(bias, x, weight).relu_()
            weight, bias = net.layer_params[-1]
            out = torch.addmm(bias, x, weight * self._block_mask).numpy()
        actions = np.empty(masks.shape[:2], dtype=np.int64)
        greedy_rows(out, masks, net.n_values, self._advantage_index, actions)
        return actions

    def td_target(self, batch: Batch, next_masks: torch.Tensor | None = None) -> torch.Tensor:
        """Eq. 16 for a batch: a* by the online net, Q^-(s', a*) by the target net (BDQN: the online net)."""
        with torch.no_grad():
            if next_masks is None:
                next_masks = self.layout.branch_masks(batch.next_mask)
            next_online = self.q_values(self.online, batch.next_obs, next_masks)
            next_actions = masked_argmax(next_online, next_masks)
            evaluator = (
                next_online if self.target is None else self.q_values(self.target, batch.next_obs, next_masks)
            )
            next_q = gather_branches(evaluator, next_actions)
            split = self.agent.dqn.branch_rewards == "split"
            rewards = branch_rewards(batch.r_tran, batch.r_comm, split)
            return branching_target(rewards, batch.terminated, next_q, self.agent.dqn.discount(), split)

    def loss(self, batch: Batch) -> torch.Tensor:
        """The per-branch TD loss of a batch, averaged over branches (differentiable w.r.t. the online
        net)."""
        # one mask computation for s and s' (each tensor op costs microseconds at batch 32)
        masks = self.layout.branch_masks(torch.cat([batch.mask, batch.next_mask]))
        n = batch.mask.shape[0]
        target = self.td_target(batch, masks[n:])
        q = self.q_values(self.online, batch.obs, masks[:n])
        q_taken = gather_branches(q, self.layout.to_branches(batch.actions))
        return branch_td_loss(q_taken, target, self.agent.dqn.loss)

    def update(self, batch: Batch) -> torch.Tensor:
        """One gradient step: the loss's gradient (by hand, or by autograd for the reference learner), trunk gradient /
        (D + 1) (BDQ paper), grad-norm clip, Adam; a hard target copy every ``agent.dqn.target_update`` steps.

        Returns the TD loss as a detached 0-d tensor (no host sync per step on a GPU; read it when logging).
        """
        grad = self.flat.grad
        if self.autograd:
            loss = self.loss(batch)
            grad.zero_()  # in place: the parameters' .grad are views of this buffer
            loss.backward()
        else:
            loss = td_loss_and_gradient(self, batch)
        # BDQ paper: the gradient entering the trunk from the D + 1 streams is rescaled by 1 / (D + 1).
        # Backpropagation is linear in that upstream gradient, so scaling the trunk's parameter gradients is
        # the same thing.
        grad[: self.trunk_size].mul_(self.online.trunk_grad_scale)
        # global-norm clip as torch.nn.utils.clip_grad_norm_ (same coefficient), on the one flat buffer
        norm = torch.linalg.vector_norm(grad)
        grad.mul_(torch.clamp(self.agent.dqn.grad_clip / (norm + 1e-6), max=1.0))
        if self.autograd:
            self.optimizer.step()
        else:
            _adam_step(self.optimizer)
        self.count_update()
        return loss.detach()

    def count_update(self) -> None:
        """Count a finished gradient step; a hard target copy every ``agent.dqn.target_update`` of them."""
        self.updates += 1
        if self.target is not None and self.updates % self.agent.dqn.target_update == 0:
            self.target.load_state_dict(self.online.state_dict())

    def state_dict(self) -> dict[str, Any]:
        """Weights, optimizer state and update counter: tensors and plain containers only."""
        return {
            "online": self.online.state_dict(),
            "target": None if self.target is None else self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.online.load_state_dict(state["online"])
        if (state["target"] is None) != (self.target is None):
            raise ValueError(
                "checkpoint and learner disagree on having a target network (bdqn vs bddqn/ddqn)"
            )
        if self.target is not None:
            self.target.load_state_dict(state["target"])
        # a copy: torch may keep the given moment tensors, which must not be shared with another learner
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
        self.updates = int(state["updates"])


def architecture(agent: AgentConfig, obs_dim: int, action_dims: tuple[int, int]) -> dict[str, Any]:
    """What fixes the network's parameter shapes and meaning, as checkpoints record it."""
    arch = {
        "algo": agent.algo,
        "obs_dim": int(obs_dim),
        "action_dims": [int(n) for n in action_dims],
        "hidden": [int(h) for h in agent.dqn.hidden],
        "value_hidden": int(agent.dqn.value_hidden),
        "advantage_hidden": int(agent.dqn.advantage_hidden),
        "dueling": agent.dqn.dueling,
    }
    if (
        agent.dqn.value_streams != "shared"
    ):  # recorded only where it differs, so older checkpoints keep their record
        arch["value_streams"] = agent.dqn.value_streams
    return arch


class GreedyPolicy:
    """A learned agent acting greedily (no exploration): the masked argmax of each branch of the online
    net."""

    def __init__(self, learner: Learner, config: SkylaneConfig):
        self.learner = learner
        self.config = config
        self.obs_dim = learner.online.obs_dim
        self.action_dims = learner.layout.action_dims

    @property
    def architecture(self) -> dict[str, Any]:
        return architecture(self.config.agent, self.obs_dim, self.action_dims)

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

    def state_dict(self) -> dict[str, Any]:
        """The online network alone (no optimiser, target net or replay): what acting needs."""
        return {"learner": {"online": self.learner.online.state_dict()}}


class DQN:
    """The algorithm seam's DQN family (skylane.agents.algorithm.Algorithm), Algorithm 1 of the paper: one shared
    :class:`Learner` for every UAV, epsilon-greedy actions (one coin per branch), one shared replay of the flying
    UAVs' transitions, and ``n_envs * updates_per_step`` gradient steps per env step once ``learning_starts``
    transitions are stored.

    Seeds: the weights from ``torch.manual_seed(config.seed)`` in a forked torch generator; exploration and replay
    sampling from ``SeedSequence([config.seed, AGENT_STREAM]).spawn(2)``, independent of the env copies' streams.
    """

    def __init__(
        self,
        config: SkylaneConfig,
        obs_dim: int,
        action_dims: tuple[int, int],
        device: str | torch.device = "cpu",
    ):
        agent = self.agent = config.agent
        self.config = config
        self.device = torch.device(device)
        self.learner = Learner(agent, obs_dim, action_dims, self.device, seed=config.seed)
        self.layout = self.learner.layout
        explore_seq, replay_seq = np.random.SeedSequence([config.seed, AGENT_STREAM]).spawn(2)
        self.rng = np.random.default_rng(explore_seq)
        self.replay = ReplayBuffer(
            agent.dqn.buffer_size, obs_dim, sum(action_dims), np.random.default_rng(replay_seq)
        )
        self.epsilon = agent.dqn.eps_start
        self.update_credit = 0.0  # gradient steps owed (updates_per_step may be fractional)

    @property
    def updates(self) -> int:
        return self.learner.updates

    @property
    def architecture(self) -> dict[str, Any]:
        return architecture(self.agent, self.learner.online.obs_dim, self.layout.action_dims)

    def act(
        self,
        obs: np.ndarray,
        mask: np.ndarray,
        progress: Progress,
        greedy: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    ) -> np.ndarray:
        """Epsilon-greedy env actions [E, U, 2] (one coin per branch per UAV), epsilon on the linear schedule.
        ``greedy(obs, branch_masks)``: the greedy sub-actions, where not the learner's own (a population's stacked
        forward, skylane.agents.population); called only while epsilon < 1."""
        agent = self.agent
        self.epsilon = epsilon = linear_epsilon(
            progress.step, progress.horizon, agent.dqn.eps_start, agent.dqn.eps_end, agent.dqn.eps_fraction
        )
        n_envs, n_uavs = obs.shape[:2]
        # in NumPy, once: the greedy sub-actions and the exploration both use them
        masks = self.layout.branch_masks(mask.reshape(n_envs * n_uavs, -1))
        obs = obs.reshape(n_envs * n_uavs, -1)
        if epsilon >= 1.0:  # every branch explores anyway; the coins below are drawn all the same
            greedy_actions = np.zeros(masks.shape[:2], dtype=np.int64)
        elif greedy is None:
            greedy_actions = self.learner.greedy_numpy(obs, masks)
        else:
            device = self.device
            greedy_actions = greedy(torch.from_numpy(obs).to(device), torch.from_numpy(masks).to(device))
            greedy_actions = greedy_actions.cpu().numpy()
        branch_actions = epsilon_greedy(greedy_actions, masks, epsilon, self.rng)
        return self.layout.to_env(branch_actions).reshape(n_envs, n_uavs, 2)

    def observe(self, obs: np.ndarray, mask: np.ndarray, actions: np.ndarray, result: Any) -> None:
        """Store the flying UAVs' transitions, with the true successor (before any auto-reset)."""
        flying = result.acted.reshape(-1)
        every = flying.all()  # the usual case: the rows as they are, without a copy by a boolean index

        def per_uav(x: np.ndarray) -> np.ndarray:
            rows = x.reshape(-1, *x.shape[2:])
            return rows if every else rows[flying]

        self.replay.add(
            per_uav(obs), per_uav(mask), per_uav(actions), per_uav(result.r_tran), per_uav(result.r_comm),
            per_uav(result.next_obs), per_uav(result.next_mask), per_uav(result.terminated),
            per_uav(result.truncated),
        )  # fmt: skip
        if len(self.replay) >= max(self.agent.dqn.learning_starts, self.agent.dqn.batch_size):
            self.update_credit += obs.shape[0] * self.agent.dqn.updates_per_step

    def update(self) -> list[torch.Tensor]:
        losses = []
        while self.update_credit >= 1.0:
            losses.append(self.learner.update(self.next_batch()))
        return losses

    def next_batch(self) -> Batch:
        """The minibatch of one owed gradient step, its credit spent."""
        self.update_credit -= 1.0
        return self.replay.sample(self.agent.dqn.batch_size, self.device)

    def log_fields(self) -> dict[str, float]:
        return {"epsilon": self.epsilon}

    def policy(self) -> GreedyPolicy:
        return GreedyPolicy(self.learner, self.config)

    def state_dict(self) -> dict[str, Any]:
        return {
            "learner": self.learner.state_dict(),
            "replay": self.replay.state_dict(),
            "explore_rng": self.rng.bit_generator.state,
            "update_credit": self.update_credit,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.replay.load_state_dict(state["replay"])
        self.rng.bit_generator.state = state["explore_rng"]
        # checkpoints written before the algorithm seam keep the credit among the run's counters
        credit = state["update_credit"] if "update_credit" in state else state["counters"]["update_credit"]
        self.update_credit = float(credit)


def make(
    config: SkylaneConfig, obs_dim: int, action_dims: tuple[int, int], device: str | torch.device = "cpu"
) -> DQN:
    return DQN(config, obs_dim, action_dims, device)


def load_policy(
    state: dict[str, Any], config: SkylaneConfig, device: str | torch.device = "cpu"
) -> GreedyPolicy:
    """The greedy policy of a checkpoint's (or a policy file's) online network; RuntimeError where the weights do
    not fit the recorded architecture."""
    arch = state["architecture"]
    learner = Learner(config.agent, arch["obs_dim"], tuple(arch["action_dims"]), device)
    learner.online.load_state_dict(state["learner"]["online"])
    learner.online.eval()
    return GreedyPolicy(learner, config)
