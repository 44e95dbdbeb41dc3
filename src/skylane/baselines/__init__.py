"""Rule-based baselines (SPEC.md section 7): an association rule combined with a transport rule, all batched.

A policy is any object with ``act(core, obs, mask) -> (actions [E, U, 2], autopilot [E, U] or None)``; the learned
agents implement the same interface, so evaluation has one path. The association rules read the candidate lists the
core exposes (``core.cand``: BS indices in the tele action's WR order, -1 padded) with the link budget of the same
geometry (``core.sir_db``, ``core.d3d_m``) and the BS loads (``core.load``).

- ``sdb``: the nearest vacant candidate, IDM/MOBIL autopilot transport (the paper's "shortest distance" benchmark);
- ``max-sir``: the strongest vacant candidate (strongest cell);
- ``a3``: 3GPP event A3: hand over to the strongest candidate only when it beats the serving cell by the hysteresis
  (3 dB) for ``time_to_trigger`` consecutive slots (1);
- ``greedy-wr``: always candidate 0, the best weighted rate of Eq. 11;
- ``random``: a random valid candidate and a random meta-action.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from skylane.association.candidates import NO_BS

__all__ = ["POLICIES", "A3Policy", "RulePolicy", "make_policy"]

IDLE = 1  # highway-env's DiscreteMetaAction IDLE


def _candidate_values(core, table: np.ndarray) -> np.ndarray:
    """``table`` [E, U, B] read at each candidate slot; padding gets NaN."""
    vals = np.take_along_axis(table, np.maximum(core.cand, 0), axis=2)
    return np.where(core.cand != NO_BS, vals, np.nan)


def _vacant(core) -> np.ndarray:
    """[E, U, n_rf]: the candidate could take the UAV (it serves it already, or has room under the quota)."""
    load = np.take_along_axis(core.load[:, None, :].repeat(core.n_uavs, 1), np.maximum(core.cand, 0), axis=2)
    mine = core.cand == core.serving[..., None]
    return (core.cand != NO_BS) & (mine | (load < core.config.association.quota))


def _best_slot(score: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Index of the highest ``score`` among ``ok`` slots; 0 where none is ok (the core then falls back)."""
    s = np.where(ok, score, -np.inf)
    return np.argmax(s, axis=2)


def nearest_vacant(core) -> np.ndarray:
    return _best_slot(-_candidate_values(core, core.d3d_m), _vacant(core))


def strongest_vacant(core) -> np.ndarray:
    return _best_slot(_candidate_values(core, core.sir_db), _vacant(core))


def greedy_wr(core) -> np.ndarray:
    return np.zeros((core.n_envs, core.n_uavs), dtype=np.int64)


@dataclass
class RulePolicy:
    """An association rule with a transport rule ("autopilot": IDM + MOBIL; "idle"; "random")."""

    association: str
    transport: str = "autopilot"
    seed: int = 0
    rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        if self.association not in _ASSOCIATION:
            raise ValueError(
                f"association rule {self.association!r} is unknown: allowed {sorted(_ASSOCIATION)}"
            )
        if self.transport not in ("autopilot", "idle", "random"):
            raise ValueError(f"transport rule {self.transport!r} is unknown: allowed autopilot, idle, random")
        self.rng = np.random.default_rng(self.seed)

    def tele(self, core, mask: np.ndarray) -> np.ndarray:
        if self.association == "random":
            tele_mask = mask[..., 5:]
            u = np.where(tele_mask, self.rng.random(tele_mask.shape), -1.0)
            return np.argmax(u, axis=2)
        return _ASSOCIATION[self.association](core)

    def act(self, core, obs: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        actions = np.empty((core.n_envs, core.n_uavs, 2), dtype=np.int64)
        actions[..., 1] = self.tele(core, mask)
        if self.transport == "random":
            actions[..., 0] = self.rng.integers(0, 5, size=(core.n_envs, core.n_uavs))
        else:
            actions[..., 0] = IDLE
        autopilot = np.ones((core.n_envs, core.n_uavs), dtype=bool) if self.transport == "autopilot" else None
        return actions, autopilot


@dataclass
class A3Policy(RulePolicy):
    """3GPP event A3 (strongest neighbour better than serving + hysteresis for time-to-trigger slots)."""

    association: str = "a3"
    hysteresis_db: float = 3.0
    time_to_trigger: int = 1
    _count: np.ndarray | None = field(default=None, init=False, repr=False)
    _target: np.ndarray | None = field(default=None, init=False, repr=False)

    def tele(self, core, mask: np.ndarray) -> np.ndarray:
        shape = (core.n_envs, core.n_uavs)
        if self._count is None or self._count.shape != shape:
            self._count = np.zeros(shape, dtype=np.int64)
            self._target = np.full(shape, NO_BS, dtype=np.int64)
        fresh = core.slot == 0  # a new episode in that env copy: forget the running triggers
        self._count[fresh] = 0
        self._target[fresh] = NO_BS

        sir = _candidate_values(core, core.sir_db)
        vacant = _vacant(core)
        best = strongest_vacant(core)
        best_bs = np.take_along_axis(core.cand, best[..., None], axis=2)[..., 0]
        best_sir = np.take_along_axis(sir, best[..., None], axis=2)[..., 0]
        serving_slot = core.cand == core.serving[..., None]
        has_serving = serving_slot.any(axis=2)
        serving_sir = np.where(serving_slot, sir, -np.inf).max(axis=2)

        entering = has_serving & (best_bs != core.serving) & (best_sir > serving_sir + self.hysteresis_db)
        same = entering & (best_bs == self._target)
        self._count = np.where(entering, np.where(same, self._count + 1, 1), 0)
        self._target = np.where(entering, best_bs, NO_BS)
        trigger = self._count >= self.time_to_trigger
        stay = np.argmax(serving_slot & vacant, axis=2)
        # no serving cell among the candidates (first attachment, or it fell out): take the strongest
        choice = np.where(has_serving & ~trigger, stay, best)
        self._count[trigger] = 0
        return choice


_ASSOCIATION = {
    "sdb": nearest_vacant,
    "max-sir": strongest_vacant,
    "greedy-wr": greedy_wr,
    "random": None,
    "a3": None,
}

POLICIES = ("sdb", "max-sir", "a3", "greedy-wr", "random")


def make_policy(name: str, config=None, seed: int = 0) -> RulePolicy:
    """The named baseline (``POLICIES``); ``random`` flies random meta-actions, the others use the autopilot."""
    if name == "a3":
        return A3Policy(seed=seed)
    if name == "random":
        return RulePolicy("random", transport="random", seed=seed)
    if name not in POLICIES:
        raise ValueError(f"policy {name!r} is unknown: allowed {', '.join(POLICIES)}")
    return RulePolicy(name, seed=seed)
