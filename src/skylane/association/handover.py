"""Handover, ping-pong and link-failure accounting (docs/MODEL.md section 4)."""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from skylane.association.candidates import NO_BS


@nb.njit(cache=True)
def _record(old, new, slot, ping_pong_slots, handovers, ping_pongs, link_failures, left_bs, left_slot, eta):
    for e in range(old.shape[0]):
        for k in range(old.shape[1]):
            a, b = old[e, k], new[e, k]
            eta[e, k] = a != NO_BS and b != NO_BS and a != b
            if eta[e, k]:
                handovers[e, k] += 1
                if b == left_bs[e, k] and slot[e] - left_slot[e, k] <= ping_pong_slots:
                    ping_pongs[e, k] += 1
                left_bs[e, k] = a
                left_slot[e, k] = slot[e]
            elif a != NO_BS and b == NO_BS:
                link_failures[e, k] += 1


@nb.njit(cache=True)
def _ho_probability(handovers, slots_elapsed, xi):
    # one compiled pass instead of three NumPy operations: the env asks every slot, for a few UAVs; int / int is
    # NumPy's true division (both operands as float64)
    for e in range(handovers.shape[0]):
        slots = max(slots_elapsed[e], 1)
        for k in range(handovers.shape[1]):
            xi[e, k] = handovers[e, k] / slots


@dataclass
class HandoverBook:
    """Per-UAV counters over [n_envs, n_uavs], reset with each episode of an env copy.

    - a handover eta_k(t, t+1) = 1 when k is served by different BSs in consecutive slots, both connected; the first
      attachment is none;
    - a ping-pong is a handover back to the BS that k left at most ``ping_pong_slots`` slots before;
    - a link failure is a connected UAV losing its link (connected -> disconnected); re-connecting is not a handover.
    """

    handovers: np.ndarray
    ping_pongs: np.ndarray
    link_failures: np.ndarray
    left_bs: np.ndarray  # the BS of k's latest handover's source, -1 if none
    left_slot: np.ndarray  # the slot of that handover

    @classmethod
    def empty(cls, n_envs: int, n_uavs: int) -> HandoverBook:
        z = np.zeros((n_envs, n_uavs), dtype=np.int64)
        return cls(z.copy(), z.copy(), z.copy(), np.full_like(z, NO_BS), np.full_like(z, -(10**9)))

    def reset(self, envs: np.ndarray) -> None:
        self.handovers[envs] = 0
        self.ping_pongs[envs] = 0
        self.link_failures[envs] = 0
        self.left_bs[envs] = NO_BS
        self.left_slot[envs] = -(10**9)

    def record(self, old: np.ndarray, new: np.ndarray, slot: np.ndarray, ping_pong_slots: int) -> np.ndarray:
        """Account the change of serving BS ``old`` -> ``new`` ([E, U]) at ``slot`` ([E]); returns eta [E, U]."""
        eta = np.empty(old.shape, dtype=np.bool_)
        _record(old, new, slot, ping_pong_slots, self.handovers, self.ping_pongs, self.link_failures,
                self.left_bs, self.left_slot, eta)  # fmt: skip
        return eta

    def ho_probability(self, slots_elapsed: np.ndarray) -> np.ndarray:
        """xi_k(t): handovers of k so far / slots elapsed (the paper's HO probability in Eq. 14)."""
        xi = np.empty(self.handovers.shape)
        _ho_probability(self.handovers, slots_elapsed, xi)
        return xi

    def state(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k).copy() for k in self.__dataclass_fields__}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        for k in self.__dataclass_fields__:
            setattr(self, k, np.array(state[k], dtype=np.int64))
