"""The learner's hand-written gradient (skylane.agents.dqn_gradient) against autograd, bit for bit.

``Learner(..., autograd=True)`` is the reference: autograd through ``Learner.loss`` and torch.optim's Adam step. The
default path writes the gradient of the same loss by hand (a compiled kernel for the max-dueling head on the CPU,
torch operations otherwise) and calls Adam's kernel directly. Both must produce the same losses, parameters,
optimiser state and target copies over many updates, for every learner and every option that changes the head.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from skylane.agents import dqn_gradient
from skylane.agents.dqn import Learner, _adam, _adam_step
from skylane.bench.learner import synthetic_batches
from skylane.config import AgentConfig, DQNConfig

OBS_DIM = 12
CASES = [
    ("bddqn", {}),
    ("bdqn", {}),
    ("ddqn", {}),
    ("bddqn", {"dueling": "mean"}),
    ("bddqn", {"loss": "huber"}),
    ("bdqn", {"branch_rewards": "split", "value_streams": "per_branch"}),
    ("bddqn", {"branch_rewards": "split", "value_streams": "per_branch", "dueling": "mean", "loss": "huber"}),
    ("bddqn", {"value_streams": "per_branch", "gamma": 0.99}),
    ("bddqn", {"branch_rewards": "split", "value_streams": "per_branch", "branch_gammas": (0.8, 0.0)}),
]


def learners(algo: str, n_rf: int, **kw) -> tuple[Learner, Learner]:
    dqn = dataclasses.replace(
        DQNConfig(), hidden=(32, 32), value_hidden=16, advantage_hidden=16, target_update=9, **kw
    )
    agent = AgentConfig(algo=algo, dqn=dqn)
    return Learner(agent, OBS_DIM, (5, n_rf), seed=3, autograd=True), Learner(
        agent, OBS_DIM, (5, n_rf), seed=3
    )


def assert_same_learner(a: Learner, b: Learner) -> None:
    assert torch.equal(a.flat, b.flat)
    state_a, state_b = a.optimizer.state[a.flat], b.optimizer.state[b.flat]
    assert state_a.keys() == state_b.keys() and all(torch.equal(state_a[k], state_b[k]) for k in state_a)
    if a.target is not None:
        assert all(
            torch.equal(p, q) for p, q in zip(a.target.parameters(), b.target.parameters(), strict=True)
        )


@pytest.mark.parametrize(
    "algo, options", CASES, ids=[f"{a}-{'-'.join(map(str, o.values())) or 'paper'}" for a, o in CASES]
)
@pytest.mark.parametrize("n_rf", [3, 6])
def test_the_hand_written_gradient_is_autograds_bit_for_bit(algo, options, n_rf):
    reference, fast = learners(algo, n_rf, **options)
    batches = synthetic_batches(6, 16, OBS_DIM, (5, n_rf), seed=n_rf)
    # UAVs with no candidate BS: their comm branch falls back to all-valid (ActionLayout.branch_masks)
    for batch in batches:
        batch.mask[:2, 5:] = False
        batch.next_mask[3:5, 5:] = False
    for i in range(60):  # several target copies (every 9 updates) and Adam's bias correction running
        assert torch.equal(reference.update(batches[i % 6]), fast.update(batches[i % 6])), (
            f"loss of update {i}"
        )
    assert_same_learner(reference, fast)


@pytest.mark.parametrize("dueling", ["max", "mean"])
def test_ties_in_the_dueling_baseline_split_its_gradient_as_autograd_does(dueling):
    """With the output layer zeroed every advantage of a branch is equal: the max baseline's gradient is split evenly
    over all valid sub-actions (amax's derivative), the hand-written kernels included."""
    reference, fast = learners("bddqn", 4, dueling=dueling)
    for learner in (reference, fast):
        with torch.no_grad():
            learner.online.streams_out.weight.zero_()
            learner.online.streams_out.bias.zero_()
            learner.target.load_state_dict(learner.online.state_dict())
    batch = synthetic_batches(1, 16, OBS_DIM, (5, 4), seed=1)[0]
    grads = []
    for learner in (reference, fast):
        learner.flat.grad.zero_()
        if learner.autograd:
            learner.loss(batch).backward()
        else:
            dqn_gradient.td_loss_and_gradient(learner, batch)
        grads.append(learner.flat.grad.clone())
    assert torch.equal(*grads)
    # the split is visible: the output bias of every valid comm sub-action gets a share
    n_out = reference.online.streams_out.bias.numel()
    assert torch.count_nonzero(grads[0][-n_out:]) >= 5


def test_both_heads_agree_where_both_apply():
    """The compiled CPU head and the torch head (the one other devices use) give the same output gradient."""
    _, learner = learners("bddqn", 5)
    batch = synthetic_batches(1, 16, OBS_DIM, (5, 5), seed=2)[0]
    net, target = learner.online, learner.target
    with torch.no_grad():
        out, next_out = net.output(net.hidden(batch.obs)), net.output(net.hidden(batch.next_obs))
        eval_out = target.output(target.hidden(batch.next_obs))
        heads = [
            f(learner, batch, out, next_out, eval_out)
            for f in (dqn_gradient._head_cpu, dqn_gradient._head_torch)
        ]
    for a, b in zip(*heads, strict=True):
        assert torch.equal(a, b.expand_as(a))


def test_the_direct_adam_step_is_torch_optims():
    gen = torch.Generator().manual_seed(0)
    start = torch.randn(1000, generator=gen)
    params = [torch.nn.Parameter(start.clone()) for _ in range(2)]
    optimizers = [_adam([p], 1e-3) for p in params]
    for step in range(20):
        grad = torch.randn(1000, generator=gen)
        for p in params:
            p.grad = grad.clone()
        optimizers[0].step()
        _adam_step(optimizers[1])
        assert torch.equal(params[0], params[1]), step
    assert torch.equal(
        optimizers[0].state[params[0]]["exp_avg_sq"], optimizers[1].state[params[1]]["exp_avg_sq"]
    )


@pytest.mark.parametrize("algo", ["bddqn", "bdqn"])
def test_the_stacked_forward_option_is_the_two_products_to_rounding(algo):
    """agent.dqn.stacked_forward: s and s' through the online net as one 2B-row product. Its outputs are the two
    B-row products' to float rounding (bit for bit where the BLAS treats rows independently, which is not assumed),
    and a learner updated with it follows the default one to rounding over 30 updates."""
    reference, _ = learners(algo, 4)
    stacked, _ = learners(algo, 4, stacked_forward=True)
    batches = synthetic_batches(6, 16, OBS_DIM, (5, 4), seed=1)
    weight = stacked.online.output_weight()
    out, next_out, inputs = dqn_gradient._stacked_forward(stacked.online, batches[0], weight)
    net = reference.online
    assert torch.allclose(out, net.output(net.hidden(batches[0].obs), weight), rtol=1e-5, atol=1e-6)
    assert torch.allclose(next_out, net.output(net.hidden(batches[0].next_obs), weight), rtol=1e-5, atol=1e-6)
    assert [x.shape[0] for x in inputs] == [16] * 4 and torch.equal(inputs[0], batches[0].obs)
    reference.autograd = False
    for i in range(30):
        loss_a, loss_b = reference.update(batches[i % 6]), stacked.update(batches[i % 6])
        assert torch.allclose(loss_a, loss_b, rtol=1e-4, atol=1e-6), f"loss of update {i}"
    assert torch.allclose(reference.flat, stacked.flat, rtol=1e-4, atol=1e-5)
