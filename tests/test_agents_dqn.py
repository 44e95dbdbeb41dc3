"""Hand-computed checks of skylane's branching learner (docs/MODEL.md section 7): one test per pitfall.

The networks here are "constant": every weight zero, so Q depends only on the output biases, which the tests
set to the value V and the advantages A_d written in each comment. All arithmetic is spelled out.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from skylane.agents.dqn import (
    ActionLayout,
    Learner,
    branch_td_loss,
    branching_target,
    dueling_aggregate,
    gather_branches,
    masked_argmax,
)
from skylane.agents.networks import BranchingDuelingNet
from skylane.agents.replay import Batch
from skylane.config import AgentConfig, ConfigError, DQNConfig

T, F = True, False
OBS_DIM = 4
DIMS = (5, 3)  # 5 transport meta-actions, n_rf = 3 candidate BSs: unequal branch sizes


def agent(algo: str = "bddqn", **kw) -> AgentConfig:
    """A small net; ``kw`` are [agent.dqn] hyperparameters."""
    dqn = dataclasses.replace(DQNConfig(), hidden=(8, 8), value_hidden=4, advantage_hidden=4, **kw)
    return AgentConfig(algo=algo, dqn=dqn)


def set_constant(net: BranchingDuelingNet, value, *advantages: list[float]) -> None:
    """Zero every weight and hidden bias, so the output layer's bias [V (or V_1, V_2 per branch), A_1..., A_2...]
    is the net's output."""
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.streams_out.bias.copy_(torch.tensor([*values, *[a for adv in advantages for a in adv]]))


def batch(rows: int = 1, terminated=(F,), truncated=(F,), next_comm=(T, T, F), actions=((0, 2),)) -> Batch:
    """Rows with r_tran = 0.5, r_comm = 0.25; s has every action valid, s' masks comm per ``next_comm``."""
    mask = torch.ones(rows, 8, dtype=torch.bool)
    next_mask = torch.tensor([[T] * 5 + list(next_comm)] * rows)
    return Batch(
        obs=torch.zeros(rows, OBS_DIM),
        mask=mask,
        actions=torch.tensor(actions, dtype=torch.int64),
        r_tran=torch.full((rows,), 0.5),
        r_comm=torch.full((rows,), 0.25),
        next_obs=torch.zeros(rows, OBS_DIM),
        next_mask=next_mask,
        terminated=torch.tensor(terminated),
        truncated=torch.tensor(truncated),
    )


def paper_learner(algo: str = "bddqn", **kw) -> Learner:
    """Online: V = 0, A_tran = [0, 1, 0, 0, 0], A_comm = [2, 0, 5]. Target: V = 1, A_tran = [3, 0, 0, 0, 0],
    A_comm = [0, 4, 9]. In s' the comm sub-action 2 is masked (its 5 and 9 are the bait)."""
    learner = Learner(agent(algo=algo, gamma=0.8, **kw), OBS_DIM, DIMS)
    set_constant(learner.online, 0.0, [0, 1, 0, 0, 0], [2, 0, 5])
    if learner.target is not None:
        set_constant(learner.target, 1.0, [3, 0, 0, 0, 0], [0, 4, 9])
    return learner


# --- the building blocks -------------------------------------------------------------------------------


def test_masked_argmax_never_picks_a_masked_sub_action():
    q = torch.tensor([[1.0, 5.0, 2.0], [7.0, 3.0, 3.0]])
    mask = torch.tensor([[T, F, T], [F, T, T]])
    # row 0: 5 is masked -> best valid is 2 (index 2); row 1: 7 masked, tie 3 = 3 -> lowest index 1
    assert masked_argmax(q, mask).tolist() == [2, 1]


@pytest.mark.parametrize(
    ("mode", "expected"),
    [
        # max: baseline = max over valid {1, 3} = 3 -> Q = 1 + [1, 3] - 3 = [-1, 1]   (with the masked 10:
        # [-8, -6])
        ("max", [-1.0, 1.0]),
        # mean: baseline = (1 + 3) / 2 = 2 -> Q = 1 + [1, 3] - 2 = [0, 2]   (with the masked 10: mean 14/3)
        ("mean", [0.0, 2.0]),
    ],
)
def test_masked_sub_actions_do_not_enter_the_dueling_aggregation(mode, expected):
    value = torch.tensor([[1.0]])
    advantage = torch.tensor([[1.0, 10.0, 3.0]])
    mask = torch.tensor([[T, F, T]])
    q = dueling_aggregate(value, advantage, mask, mode)
    assert q[0, [0, 2]].tolist() == pytest.approx(expected)


def test_gather_branches_picks_each_branch_at_its_own_sub_action():
    q = torch.tensor([[[0.0, 1.0, 2.0, 3.0, 4.0], [10.0, 20.0, 30.0, -1.0, -1.0]]])  # comm padded to width 5
    assert gather_branches(q, torch.tensor([[3, 1]])).tolist() == [[3.0, 20.0]]


def test_target_is_the_mean_over_branches_and_stops_only_at_termination():
    next_q = torch.tensor([[2.0, 4.0], [2.0, 4.0]])
    rewards = torch.tensor([1.0, 1.0])
    y = branching_target(rewards, torch.tensor([F, T]), next_q, gamma=0.5)
    # row 0: 1 + 0.5 * (2 + 4) / 2 = 2.5 (a sum over branches would give 1 + 0.5 * 6 = 4); row 1 terminated: 1
    assert y[:, 0].tolist() == pytest.approx([2.5, 1.0])


def test_split_rewards_bootstrap_each_branch_from_its_own_value():
    y = branching_target(
        torch.tensor([[0.5, 0.25]]), torch.tensor([F]), torch.tensor([[2.0, 4.0]]), 0.5, split=True
    )
    # transport: 0.5 + 0.5 * 2 = 1.5; comm: 0.25 + 0.5 * 4 = 2.25
    assert y.tolist() == [[pytest.approx(1.5), pytest.approx(2.25)]]


def test_loss_is_per_branch_mse_averaged_over_branches():
    q_taken = torch.tensor([[1.0, 3.0], [2.0, 2.0]])
    target = torch.tensor([[0.0], [2.0]])
    # branch 0: ((1-0)^2 + (2-2)^2) / 2 = 0.5; branch 1: ((3-0)^2 + 0) / 2 = 4.5; mean over branches = 2.5
    assert branch_td_loss(q_taken, target, "mse").item() == pytest.approx(2.5)
    # Huber (delta 1): branch 0: (0.5 * 1^2 + 0) / 2 = 0.25; branch 1: ((3 - 0.5) + 0) / 2 = 1.25; mean = 0.75
    assert branch_td_loss(q_taken, target, "huber").item() == pytest.approx(0.75)


# --- the learners --------------------------------------------------------------------------------------


def test_bddqn_target_argmax_by_online_net_evaluated_by_target_net():
    learner = paper_learner("bddqn")
    # online a*: transport argmax [0, 1, 0, 0, 0] -> 1; comm argmax of [2, 0, 5] over valid {0, 1} -> 0
    # target Q^- (max dueling): transport 1 + [3, 0, 0, 0, 0] - 3 = [1, -2, -2, -2, -2] -> Q^-(a* = 1) = -2
    #                           comm: baseline max over valid {0, 4} = 4 -> 1 + [0, 4, 9] - 4 = [-3, 1, 6] ->
    # -3 y = (0.5 + 0.25) + 0.8 * (-2 + -3) / 2 = 0.75 - 2.0 = -1.25
    # (masked a* = 2 would give 0.75 + 0.8 * (-2 + 6) / 2 = 2.35; masked 9 in the baseline: 0.75 + 0.8 * -5 =
    # -3.25)
    assert learner.td_target(batch()).item() == pytest.approx(-1.25)


def test_bdqn_has_no_target_net_and_evaluates_with_the_online_net():
    learner = paper_learner("bdqn")
    assert learner.target is None
    # online Q (max dueling): transport [0, 1, 0, 0, 0] - 1 -> Q(a* = 1) = 0; comm [2, 0, 5] - max{2, 0} ->
    # Q(0) = 0 y = 0.75 + 0.8 * (0 + 0) / 2 = 0.75   (with BDDQN's target net it would be -1.25)
    assert learner.td_target(batch()).item() == pytest.approx(0.75)


def test_truncation_bootstraps_and_termination_does_not():
    learner = paper_learner("bddqn")
    y = learner.td_target(batch(2, terminated=(F, T), truncated=(T, F), actions=((0, 2), (0, 2))))
    # row 0 truncated only: bootstraps as above -> -1.25; row 1 terminated: r = 0.75
    assert y[:, 0].tolist() == pytest.approx([-1.25, 0.75])


def test_mean_dueling_target():
    learner = paper_learner("bddqn", dueling="mean")
    # online a*: comm mean over valid {2, 0} = 1 -> Q = [1, -1, .] -> 0; transport -> 1 as before
    # target: transport mean of [3, 0, 0, 0, 0] = 0.6 -> Q^-(1) = 1 + 0 - 0.6 = 0.4
    #         comm mean over valid {0, 4} = 2 -> Q^-(0) = 1 + 0 - 2 = -1
    # y = 0.75 + 0.8 * (0.4 - 1) / 2 = 0.75 - 0.24 = 0.51
    assert learner.td_target(batch()).item() == pytest.approx(0.51)


def test_split_rewards_target_in_the_learner():
    learner = Learner(
        agent(algo="bddqn", gamma=0.8, branch_rewards="split", value_streams="per_branch"), OBS_DIM, DIMS
    )
    # per-branch values: online V = (0, 0), target V = (1, 2); advantages as paper_learner's
    set_constant(learner.online, (0.0, 0.0), [0, 1, 0, 0, 0], [2, 0, 5])
    set_constant(learner.target, (1.0, 2.0), [3, 0, 0, 0, 0], [0, 4, 9])
    # a*: transport 1, comm 0 (2 is masked in s'); Q^-: transport 1 + 0 - 3 = -2, comm 2 + 0 - 4 = -2 (its own V)
    # transport: 0.5 + 0.8 * (-2) = -1.1; comm: 0.25 + 0.8 * (-2) = -1.35
    assert learner.td_target(batch()).tolist() == [[pytest.approx(-1.1), pytest.approx(-1.35)]]


def test_a_comm_branch_with_its_own_discount():
    # branch_gammas [0.8, 0]: the transport branch bootstraps as above, the comm branch learns its reward alone
    learner = Learner(
        agent(
            algo="bddqn",
            gamma=0.8,
            branch_rewards="split",
            value_streams="per_branch",
            branch_gammas=(0.8, 0.0),
        ),
        OBS_DIM,
        DIMS,
    )
    set_constant(learner.online, (0.0, 0.0), [0, 1, 0, 0, 0], [2, 0, 5])
    set_constant(learner.target, (1.0, 2.0), [3, 0, 0, 0, 0], [0, 4, 9])
    # transport: 0.5 + 0.8 * (-2) = -1.1 (as with one gamma); comm: 0.25 + 0 * (-2) = 0.25
    assert learner.td_target(batch()).tolist() == [[pytest.approx(-1.1), pytest.approx(0.25)]]


@pytest.mark.parametrize(
    "options",
    [
        {"branch_gammas": (0.8, 0.0)},
        {"branch_gammas": (0.8,), "branch_rewards": "split", "value_streams": "per_branch"},
    ],
)
def test_branch_discounts_need_split_rewards_and_one_per_branch(options):
    with pytest.raises(ConfigError, match=r"branch_gammas.*'split'"):
        agent(**options)
    with pytest.raises(ValueError, match="need split branch rewards"):
        branching_target(torch.tensor([1.0]), torch.tensor([F]), torch.tensor([[2.0, 4.0]]), (0.8, 0.0))


def test_split_rewards_need_a_value_stream_per_branch():
    with pytest.raises(ConfigError, match="value_streams = 'per_branch'"):
        agent(branch_rewards="split")


def test_per_branch_values_have_their_own_streams():
    net = BranchingDuelingNet(OBS_DIM, (5, 3), (8, 8), 4, 4, per_branch_value=True)
    value, adv = net(torch.zeros(2, OBS_DIM))
    assert value.shape == (2, 2, 1) and adv.shape == (2, 2, 5)
    assert net.trunk_grad_scale == 0.25  # 4 streams into the trunk
    shared = BranchingDuelingNet(OBS_DIM, (5, 3), (8, 8), 4, 4)
    assert shared(torch.zeros(2, OBS_DIM))[0].shape == (2, 1, 1) and shared.trunk_grad_scale == pytest.approx(
        1 / 3
    )


@pytest.mark.parametrize(("loss", "expected"), [("mse", 1.3125), ("huber", 0.578125)])
def test_loss_of_a_tiny_batch(loss, expected):
    learner = paper_learner("bddqn", loss=loss)
    b = batch(2, terminated=(F, T), truncated=(F, F), actions=((0, 2), (0, 2)))
    # Q(s, a) online, every action valid in s: transport [0, 1, 0, 0, 0] - 1 -> Q(0) = -1;
    #   comm [2, 0, 5] - 5 = [-3, -5, 0] -> Q(2) = 0
    # targets: row 0 -1.25, row 1 (terminated) 0.75
    # MSE: transport ((-1 + 1.25)^2 + (-1 - 0.75)^2) / 2 = (0.0625 + 3.0625) / 2 = 1.5625
    #      comm ((0 + 1.25)^2 + (0 - 0.75)^2) / 2 = (1.5625 + 0.5625) / 2 = 1.0625;  mean = 1.3125
    # Huber: transport (0.5 * 0.25^2 + (1.75 - 0.5)) / 2 = (0.03125 + 1.25) / 2 = 0.640625
    #        comm ((1.25 - 0.5) + 0.5 * 0.75^2) / 2 = (0.75 + 0.28125) / 2 = 0.515625;  mean = 0.578125
    assert learner.loss(b).item() == pytest.approx(expected)


def test_ddqn_is_dueling_double_dqn_over_joint_actions():
    learner = Learner(agent(algo="ddqn", gamma=0.8), OBS_DIM, DIMS)
    assert learner.layout.branch_sizes == (15,)
    # joint index = a_tran * 3 + a_comm. Online A: 9 at joint 2 (comm 2, masked in s'), 5 at joint 4 = (1, 1).
    online_adv = [0.0] * 15
    online_adv[2], online_adv[4] = 9.0, 5.0
    target_adv = [0.0] * 15
    target_adv[4], target_adv[5] = 2.0, 7.0  # joint 5 = (1, 2) is masked in s'
    set_constant(learner.online, 0.0, online_adv)
    set_constant(learner.target, 1.0, target_adv)
    # online a* over the 10 valid joints (comm 2 masked) -> joint 4; target Q^- = 1 + 2 - max valid (2) = 1
    # y = 0.75 + 0.8 * 1 = 1.55   (the masked joint 2 or a masked baseline 7 would change it)
    assert learner.td_target(batch()).item() == pytest.approx(1.55)
    # Q(s, a = (0, 2) -> joint 2), all valid: 0 + 9 - 9 = 0; loss = (0 - 1.55)^2 = 2.4025
    assert learner.loss(batch()).item() == pytest.approx(2.4025)


def test_joint_layout_round_trip_and_mask():
    layout = ActionLayout((5, 3), joint=True)
    actions = np.array([[3, 2], [0, 1]])
    joint = layout.to_branches(actions)
    assert joint[:, 0].tolist() == [11, 1]  # 3 * 3 + 2, 0 * 3 + 1
    assert layout.to_env(joint).tolist() == actions.tolist()
    masks = layout.branch_masks(torch.tensor([[T, F, T, T, T, T, T, F]]))
    assert masks.shape == (1, 1, 15)
    # transport 1 masked -> joints 3..5 invalid; comm 2 masked -> joints 2, 5, 8, 11, 14 invalid
    assert torch.nonzero(masks[0, 0]).flatten().tolist() == [0, 1, 6, 7, 9, 10, 12, 13]


def test_a_branch_with_nothing_valid_falls_back_to_all_valid():
    layout = ActionLayout((5, 3))
    masks = layout.branch_masks(torch.tensor([[T, T, T, T, T, F, F, F]]))
    # comm (3 sub-actions, padded to width 5): all 3 valid, the 2 padding entries stay invalid
    assert masks.tolist() == [[[T, T, T, T, T], [T, T, T, F, F]]]


def test_padding_of_the_narrower_branch_is_masked():
    layout = ActionLayout((5, 3))
    masks = layout.branch_masks(torch.tensor([[T, F, T, T, T, F, T, T]]))
    assert masks.tolist() == [[[T, F, T, T, T], [F, T, T, F, F]]]


def test_trunk_gradient_is_scaled_by_one_over_d_plus_one():
    learner = Learner(agent(grad_clip=1e6), OBS_DIM, DIMS, seed=3)
    assert learner.online.trunk_grad_scale == pytest.approx(1 / 3)  # D = 2 branches + the value stream
    b = batch()
    b.obs = torch.linspace(-1, 1, OBS_DIM)[None]
    learner.loss(b).backward()
    plain = {name: p.grad.clone() for name, p in learner.online.named_parameters()}
    learner.update(b)  # the gradients stay in .grad after the step
    for name, p in learner.online.named_parameters():
        scale = 1 / 3 if name.startswith("trunk.") else 1.0  # the streams themselves are not rescaled
        torch.testing.assert_close(p.grad, plain[name] * scale, msg=name)
    assert plain["trunk.0.weight"].abs().sum() > 0


def test_fused_streams_are_block_diagonal():
    net = BranchingDuelingNet(OBS_DIM, DIMS, hidden=(8,), value_hidden=4, advantage_hidden=4)
    w = net.streams_out.weight.detach()
    # value rows 0..3 feed only column 0; transport rows 4..7 only columns 1..5; comm rows 8..11 only 6..8
    assert torch.count_nonzero(w[:4, 1:]) == 0 and torch.count_nonzero(w[4:8, :1]) == 0
    assert torch.count_nonzero(w[4:8, 6:]) == 0 and torch.count_nonzero(w[8:, :6]) == 0
    value, advantages = net(torch.randn(3, OBS_DIM))
    assert value.shape == (3, 1, 1) and advantages.shape == (3, 2, 5)  # comm padded from 3 to 5
    torch.testing.assert_close(advantages[:, 1, 3:], advantages[:, 1, 2:3].expand(3, 2))


def test_update_clips_the_gradient_norm_and_copies_the_target():
    learner = Learner(agent(algo="bddqn", grad_clip=1e-3, target_update=2, lr=1e-2), OBS_DIM, DIMS, seed=1)
    b = batch()
    b.obs = torch.randn(1, OBS_DIM)
    learner.update(b)
    norm = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in learner.online.parameters()]))
    assert norm.item() <= 1e-3 * (1 + 1e-4)
    online, target = learner.online.trunk[0].weight, learner.target.trunk[0].weight
    assert not torch.equal(online, target)  # one step: the target still holds the initial weights
    learner.update(b)
    assert torch.equal(online, target)  # step 2 = target_update: hard copy


def test_same_seed_same_learner_bit_for_bit():
    a, b = (Learner(agent(), OBS_DIM, DIMS, seed=7) for _ in range(2))
    c = Learner(agent(), OBS_DIM, DIMS, seed=8)
    state = torch.get_rng_state()
    x = batch()
    x.obs = torch.linspace(-1, 1, OBS_DIM)[None]
    for learner in (a, b):
        for _ in range(3):
            learner.update(x)
    assert torch.equal(torch.get_rng_state(), state)  # the global torch generator is left alone
    for pa, pb in zip(a.online.parameters(), b.online.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert not torch.equal(a.online.trunk[0].weight, c.online.trunk[0].weight)


def test_ddqn_refuses_split_rewards_at_load_time():
    with pytest.raises(ConfigError, match=r"'algo' = 'ddqn'.*bdqn or bddqn"):
        agent(algo="ddqn", branch_rewards="split", value_streams="per_branch")


@pytest.mark.parametrize(
    "algo, options",
    [
        ("bddqn", {}),
        ("bdqn", {}),
        ("ddqn", {}),
        ("bddqn", {"dueling": "mean"}),
        ("bddqn", {"value_streams": "per_branch", "branch_rewards": "split"}),
    ],
)
def test_numpy_greedy_is_the_torch_greedy_bit_for_bit(algo, options):
    """DQN.act's greedy path (Learner.greedy_numpy, the compiled greedy_rows after torch's matrix products) against
    Learner.greedy, on the paper's network: the same sub-actions on random observations and masks (UAVs without a
    candidate BS among them), on near ties (the observations rounded, so that Q-values coincide) and on exact ties
    (all advantages equal: the lowest valid index wins in both)."""
    config = AgentConfig(algo=algo, dqn=dataclasses.replace(DQNConfig(), **options))
    learner = Learner(config, 53, (5, 5), seed=3)
    layout, net = learner.layout, learner.online
    rng = np.random.default_rng(0)
    for rows in (1, 5, 64, 512):
        obs = rng.normal(0, 2, (rows, 53)).astype(np.float32)
        if rows == 512:
            obs = np.round(obs, 1) * (rng.random((rows, 1)) < 0.5)
        env_mask = rng.random((rows, 10)) < 0.6
        masks = layout.branch_masks(env_mask)
        assert np.array_equal(masks, layout.branch_masks(torch.from_numpy(env_mask)).numpy())
        torch_actions = learner.greedy(torch.from_numpy(obs), torch.from_numpy(masks)).numpy()
        assert np.array_equal(learner.greedy_numpy(obs, masks), torch_actions)
    set_constant(net, [0.5] * net.n_values, [1.0] * (net.streams_out.bias.shape[0] - net.n_values))
    masks = layout.branch_masks(np.ones((3, 10), bool) & (np.arange(10) % 3 != 0))
    tied = learner.greedy_numpy(np.zeros((3, 53), np.float32), masks)
    assert np.array_equal(tied, learner.greedy(torch.zeros(3, 53), torch.from_numpy(masks)).numpy())
    assert np.array_equal(tied, masks.argmax(axis=-1))  # the lowest valid index
