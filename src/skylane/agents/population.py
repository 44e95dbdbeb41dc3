"""A population: several training runs in one process, in lockstep (``skylane sweep --population``).

A member is a whole run as :func:`skylane.agents.train` makes it, with everything a run alone has: its env core
(its own scenario: BS count, target speed, ... may differ between members), its algorithm (replay, generators,
optimiser state), counters and output folder (metrics.csv, checkpoint.pt, config.toml, tb/). A member's folder is
a run's folder: it resumes alone under ``skylane train --resume``, and a population resumes runs started alone.

Per env step every unfinished member acts, steps its core and stores its transitions; then the gradient steps are
made, in one of two ways:

- **member by member** (the default on the CPU): each learner's own update, the very calls a run alone makes, so on
  the CPU every member is bit-identical to the same run trained alone, on any BLAS (tests/test_population.py). It is
  not batched because it cannot be, bit for bit: MKL's batched product is not always its single product (measured
  on a 2-core AMD EPYC: ``baddbmm`` of 5 rows through the 384 x 11 output layer differs from ``addmm`` in the last
  bits, and ``bmm`` writing into a strided gradient view differs at 32 rows). One process per core then runs about
  as fast as one process per cell (benchmarks/bench_population.py measures both).
- **stacked** (:class:`StackedLearners`, the default on a GPU, where one kernel per layer for all members is the
  point): the members' parameters, gradients and target nets are moved into stacked [N, P] buffers (each learner's
  tensors become row views, so it still acts, saves and loads as itself), every dense layer runs as one ``baddbmm``
  / ``bmm`` over the members, the heads (Eqs. 15-16) as one set of row-wise operations over the N x B rows, the clip
  per member row, Adam as one fused multi-tensor call. The same algorithm; its numbers equal the member-by-member
  ones to float rounding (tested on the CPU), not bit for bit.

Members must share what the stacked update shares: the agent config (``[agent]``: learner, sizes, schedule), the
observation size, the action dimensions and the UAVs acting per step (env copies x UAVs); their seeds and scenarios
are their own. :func:`population_key` is what a sweep groups cells by.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from skylane.agents.branching import branch_td_loss, dueling_aggregate, masked_argmax
from skylane.agents.checkpoint import fingerprint
from skylane.agents.dqn import _adam_step
from skylane.agents.dqn_gradient import _head_torch
from skylane.agents.replay import _FIELDS, Batch
from skylane.agents.training import (
    TrainingRun,
    TrainResult,
    _check_schedule,
    _cpu_settings,
    _ProgressBar,
    _result,
    _run_paths,
    _RunLog,
    _start_run,
    resolve_device,
)
from skylane.config import SkylaneConfig

__all__ = ["Population", "PopulationError", "StackedLearners", "population_key", "train_population"]

Layers = list[tuple[torch.Tensor, torch.Tensor]]  # each dense layer's (weight [N, in, out], bias [N, out])


class PopulationError(ValueError):
    """Runs that cannot train as one population (their learners differ in shape or update rule)."""


def population_key(config: SkylaneConfig) -> str:
    """Configs with equal keys can train as one population: the agent config and the scenario's shape (observation
    size, action dimensions, UAVs per env copy) are equal; seeds and other scenario parameters may differ."""
    from skylane.env.observation import observation_size

    agent = config.agent.to_dict()
    agent.pop("device", None)
    shape = {
        "obs_dim": observation_size(config.observation.vehicles_count, config.association.n_rf),
        "n_rf": config.association.n_rf,
        "n_uavs": config.uavs.n_uavs,
    }
    return fingerprint({"agent": agent, "shape": shape, "device": config.agent.device})


def _share_rows(module: torch.nn.Module, row: torch.Tensor, grad_row: torch.Tensor | None = None) -> None:
    """Move ``module``'s parameters (and gradients) into ``row`` (and ``grad_row``), in ``parameters()`` order: the
    parameters become views of the row, values unchanged."""
    offset = 0
    for p in module.parameters():
        n = p.numel()
        view = row[offset : offset + n].view_as(p)
        view.copy_(p.detach())
        p.data = view
        if grad_row is not None:
            grad = grad_row[offset : offset + n].view_as(p)
            if p.grad is not None:
                grad.copy_(p.grad)
            p.grad = grad
        offset += n


def _layer_slices(net: torch.nn.Module) -> list[tuple[int, torch.Size, int, int]]:
    """(weight offset, weight shape, bias offset, bias size) of each dense layer, in forward order, in the flat
    parameter layout (``parameters()`` order)."""
    offsets, offset = {}, 0
    for p in net.parameters():
        offsets[id(p)] = offset
        offset += p.numel()
    layers = [*net.dense_layers, net.streams_out]
    return [(offsets[id(d.weight)], d.weight.shape, offsets[id(d.bias)], d.bias.numel()) for d in layers]


def _stacked_layers(buffer: torch.Tensor, slices: list[tuple[int, torch.Size, int, int]]) -> Layers:
    n = buffer.shape[0]
    return [
        (buffer[:, w : w + shape.numel()].view(n, *shape), buffer[:, b : b + size])
        for w, shape, b, size in slices
    ]


def _hidden(layers: Layers, x: torch.Tensor, inputs: list[torch.Tensor] | None = None) -> torch.Tensor:
    """:meth:`BranchingDuelingNet.hidden` of every member at once: x [N, rows, obs_dim]."""
    for weight, bias in layers[:-1]:
        if inputs is not None:
            inputs.append(x)
        x = torch.baddbmm(bias[:, None, :], x, weight).relu_()
    return x


def _output(layers: Layers, hidden: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """:meth:`BranchingDuelingNet.output` of every member; ``weight``: the stacked block-masked output weight."""
    return torch.baddbmm(layers[-1][1][:, None, :], hidden, weight)


class StackedLearners:
    """N :class:`skylane.agents.dqn.Learner` of one shape and rule as one batched network (see the module
    docstring): :meth:`greedy` and :meth:`update` for all members at once."""

    def __init__(self, learners: Sequence[Any]):
        first = learners[0]
        self.learners = list(learners)
        n, size = len(learners), first.flat.numel()
        device = first.flat.device
        self.params = torch.empty(n, size, device=device)
        self.grads = torch.zeros(n, size, device=device)
        self.targets = None if first.target is None else torch.empty(n, size, device=device)
        for i, learner in enumerate(self.learners):
            _share_rows(learner.online, self.params[i], self.grads[i])
            learner.flat.data, learner.flat.grad = self.params[i], self.grads[i]
            if learner.target is not None:
                _share_rows(learner.target, self.targets[i])
        slices = _layer_slices(first.online)
        self.layers = _stacked_layers(self.params, slices)
        self.grad_layers = _stacked_layers(self.grads, slices)
        self.target_layers = None if self.targets is None else _stacked_layers(self.targets, slices)
        self.storages = {
            b.untyped_storage().data_ptr() for b in (self.params, self.grads, self.targets) if b is not None
        }

    def _weight(self, layers: Layers) -> torch.Tensor:
        return layers[-1][0] * self.learners[0].online.block_mask

    @torch.no_grad()
    def greedy(self, obs: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """Greedy branch sub-actions [N, rows, D] of every member's online net, ``obs`` [N, rows, obs_dim] and
        branch ``masks`` [N, rows, D, width]: :meth:`Learner.greedy` per member."""
        first = self.learners[0]
        n, rows = obs.shape[:2]
        out = _output(self.layers, _hidden(self.layers, obs), self._weight(self.layers))
        value, advantage = first.online.heads(out.reshape(n * rows, -1))
        flat_masks = masks.reshape(n * rows, *masks.shape[2:])
        q = dueling_aggregate(value, advantage, flat_masks, first.agent.dqn.dueling)
        return masked_argmax(q, flat_masks).view(n, rows, -1)

    @torch.no_grad()
    def update(self, batches: Sequence[Batch]) -> list[torch.Tensor]:
        """One gradient step of every member on its own minibatch: :meth:`Learner.update`'s rule (the TD loss's
        gradient, trunk gradient / (D + 1), the global-norm clip, Adam, the target copy), for all members at once.
        Returns each member's TD loss."""
        first = self.learners[0]
        dqn, net = first.agent.dqn, first.online
        n, rows = len(batches), batches[0].obs.shape[0]
        joined = Batch(*(torch.cat([getattr(b, name) for b in batches]) for name in _FIELDS))
        obs, next_obs = joined.obs.view(n, rows, -1), joined.next_obs.view(n, rows, -1)
        weight = self._weight(self.layers)
        inputs: list[torch.Tensor] = []
        hidden = _hidden(self.layers, obs, inputs)
        inputs.append(hidden)
        out = _output(self.layers, hidden, weight)
        next_out = _output(self.layers, _hidden(self.layers, next_obs), weight)
        eval_out = None
        if self.target_layers is not None:
            hidden_target = _hidden(self.target_layers, next_obs)
            eval_out = _output(self.target_layers, hidden_target, self._weight(self.target_layers)).flatten(
                0, 1
            )
        d_out, q_taken, target = _head_torch(
            first, joined, out.flatten(0, 1), next_out.flatten(0, 1), eval_out, batch_size=rows
        )
        self._backward(inputs, weight, d_out.view(n, rows, -1))
        # Learner.update's rule, per member row
        grads = self.grads
        grads[:, : first.trunk_size].mul_(net.trunk_grad_scale)
        norm = torch.linalg.vector_norm(grads, dim=1, keepdim=True)
        grads.mul_(torch.clamp(dqn.grad_clip / (norm + 1e-6), max=1.0))
        _adam_step(*(learner.optimizer for learner in self.learners))
        for learner in self.learners:
            learner.count_update()
        q_taken, target = q_taken.view(n, rows, -1), target.view(n, rows, -1)
        return [branch_td_loss(q_taken[i], target[i], dqn.loss) for i in range(n)]

    def _backward(self, inputs: list[torch.Tensor], weight: torch.Tensor, d_out: torch.Tensor) -> None:
        """skylane.agents.dqn_gradient's dense backward, every member at once, into the stacked gradient rows."""
        block = self.learners[0].online.block_mask
        out_weight, out_bias = self.grad_layers[-1]
        out_weight.copy_(torch.bmm(inputs[-1].transpose(1, 2), d_out) * block)
        out_bias.copy_(d_out.sum(dim=1))
        grad = d_out
        for i in reversed(range(len(self.layers) - 1)):
            grad = torch.ops.aten.threshold_backward(
                torch.bmm(grad, weight.transpose(1, 2)), inputs[i + 1], 0
            )
            self.grad_layers[i][0].copy_(torch.bmm(inputs[i].transpose(1, 2), grad))
            self.grad_layers[i][1].copy_(grad.sum(dim=1))
            weight = self.layers[i][0]

    def own_storage(self, state: Any) -> Any:
        """``state`` with every tensor that is a view of the stacked buffers copied out (a checkpoint of one member
        must not hold all of them)."""
        if isinstance(state, torch.Tensor):
            return state.clone() if state.untyped_storage().data_ptr() in self.storages else state
        if isinstance(state, dict):
            return {k: self.own_storage(v) for k, v in state.items()}
        if isinstance(state, list | tuple):
            return type(state)(self.own_storage(v) for v in state)
        return state


class Population:
    """Training runs stepped in lockstep (see the module docstring); ``stacked``: the gradient steps of all members
    as one batched network (default: on a GPU only)."""

    def __init__(self, runs: Sequence[TrainingRun], stacked: bool | None = None):
        if not runs:
            raise PopulationError("a population needs at least one run")
        self.runs = list(runs)
        self.stacked = runs[0].device.type != "cpu" if stacked is None else bool(stacked)
        self.learners: StackedLearners | None = None
        if self.stacked:
            _check_stackable(self.runs)
            self.learners = StackedLearners([run.algorithm.learner for run in self.runs])

    def step(self, members: Sequence[int]) -> list[tuple[list[dict[str, Any]], list[torch.Tensor]]]:
        """One env step of the ``members`` (indices) and the gradient steps it pays for -> per member (rows of the
        episodes that ended, TD losses), as :meth:`TrainingRun.step`."""
        runs = [self.runs[i] for i in members]
        together = self.learners is not None and len(runs) == len(self.runs)
        greedy = self._greedy(runs) if together else [None] * len(runs)
        ended = []
        for run, own in zip(runs, greedy, strict=True):
            kwargs = {} if own is None else {"greedy": own}
            ended.append(run.env_step(run.algorithm.act(run.obs, run.mask, run.progress(), **kwargs)))
        losses = self._update(runs) if together else [run.algorithm.update() for run in runs]
        return [(run.episode_rows(e), loss) for run, e, loss in zip(runs, ended, losses, strict=True)]

    def _greedy(self, runs: list[TrainingRun]) -> list[Callable[[torch.Tensor, torch.Tensor], torch.Tensor]]:
        """Each member's greedy sub-actions, computed for all at once on the first member's request (a DQN asks only
        while exploring less than always)."""
        done: list[torch.Tensor] = []

        def member(i: int) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
            def greedy(obs: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
                if not done:
                    layouts = [run.algorithm.layout for run in runs]
                    obs_all = torch.stack(
                        [torch.from_numpy(r.obs.reshape(-1, r.obs.shape[-1])) for r in runs]
                    )
                    mask_all = torch.stack(
                        [lay.branch_masks(torch.from_numpy(r.mask.reshape(-1, r.mask.shape[-1])))
                         for lay, r in zip(layouts, runs, strict=True)]
                    )  # fmt: skip
                    device = self.learners.params.device
                    done.extend(self.learners.greedy(obs_all.to(device), mask_all.to(device)).unbind(0))
                return done[i]

            return greedy

        return [member(i) for i in range(len(runs))]

    def _update(self, runs: list[TrainingRun]) -> list[list[torch.Tensor]]:
        """The gradient steps the members' credits pay for (:meth:`DQN.update`): stacked while every member owes one,
        member by member otherwise (while some start learning later than others)."""
        algos = [run.algorithm for run in runs]
        losses: list[list[torch.Tensor]] = [[] for _ in runs]
        while any(a.update_credit >= 1.0 for a in algos):
            if all(a.update_credit >= 1.0 for a in algos):
                for i, loss in enumerate(self.learners.update([a.next_batch() for a in algos])):
                    losses[i].append(loss)
                continue
            for i, a in enumerate(algos):
                if a.update_credit >= 1.0:
                    losses[i].append(a.learner.update(a.next_batch()))
        return losses

    def state_dict(self, member: int) -> dict[str, Any]:
        """Member ``member``'s checkpoint, as its run alone would write it."""
        state = self.runs[member].state_dict()
        return state if self.learners is None else self.learners.own_storage(state)


# agent.dqn settings a member of a stacked population keeps for itself: they act through its own replay, credit,
# schedule and target copies, not through the stacked update
_OWN_SETTINGS = frozenset(
    {
        "buffer_size",
        "learning_starts",
        "updates_per_step",
        "eps_start",
        "eps_end",
        "eps_fraction",
        "target_update",
    }
)


def _update_rule(run: TrainingRun) -> dict[str, Any]:
    agent = run.config.agent.to_dict()
    agent["dqn"] = {k: v for k, v in agent["dqn"].items() if k not in _OWN_SETTINGS}
    return agent


def _check_stackable(runs: list[TrainingRun]) -> None:
    first = runs[0]
    if not hasattr(first.algorithm, "learner"):
        raise PopulationError(f"the stacked population trains the DQN family, not {first.config.agent.algo}")
    rule = _update_rule(first)
    for run in runs[1:]:
        if _update_rule(run) != rule or run.architecture != first.architecture:
            raise PopulationError(
                "the members of a stacked population must share the network and its update rule: "
                f"{_update_rule(run)} vs {rule}"
            )
        if run.obs.shape[:2] != first.obs.shape[:2]:
            raise PopulationError(
                f"the members act for {run.obs.shape[:2]} vs {first.obs.shape[:2]} (env copies, UAVs) per step"
            )


def train_population(
    configs: Sequence[SkylaneConfig],
    episodes: int,
    out_dirs: Sequence[str | Path],
    resume: bool = False,
    progress: bool = True,
    checkpoint_every: int = 100,
    *,
    stacked: bool | None = None,
    tensorboard: bool = True,
) -> list[TrainResult]:
    """Train one run per config, ``episodes`` episodes each, into ``out_dirs`` (one folder per member), in lockstep
    in this process: :func:`skylane.agents.train`'s outputs for every member, resumed member by member from their
    checkpoints with ``resume``. ``stacked``: see :class:`Population`."""
    _check_schedule(episodes, checkpoint_every)
    if len(configs) != len(out_dirs) or not configs:
        raise PopulationError(f"{len(configs)} configs for {len(out_dirs)} output folders")
    if len({str(Path(d).resolve()) for d in out_dirs}) != len(out_dirs):
        raise PopulationError("two members of a population cannot share an output folder")
    devices = {c.agent.device for c in configs}
    if len(devices) != 1:
        raise PopulationError(f"the members of a population run on one device, not {sorted(devices)}")
    start = time.perf_counter()
    paths = [_run_paths(d, resume) for d in out_dirs]
    device = resolve_device(configs[0].agent.device)
    with _cpu_settings():
        runs = [_start_run(c, episodes, device, None, p, resume) for c, p in zip(configs, paths, strict=True)]
        firsts = [(run.global_step, run.episodes) for run in runs]
        population = Population(runs, stacked)
        logs = [
            _RunLog(run, p, checkpoint_every, tensorboard, state=lambda i=i: population.state_dict(i))
            for i, (run, p) in enumerate(zip(runs, paths, strict=True))
        ]
        name = f"{configs[0].agent.algo} x {len(runs)}"
        bar = _ProgressBar(name, episodes * len(runs), sum(run.episodes for run in runs), enabled=progress)
        try:
            while members := [i for i, run in enumerate(runs) if run.episodes < episodes]:
                for i, (rows, losses) in zip(members, population.step(members), strict=True):
                    logs[i].record(rows, losses)
                    if rows:
                        bar.update(len(rows), logs[i].stats())
            for log in logs:
                log.finish()
        finally:
            bar.close()
            for log in logs:
                log.close()
    wall = time.perf_counter() - start
    return [
        dataclasses.replace(_result(run, p, wall, *first), stacked=population.stacked)
        for run, p, first in zip(runs, paths, firsts, strict=True)
    ]
