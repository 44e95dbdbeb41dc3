"""Per-UAV rewards, Eqs. 13-14 of the paper with docs/MODEL.md section 6's normalisation (both in [0, 1])."""

from __future__ import annotations

import numpy as np


def transport_reward(
    speed: np.ndarray, collided: np.ndarray, v_min: float, v_max: float, w1: float, w2: float
) -> np.ndarray:
    """Eq. 13: r_tran = lmap(w1 clip((|v| - v_min) / (v_max - v_min), 0, 1) - w2 delta, [-w2, w1], [0, 1]).

    The map to [0, 1] keeps rewards non-negative, as the paper requires (a negative reward would teach a UAV to end its
    episode early by crashing), the way highway-env normalises its own reward.
    """
    span = max(v_max - v_min, 1e-12)
    scaled = np.clip((np.abs(speed) - v_min) / span, 0.0, 1.0)
    raw = w1 * scaled - w2 * collided
    return ((raw + w2) / (w1 + w2)).astype(np.float32)


def comm_reward(
    norm_rate: np.ndarray, ho_probability: np.ndarray, connected: np.ndarray, w3: float
) -> np.ndarray:
    """Eq. 14: r_tele = w3 R~_{i0 k} (1 - min(1, xi_k)); 0 when disconnected (an outage)."""
    r = w3 * norm_rate * (1.0 - np.minimum(1.0, ho_probability))
    return np.where(connected, r, 0.0).astype(np.float32)


def comm_reward_per_event(
    norm_rate: np.ndarray, handover: np.ndarray, connected: np.ndarray, w3: float, penalty: float
) -> np.ndarray:
    """reward.handover_cost = "per_event" (not the paper's): r_tele = w3 R~_{i0 k} (1 - c eta_k(t)), 0 when
    disconnected; a handover costs c R~ once, in its own slot, instead of Eq. 14's 1 / t in every later slot.

    The discounted cost of one handover made at slot t0, R~ about constant, 40-slot episodes: Eq. 14 takes R~ / t
    from every later slot t, R~ sum_k gamma^k / (t0 + k): with gamma = 0.8, 0.66 R~ at t0 = 5, 0.38 R~ at t0 = 10,
    0.14 R~ at t0 = 30 (with gamma = 0.99: 1.97, 1.30, 0.30 R~), so it fades over the episode, while a better BS
    earns its gain for the rest of it (about 5x per slot at gamma = 0.8): at t0 = 10 a handover pays from a 8 % better
    R~ on, about 0.3 dB. per_event charges c R~ at every t0 (0.5 R~ with the default c = 0.5).
    """
    r = w3 * norm_rate * (1.0 - penalty * handover)
    return np.where(connected, r, 0.0).astype(np.float32)
