"""Per-UAV rewards, Eqs. 13-14 of the paper with docs/MODEL.md section 6's normalisation (both in [0, 1]).

The comm reward the learner is given is a registered *handover cost* (``reward.handover_cost``): each is a function
of one slot's :class:`CommSlot` and the reward config, listed in :data:`HANDOVER_COSTS` under a name of
skylane.registry.HANDOVER_COSTS. A new form is one function here plus its name in both. Whatever the learner is
given, the metrics count Eq. 14 (:func:`comm_reward`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from skylane.registry import HANDOVER_COSTS as _NAMES

__all__ = [
    "HANDOVER_COSTS",
    "CommSlot",
    "comm_reward",
    "comm_reward_per_event",
    "learner_comm_reward",
    "transport_reward",
]


def transport_reward(
    speed: np.ndarray, collided: np.ndarray, v_min: float, v_max: float, w1: float, w2: float
) -> np.ndarray:
    """Eq. 13: r_tran = lmap(w1 clip((|v| - v_min) / (v_max - v_min), 0, 1) - w2 delta, [-w2, w1], [0, 1]).

    The map to [0, 1] keeps rewards non-negative, as the paper requires (a negative reward would teach a UAV to end its
    episode early by crashing), the way highway-env normalises its own reward.
    """
    return _transport_reward(speed, collided, v_min, v_max, w1, w2)


def _ufunc(signatures: list[str]) -> Callable[[Callable], np.ufunc]:
    """Compile a scalar function into a NumPy ufunc with these loops (the ufunc itself: the DUFunc that numba wraps
    it in adds a Python-level call, which costs more than the loop on a few UAVs)."""
    return lambda function: nb.vectorize(signatures, cache=True)(function).ufunc


# Eqs. 13 and 14 per UAV, compiled: the env core's slot kernel calls these, and the public functions are ufuncs of
# them (one pass per call: as NumPy expressions they were a dozen operations each, and on the few UAVs of a one-env
# step every operation costs its dispatch). The same IEEE operations in the same order (numba contracts no
# multiply-adds without fastmath), so the rewards are the same to the bit.
@nb.njit(cache=True)
def transport_reward_scalar(speed, collided, v_min, v_max, w1, w2):
    """Eq. 13 of one UAV, float64 (the float32 of :func:`transport_reward` rounds it)."""
    span = max(v_max - v_min, 1e-12)
    scaled = min(max((abs(speed) - v_min) / span, 0.0), 1.0)
    raw = w1 * scaled - w2 * collided
    return (raw + w2) / (w1 + w2)


@nb.njit(cache=True)
def comm_reward_scalar(norm_rate, ho_probability, connected, w3):
    """Eq. 14 of one UAV, float64 (the float32 of :func:`comm_reward` rounds it)."""
    return w3 * norm_rate * (1.0 - min(1.0, ho_probability)) if connected else 0.0


@_ufunc(
    [
        "float32(float64, boolean, float64, float64, float64, float64)",
        "float32(float64, float64, float64, float64, float64, float64)",
    ]
)
def _transport_reward(speed, collided, v_min, v_max, w1, w2):
    return transport_reward_scalar(speed, collided, v_min, v_max, w1, w2)


@_ufunc(["float32(float64, float64, boolean, float64)"])
def _comm_reward(norm_rate, ho_probability, connected, w3):
    return comm_reward_scalar(norm_rate, ho_probability, connected, w3)


def comm_reward(
    norm_rate: np.ndarray, ho_probability: np.ndarray, connected: np.ndarray, w3: float
) -> np.ndarray:
    """Eq. 14: r_comm = w3 R~_{i0 k} (1 - min(1, xi_k)); 0 when disconnected (an outage)."""
    return _comm_reward(norm_rate, ho_probability, connected, w3)


def comm_reward_per_event(
    norm_rate: np.ndarray, handover: np.ndarray, connected: np.ndarray, w3: float, penalty: float
) -> np.ndarray:
    """reward.handover_cost = "per_event" (not the paper's): r_comm = w3 R~_{i0 k} (1 - c eta_k(t)), 0 when
    disconnected; a handover costs c R~ once, in its own slot, instead of Eq. 14's 1 / t in every later slot.

    The discounted cost of one handover made at slot t0, R~ about constant, 40-slot episodes: Eq. 14 takes R~ / t
    from every later slot t, R~ sum_k gamma^k / (t0 + k): with gamma = 0.8, 0.66 R~ at t0 = 5, 0.38 R~ at t0 = 10,
    0.14 R~ at t0 = 30 (with gamma = 0.99: 1.97, 1.30, 0.30 R~), so it fades over the episode, while a better BS
    earns its gain for the rest of it (about 5x per slot at gamma = 0.8): at t0 = 10 a handover pays from a 8 % better
    R~ on, about 0.3 dB. per_event charges c R~ at every t0 (0.5 R~ with the default c = 0.5).
    """
    r = w3 * norm_rate * (1.0 - penalty * handover)
    return np.where(connected, r, 0.0).astype(np.float32)


@dataclass(frozen=True)
class CommSlot:
    """What one slot's comm reward may depend on, per UAV [E, U]."""

    norm_rate: np.ndarray  # R~ of the serving link (docs/MODEL.md section 6)
    connected: np.ndarray  # bool: served (not an outage)
    handover: np.ndarray  # bool: eta_k(t), a handover in this slot
    ho_probability: np.ndarray  # xi_k = H_k / t


# reward.handover_cost -> r_comm of a slot; the names are skylane.registry.HANDOVER_COSTS
HANDOVER_COSTS: dict[str, Callable[[CommSlot, Any], np.ndarray]] = {
    "cumulative": lambda s, cfg: comm_reward(s.norm_rate, s.ho_probability, s.connected, cfg.w3),
    "per_event": lambda s, cfg: comm_reward_per_event(
        s.norm_rate, s.handover, s.connected, cfg.w3, cfg.handover_penalty
    ),
}
if tuple(HANDOVER_COSTS) != _NAMES:
    raise ImportError(
        f"skylane.env.reward.HANDOVER_COSTS {tuple(HANDOVER_COSTS)} != skylane.registry's {_NAMES}"
    )


def learner_comm_reward(slot: CommSlot, reward: Any) -> np.ndarray:
    """The comm reward the learner is given: ``reward.handover_cost``'s form (``reward`` a RewardConfig)."""
    return HANDOVER_COSTS[reward.handover_cost](slot, reward)
