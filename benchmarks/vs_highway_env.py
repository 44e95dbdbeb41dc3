"""skylane vs highway-env on the closest equivalent scenario, in one process, one thread.

highway-env: ``highway-v0`` with 5 lanes, 5 controlled vehicles (MultiAgentAction of DiscreteMetaAction,
MultiAgentObservation of Kinematics), no other traffic, 15 Hz physics, 1 Hz policy, 40-step episodes, random actions.
skylane: its default scenario (5 UAVs, 15 BSs, the same physics) through the PettingZoo view (one env) and the batched
core (1024 env copies). Run: ``python benchmarks/vs_highway_env.py [--slots N]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def measure_highway_env(slots: int = 300) -> float:
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers highway-v0)

    env = gym.make(
        "highway-v0",
        config={
            "lanes_count": 5,
            "controlled_vehicles": 5,
            "vehicles_count": 0,
            "duration": 40,
            "simulation_frequency": 15,
            "policy_frequency": 1,
            "action": {"type": "MultiAgentAction", "action_config": {"type": "DiscreteMetaAction"}},
            "observation": {"type": "MultiAgentObservation", "observation_config": {"type": "Kinematics"}},
        },
    )
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps = 0
    start = time.perf_counter()
    for _ in range(slots):
        _, _, terminated, truncated, _ = env.step(tuple(int(a) for a in rng.integers(0, 5, size=5)))
        steps += 5
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--slots", type=int, default=300, help="highway-env policy steps to time")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    from skylane.bench.env import measure_batched, measure_single

    hw = measure_highway_env(args.slots)
    single = measure_single(slots=4000)["single_agent_steps_per_s"]
    batched = measure_batched(n_envs=1024, slots=100)["batched_agent_steps_per_s"]
    print(
        json.dumps(
            {
                "highway_env_agent_steps_per_s": hw,
                "skylane_single_agent_steps_per_s": single,
                "skylane_batched_agent_steps_per_s": batched,
                "single_ratio": single / hw,
                "batched_ratio": batched / hw,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
