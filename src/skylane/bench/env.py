"""Speed of the environment: batched agent-steps/s, single-env agent-steps/s through PettingZoo, memory per env."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np

from skylane.baselines import make_policy
from skylane.config import SkylaneConfig


def measure_batched(
    n_envs: int = 1024, slots: int = 200, config: SkylaneConfig | None = None
) -> dict[str, float]:
    """Agent-steps/s of the batched core with random actions, resets included (one thread)."""
    from skylane.env.core import AerialHighwayCore

    core = AerialHighwayCore(config, n_envs=n_envs)
    policy = make_policy("random", seed=0)
    _obs, mask = core.reset(seed=0)
    for _ in range(3):  # compile and warm the caches
        mask = core.step(policy.act(core, None, mask)[0]).mask
    flying = 0
    start = time.perf_counter()
    for _ in range(slots):
        res = core.step(policy.act(core, None, mask)[0])
        mask = res.mask
        flying += int(res.acted.sum())
    wall = time.perf_counter() - start
    return {
        "batched_agent_steps_per_s": slots * n_envs * core.n_uavs / wall,
        "batched_flying_agent_steps_per_s": flying / wall,
    }


def measure_single(slots: int = 4000, config: SkylaneConfig | None = None) -> dict[str, float]:
    """Agent-steps/s of one env driven through the PettingZoo ParallelEnv view with random valid actions (a
    uniform meta-action, a uniform unmasked candidate index), resets included.

    One draw per slot, as the highway-env loop of benchmarks/vs_highway_env.py: drawing per agent with NumPy
    cost a fifth of the view's own time, which this measures."""
    from skylane.env.parallel import AerialHighwayParallelEnv

    env = AerialHighwayParallelEnv(config)
    rng = np.random.default_rng(0)
    infos = env.reset(seed=0)[1]

    def run(n: int) -> int:
        nonlocal infos
        steps = 0
        for _ in range(n):
            if not env.agents:
                infos = env.reset()[1]
            actions = {}
            for agent, (u_meta, u_comm) in zip(env.agents, rng.random((len(env.agents), 2)).tolist()):
                comm = [i for i, ok in enumerate(infos[agent]["action_mask"][1].tolist()) if ok]
                actions[agent] = (int(u_meta * 5), comm[int(u_comm * len(comm))] if comm else 0)
            steps += len(actions)
            infos = env.step(actions)[4]
        return steps

    # an episode and a reset before the clock starts: the first steps compile the single env's kernels (or load
    # them from numba's cache); on a fresh install the 4 000 timed slots measured 1 256 agent-steps/s, 57 000 warm
    run(env.config.episode.duration + 1)
    start = time.perf_counter()
    steps = run(slots)
    wall = time.perf_counter() - start
    return {"single_agent_steps_per_s": steps / wall}


def measure_memory(n_envs: int = 1024, config: SkylaneConfig | None = None) -> dict[str, float]:
    """Peak Python-heap bytes of a reset batched core and one step, per env copy, in MB."""
    from skylane.env.core import AerialHighwayCore

    AerialHighwayCore(config, n_envs=1).reset(0)  # compile outside the measurement
    tracemalloc.start()
    core = AerialHighwayCore(config, n_envs=n_envs)
    _, mask = core.reset(seed=0)
    core.step(make_policy("random", seed=0).act(core, None, mask)[0])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"memory_mb_per_env": peak / n_envs / 1e6}
