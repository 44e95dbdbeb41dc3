"""skylane's replay ring buffer and per-branch epsilon-greedy exploration."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from skylane.agents.exploration import epsilon_greedy, linear_epsilon, random_valid
from skylane.agents.replay import ReplayBuffer


def rows(start: int, n: int, obs_dim: int = 3, mask_dim: int = 4) -> tuple[np.ndarray, ...]:
    """n transitions whose every field encodes its row number (start, start + 1, ...)."""
    k = np.arange(start, start + n)
    return (
        np.repeat(k[:, None], obs_dim, 1).astype(np.float32),
        np.ones((n, mask_dim), bool),
        np.stack([k % 5, k % 3], 1),
        k.astype(np.float32),
        -k.astype(np.float32),
        np.repeat(k[:, None] + 0.5, obs_dim, 1).astype(np.float32),
        np.ones((n, mask_dim), bool),
        k % 2 == 0,
        k % 2 == 1,
    )


def test_ring_buffer_overwrites_the_oldest():
    buf = ReplayBuffer(5, 3, 4, seed=0)
    buf.add(*rows(0, 3))
    buf.add(*rows(3, 4))  # 7 rows into 5 slots: rows 0 and 1 are gone
    assert len(buf) == 5 and buf.pos == 2
    assert sorted(buf.r_tran.tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    # row 5 went to slot (3 + 2) % 5 = 0, row 6 to slot 1
    assert buf.r_tran[:2].tolist() == [5.0, 6.0] and buf.truncated[0] and not buf.truncated[1]


def test_sample_is_uniform_seeded_and_consistent():
    buf = ReplayBuffer(100, 3, 4, seed=42)
    buf.add(*rows(0, 10))
    batch = buf.sample(4000)
    k = batch.r_tran.long()
    # every field of a sampled row comes from the same transition
    assert torch.equal(batch.obs[:, 0].long(), k) and torch.equal(batch.r_comm, -batch.r_tran)
    assert torch.equal(batch.actions[:, 0], k % 5) and torch.equal(batch.terminated, k % 2 == 0)
    counts = np.bincount(k.numpy(), minlength=10)
    assert counts.min() > 320 and counts.max() < 480  # 400 expected per row (binomial sd ~19)
    again = ReplayBuffer(100, 3, 4, seed=42)
    again.add(*rows(0, 10))
    assert torch.equal(again.sample(4000).r_tran, batch.r_tran)


def test_state_dict_round_trip_continues_the_same_samples():
    buf = ReplayBuffer(8, 3, 4, seed=1)
    buf.add(*rows(0, 11))
    buf.sample(3)
    state = buf.state_dict()
    restored = ReplayBuffer(8, 3, 4, seed=999)
    restored.load_state_dict(state)
    assert (restored.pos, len(restored)) == (buf.pos, len(buf))
    assert torch.equal(restored.sample(16).obs, buf.sample(16).obs)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(9, 3, 4).load_state_dict(state)


def test_linear_epsilon():
    # 100 steps, decay over the first 30: at step 15 halfway, 1 + (0.05 - 1) * 0.5 = 0.525
    assert linear_epsilon(0, 100, 1.0, 0.05, 0.3) == 1.0
    assert linear_epsilon(15, 100, 1.0, 0.05, 0.3) == pytest.approx(0.525)
    assert linear_epsilon(30, 100, 1.0, 0.05, 0.3) == pytest.approx(0.05)
    assert linear_epsilon(90, 100, 1.0, 0.05, 0.3) == pytest.approx(0.05)


def test_random_sub_actions_only_among_unmasked():
    rng = np.random.default_rng(0)
    mask = np.zeros((3000, 5), bool)
    mask[:1000, [1, 3]] = True
    mask[1000:2000, 4] = True
    # rows 2000.. have nothing valid: sub-action 0
    picks = random_valid(mask, rng)
    assert set(picks[:1000].tolist()) == {1, 3} and abs((picks[:1000] == 1).mean() - 0.5) < 0.06
    assert set(picks[1000:2000].tolist()) == {4}
    assert set(picks[2000:].tolist()) == {0}


def test_each_branch_explores_on_its_own_coin():
    rng = np.random.default_rng(3)
    n = 20_000
    greedy = np.zeros((n, 2), np.int64)
    # sub-action 0 (the greedy one) is masked, so an explored entry is exactly one that is not 0
    masks = np.tile([[False, True, True, True, True], [False, True, True, False, False]], (n, 1, 1))
    explored = epsilon_greedy(greedy, masks, 0.5, rng) != 0
    p0, p1, both = explored[:, 0].mean(), explored[:, 1].mean(), (explored[:, 0] & explored[:, 1]).mean()
    # independent coins: P(each) = 0.5, P(both) = 0.25 (one shared coin would give P(both) = 0.5)
    assert abs(p0 - 0.5) < 0.02 and abs(p1 - 0.5) < 0.02 and abs(both - 0.25) < 0.02
    assert np.array_equal(epsilon_greedy(greedy, masks, 0.0, rng), greedy)


def test_exploration_draws_do_not_depend_on_epsilon():
    masks = np.ones((6, 2, 5), bool)
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    epsilon_greedy(np.zeros((6, 2), np.int64), masks, 0.0, a)
    epsilon_greedy(np.zeros((6, 2), np.int64), masks, 1.0, b)
    assert a.random() == b.random()


@pytest.mark.parametrize("epsilon", [0.0, 0.3, 1.0])
def test_compiled_exploration_is_the_numpy_formula(epsilon):
    """epsilon_greedy's compiled pass against its NumPy statement (coins, then each branch's uniforms, the k-th valid
    sub-action by _kth_valid), on random masks with rows that have no valid sub-action."""
    from skylane.agents.exploration import _kth_valid

    masks = np.random.default_rng(1).random((300, 2, 7)) < 0.4
    greedy = np.random.default_rng(2).integers(0, 7, (300, 2))
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    draws = a.random(2 * 300 * 2)
    explore = draws[:600].reshape(300, 2) < epsilon
    expected = np.where(explore, _kth_valid(masks, draws[600:].reshape(2, 300).T), greedy)
    assert np.array_equal(epsilon_greedy(greedy, masks, epsilon, b), expected)
    assert a.random() == b.random()
