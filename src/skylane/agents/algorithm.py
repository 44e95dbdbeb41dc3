"""The seam between skylane's training loop and its learning algorithms.

The loop (skylane.agents.training) owns the env core and the run's counters; per env step it asks the algorithm
for the actions of every UAV of every env copy (``act``), hands it what the core returned (``observe``) and
lets it make the gradient steps that experience pays for (``update``). Checkpoints hold the algorithm's
``state_dict()`` beside the core's state; evaluation uses its greedy ``policy()``.

An algorithm is one module with two functions, named once in skylane.registry.LEARNERS:

- ``make(config, obs_dim, action_dims, device) -> Algorithm``, seeded from ``config.seed`` only;
- ``load_policy(state, config, device) -> Policy``: the greedy policy of a checkpoint or of a
  :func:`skylane.agents.save_policy` file (``state`` as loaded, ``config`` the one it was trained under).

The DQN family (BDQN, BDDQN, DDQN) is skylane.agents.dqn.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Protocol

import numpy as np
import torch

from skylane.config import SkylaneConfig
from skylane.registry import LEARNERS

__all__ = ["Algorithm", "Policy", "Progress", "algorithm_module", "make_algorithm"]


@dataclass(frozen=True)
class Progress:
    """Where the run stands, for schedules (e.g. exploration): env-copy slots stepped so far, and planned in all
    (the run's planned episodes x the episode duration)."""

    step: int
    horizon: int


class Policy(Protocol):
    """Anything that acts in the batched core: actions int64 [E, U, 2] and an autopilot mask bool [E, U] (the UAVs
    whose transport the core's autopilot flies) or None. Learned greedy policies and skylane.baselines alike."""

    def act(self, core: Any, obs: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]: ...


class Algorithm(Protocol):
    """What the training loop, its checkpoints and evaluation need from a learning algorithm."""

    updates: int  # gradient steps made so far

    @property
    def architecture(self) -> dict[str, Any]:
        """What fixes the parameters' shapes and meaning (checked when a checkpoint is loaded)."""
        ...

    def act(self, obs: np.ndarray, mask: np.ndarray, progress: Progress) -> np.ndarray:
        """Training actions int64 [E, U, 2] for observations [E, U, obs_dim] and action masks [E, U, 5 + n_rf]."""
        ...

    def observe(self, obs: np.ndarray, mask: np.ndarray, actions: np.ndarray, result: Any) -> None:
        """What the core's step returned (a skylane.env.core.StepResult) for ``act``'s actions."""
        ...

    def update(self) -> list[torch.Tensor]:
        """The gradient steps the experience so far pays for; their losses (detached 0-d tensors)."""
        ...

    def log_fields(self) -> dict[str, float]:
        """The algorithm's own columns of metrics.csv for episodes that end now (e.g. ``epsilon``)."""
        ...

    def policy(self) -> Policy:
        """The greedy policy of the current parameters."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Tensors and plain containers only (weights_only-safe), under keys of the algorithm's choosing that do
        not clash with the run's (architecture, config, core, obs, mask, counters)."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


def algorithm_module(name: str) -> ModuleType:
    """The module that implements learner ``name`` (skylane.registry.LEARNERS)."""
    if name not in LEARNERS:
        raise ValueError(f"unknown learner {name!r}: allowed {', '.join(LEARNERS)}")
    return importlib.import_module(LEARNERS[name])


def make_algorithm(
    config: SkylaneConfig, obs_dim: int, action_dims: tuple[int, int], device: str | torch.device = "cpu"
) -> Algorithm:
    """``config.agent.algo``'s algorithm for a core of this observation size and these action dimensions."""
    return algorithm_module(config.agent.algo).make(config, obs_dim, action_dims, device)
