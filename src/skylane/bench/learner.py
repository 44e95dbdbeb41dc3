"""Learner speed for ``skylane bench``: gradient steps per second at the paper's sizes, on one thread."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from skylane.agents.learner import Batch, Learner
from skylane.config import AgentConfig

__all__ = ["measure_learner", "synthetic_batches"]


def synthetic_batches(
    n: int, batch_size: int, obs_dim: int, action_dims: tuple[int, int], seed: int = 0
) -> list[Batch]:
    """``n`` random minibatches shaped like skylane's replay: about 4 of n_rf candidates valid, 2% terminated."""
    rng = np.random.default_rng(seed)
    n_tran, n_tele = action_dims

    def one() -> Batch:
        def mask() -> np.ndarray:
            m = np.ones((batch_size, n_tran + n_tele), bool)
            m[:, n_tran:] = np.arange(n_tele) < rng.integers(1, n_tele + 1, size=(batch_size, 1))
            return m

        m = mask()
        tele = np.minimum(rng.integers(0, n_tele, batch_size), m[:, n_tran:].sum(1) - 1)
        arrays = (
            rng.uniform(-1, 1, (batch_size, obs_dim)).astype(np.float32),
            m,
            np.stack([rng.integers(0, n_tran, batch_size), tele], 1),
            rng.random(batch_size).astype(np.float32),
            rng.random(batch_size).astype(np.float32),
            rng.uniform(-1, 1, (batch_size, obs_dim)).astype(np.float32),
            mask(),
            rng.random(batch_size) < 0.02,
            np.zeros(batch_size, bool),
        )
        return Batch(*(torch.from_numpy(a) for a in arrays))

    return [one() for _ in range(n)]


def measure_learner(
    algo: str = "bddqn",
    batch_size: int = 32,
    updates: int = 2000,
    obs_dim: int | None = None,
    n_rf: int = 5,
    warmup: int = 100,
) -> dict[str, Any]:
    """``{"learner_updates_per_s": ...}``: full updates (target, loss, backward, clip, Adam) of the paper's
    network (2 x 256 trunk, 128-unit streams) on one CPU thread, batch 32 by default.

    ``obs_dim`` defaults to the default scenario's observation size.
    """
    if obs_dim is None:
        from skylane.config import SkylaneConfig
        from skylane.env.observation import observation_size

        obs_dim = observation_size(SkylaneConfig().observation.vehicles_count, n_rf)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)  # as in training (skylane.agents.training)
    try:
        learner = Learner(AgentConfig(algo=algo, batch_size=batch_size), obs_dim, (5, n_rf))
        batches = synthetic_batches(16, batch_size, obs_dim, (5, n_rf))
        for i in range(warmup):
            learner.update(batches[i % len(batches)])
        start = time.perf_counter()
        for i in range(updates):
            learner.update(batches[i % len(batches)])
        elapsed = time.perf_counter() - start
    finally:
        torch.set_flush_denormal(False)
        torch.set_num_threads(threads)
    return {"learner_updates_per_s": updates / elapsed}
