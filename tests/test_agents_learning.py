"""A short BDDQN training run must beat random flying and association by a clear margin."""

from __future__ import annotations

import pytest

from skylane.agents import evaluate, load_policy, train
from skylane.baselines import make_policy
from skylane.config import SkylaneConfig, with_overrides


@pytest.mark.slow
def test_bddqn_greedy_policy_beats_random(tmp_path):
    # The default scenario and network with 20-slot episodes; 60 episodes = 1 200 env steps and gradient
    # steps. Measured: BDDQN ~21.7 total return per UAV vs ~14.1 for random (random flying collides ~36% of
    # UAVs).
    config = with_overrides(
        SkylaneConfig(),
        {
            "episode.duration": 20,
            "agent.dqn.learning_starts": 200,
            "agent.dqn.target_update": 200,
            "agent.device": "cpu",
        },
    )
    result = train(config, 60, tmp_path, progress=False, tensorboard=False)
    learned = evaluate(config, load_policy(result.checkpoint), 20, seed=1).summary
    random = evaluate(config, make_policy("random", config, seed=1), 20, seed=1).summary
    assert learned["total_return"] > 1.25 * random["total_return"], (learned, random)
    assert learned["transport_return"] > random["transport_return"]
    assert learned["collision_rate"] < random["collision_rate"]
