"""Event A3 as TS 38.331 runs it (skylane.baselines.A3Policy, docs/MODEL.md section 7.8): the layer-3 filter, the
offset and the time-to-trigger; against the rule of before these options, against a reference written from the TS
text here, and (marked ``reference``) against HandoverLab 2.8's A3 functions, on the same SIR traces."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from skylane import baselines
from skylane.association.candidates import NO_BS
from skylane.baselines import A3Policy, RulePolicy, l3_filter, make_policy, ttt_slots
from skylane.config import ConfigError, SkylaneConfig, load_config, with_overrides
from skylane.env.core import AerialHighwayCore
from skylane.experiments.grid import Cell
from skylane.paper.budget import PAPER as FULL

CELLS = Path(__file__).parents[1] / "docs" / "results" / "full" / "cells"
OFFSETS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
TTT_SLOTS = (0, 1, 2, 3)
KS = (0, 1, 4, 8)


# ------------------------------------------------------------------------------------------- the rule of before
@dataclass
class LegacyA3(RulePolicy):
    """skylane's A3Policy.comm as it was before the L3 filter and 3GPP's time-to-trigger (commit 3c3ea90), kept
    verbatim: the strongest vacant candidate must beat the serving BS by ``hysteresis_db`` for ``time_to_trigger``
    slots in a row."""

    association: str = "a3"
    hysteresis_db: float = 3.0
    time_to_trigger: int = 1
    _count: np.ndarray | None = None
    _target: np.ndarray | None = None

    def comm(self, state, mask, quota):
        shape = state.serving.shape
        if self._count is None or self._count.shape != shape:
            self._count = np.zeros(shape, dtype=np.int64)
            self._target = np.full(shape, NO_BS, dtype=np.int64)
        fresh = state.slot == 0
        self._count[fresh] = 0
        self._target[fresh] = NO_BS
        sir = baselines._candidate_values(state, state.sir_db)
        vacant = baselines._vacant(state, quota)
        best = baselines.strongest_vacant(state, quota)
        best_bs = np.take_along_axis(state.cand, best[..., None], axis=2)[..., 0]
        best_sir = np.take_along_axis(sir, best[..., None], axis=2)[..., 0]
        serving_slot = baselines._serving_slot(state)
        has_serving = serving_slot.any(axis=2)
        serving_sir = np.where(serving_slot, sir, -np.inf).max(axis=2)
        entering = has_serving & (best_bs != state.serving) & (best_sir > serving_sir + self.hysteresis_db)
        same = entering & (best_bs == self._target)
        self._count = np.where(entering, np.where(same, self._count + 1, 1), 0)
        self._target = np.where(entering, best_bs, NO_BS)
        trigger = self._count >= self.time_to_trigger
        stay = np.argmax(serving_slot & vacant, axis=2)
        choice = np.where(has_serving & ~trigger, stay, best)
        self._count[trigger] = 0
        return choice


@pytest.mark.parametrize("quota", [5, 2])
def test_the_defaults_and_ttt_0_are_the_rule_of_before(quota):
    # flown in the env (episodes end and restart, a tight quota makes vacancy act): at TTT 0 and k = 0 the new rule
    # takes the old rule's action in every slot, at every offset the old rule was run with
    cfg = with_overrides(SkylaneConfig(), {"association.quota": quota, "episode.duration": 20, "bs.n_bs": 25})
    compared = handovers = 0
    for offset in (0.0, 1.0, 3.0, 6.0):
        core = AerialHighwayCore(cfg, n_envs=4)
        core.reset(seed=int(offset) + quota)
        new = A3Policy(transport="vmax", offset_db=offset) if offset != 3.0 else make_policy("a3@vmax", cfg)
        old = LegacyA3(transport="vmax", hysteresis_db=offset)
        for _ in range(50):  # two and a half episodes
            mask = core.action_mask()
            ours, autopilot = new.act(core, None, mask)
            theirs, _ = old.act(core, None, mask)
            np.testing.assert_array_equal(ours, theirs)
            compared += int(core.flying.sum())
            handovers += int(core.step(ours, autopilot).handover.sum())
    assert compared > 3000 and handovers > 50


# ------------------------------------------------------------------------------------------------- the parts
def test_l3_filter_is_ts_38_331_5_5_3_2():
    rng = np.random.default_rng(0)
    m = rng.normal(-5.0, 4.0, size=(6, 3))
    # k = 0: no filtering, bit for bit
    np.testing.assert_array_equal(l3_filter(np.full(3, 99.0), m[1], 0), m[1])
    # k = 4: a = 1/2; unrolled, F_n = sum_j a (1 - a)^(n - j) M_j + (1 - a)^n M_1 (F_0 = M_1)
    f = m[0]
    for n in range(1, 6):
        f = l3_filter(f, m[n], 4)
    a = 0.5
    unrolled = (1 - a) ** 5 * m[0] + sum(a * (1 - a) ** (5 - j) * m[j] for j in range(1, 6))
    np.testing.assert_allclose(f, unrolled, rtol=0, atol=1e-12)
    # k = 8: a = 1/4; a constant input is a fixed point
    np.testing.assert_array_equal(l3_filter(np.full(3, -2.5), np.full(3, -2.5), 8), np.full(3, -2.5))
    assert l3_filter(np.zeros(1), np.ones(1), 8)[0] == 0.25


def test_ttt_slots_hold_the_condition_at_least_ttt():
    assert [ttt_slots(t, 1.0) for t in (0.0, 0.04, 0.5, 1.0, 1.5, 2.0, 3.0)] == [1, 2, 2, 2, 3, 3, 4]
    assert (
        ttt_slots(1.0, 1 / 3) == 4
    )  # three slots of 1/3 s: held for 1 s at the fourth, not 1 s + a rounding
    assert ttt_slots(0.32, 0.5) == 2


def test_make_policy_reads_the_a3_options():
    cfg = with_overrides(
        SkylaneConfig(),
        {
            "association.a3_offset_db": 4.5,
            "association.a3_ttt_s": 1.0,
            "association.a3_filter_k": 8,
            "episode.policy_frequency": 3,
        },
    )
    policy = make_policy("a3@vmax", cfg)
    assert (policy.offset_db, policy.ttt_s, policy.filter_k, policy.slot_s) == (4.5, 1.0, 8, 1 / 3)
    assert policy.n_slots == 4 and policy.transport == "vmax"
    default = make_policy("a3")
    assert (default.offset_db, default.ttt_s, default.filter_k, default.n_slots) == (3.0, 0.0, 0, 1)


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("a3_offset_db", 31.0, r"\[-15.0, 30.0\]"),
        ("a3_ttt_s", -0.1, r"\[0.0, 60.0\]"),
        ("a3_filter_k", 10, "one of 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 13, 15, 17, 19"),
        ("a3_filter_k", 4.0, "an integer"),
    ],
)
def test_bad_a3_options_name_field_value_and_range(field, value, allowed):
    with pytest.raises(ConfigError, match=allowed) as err:
        with_overrides(SkylaneConfig(), {f"association.{field}": value})
    assert err.value.field == f"association.{field}" and err.value.value == value


def test_a3_options_load_from_toml(tmp_path):
    path = tmp_path / "a3.toml"
    path.write_text("[association]\na3_offset_db = 2\na3_ttt_s = 0.5\na3_filter_k = 4\n")
    assoc = load_config(path).association
    assert (assoc.a3_offset_db, assoc.a3_ttt_s, assoc.a3_filter_k) == (2.0, 0.5, 4)
    path.write_text("[association]\na3_filter_k = 10\n")
    with pytest.raises(ConfigError, match=r"association\.a3_filter_k' = 10 is invalid"):
        load_config(path)


def test_committed_a3_cells_keep_their_keys():
    # a cell key hashes the config's identity (options at their defaults left out): the a3 options at their
    # defaults leave the committed a3 cells' keys as they were (the folder names of docs/results/full's cells, kept
    # as a fixture; the cells themselves are in git history behind the study's manifest.json)
    folders = json.loads((Path(__file__).parent / "fixtures" / "results" / "cell_folders.json").read_text())
    committed = [f for f in folders["full"] if f.startswith("a3-")]
    assert len(committed) == 25  # 5 BS counts x 5 seeds at v = 10 (a3@vmax's cells are named apart)
    assert "a3_offset_db" not in SkylaneConfig().identity_dict()["association"]
    made = {}
    for folder in committed:
        _, speed, bs, seed, _ = folder.split("-")
        cell = Cell(
            "a3", float(speed[1:]), int(bs[2:]), int(seed[1:]), 0, FULL.eval_episodes, SkylaneConfig()
        )
        made[folder] = f"{cell.label}-{cell.key}"
    assert made == {f: f for f in committed}
    tuned = with_overrides(SkylaneConfig(), {"association.a3_filter_k": 4})
    assert Cell("a3", 10, 15, 0, 0, 64, tuned).key != Cell("a3", 10, 15, 0, 0, 64, SkylaneConfig()).key


def _state(sir_db, serving, cand=None, slot=3):
    """A hand-made core state of one env copy (the fields the A3 rule reads)."""
    sir_db = np.asarray(sir_db, dtype=float)[None]
    n_uavs, n_bs = sir_db.shape[1:]
    cand = np.tile(np.arange(n_bs), (1, n_uavs, 1)) if cand is None else np.asarray(cand)[None]
    serving = np.asarray(serving)[None]
    load = np.array([np.bincount(serving[serving >= 0], minlength=n_bs)])
    return SimpleNamespace(sir_db=sir_db, cand=cand, serving=serving, load=load, slot=np.array([slot]))


def _bs(policy, state, quota=5):
    return np.take_along_axis(state.cand, policy.comm(state, None, quota)[..., None], axis=2)[0, :, 0]


def test_the_filter_delays_a_handover_and_runs_across_one():
    # one UAV, three BSs, k = 4 (a = 1/2): BS 1 jumps from 0 to 8 dB over a serving BS 0 at 4 dB; filtered it
    # reads 0, 4, 6, 7 dB: above 4 + 2.5 dB at the fourth slot (unfiltered: the second). Then it is served by BS 1
    # and its filter goes on
    policy = A3Policy(offset_db=2.5, filter_k=4)
    seen = [_bs(policy, _state([[4.0, 0.0, -9.0]], [0], slot=0))[0]]
    for slot in (1, 2, 3):
        seen.append(_bs(policy, _state([[4.0, 8.0, -9.0]], [0], slot=slot))[0])
    assert seen == [0, 0, 0, 1]
    np.testing.assert_array_equal(policy._filtered[0, 0], [4.0, 7.0, -9.0])
    _bs(policy, _state([[4.0, 8.0, -9.0]], [1], slot=4))  # the handover happened: the filter is not reset
    assert policy._filtered[0, 0, 1] == 7.5
    _bs(policy, _state([[4.0, 8.0, -9.0]], [1], slot=0))  # a new episode: F_0 = M_1
    np.testing.assert_array_equal(policy._filtered[0, 0], [4.0, 8.0, -9.0])


def test_ttt_is_timed_per_candidate_and_reset_by_a_handover():
    # TTT 1 s (two slots): BS 1 enters at slot 1, BS 2 (stronger) at slot 2; BS 1's condition has held for 1 s at
    # slot 2 and it is the only one ready: the handover goes to BS 1 though BS 2 is stronger (TS 38.331 times each
    # cell of cellsTriggeredList on its own); the old rule's single counter would have restarted on BS 2
    policy = A3Policy(offset_db=3.0, ttt_s=1.0)
    assert _bs(policy, _state([[0.0, 1.0, 1.0]], [0], slot=0))[0] == 0
    assert _bs(policy, _state([[0.0, 4.0, 1.0]], [0], slot=1))[0] == 0
    assert _bs(policy, _state([[0.0, 4.0, 6.0]], [0], slot=2))[0] == 1
    # the handover resets the timers: BS 2 beats BS 1 by 3.5 dB from now on and needs two slots again
    assert _bs(policy, _state([[0.0, 4.0, 7.5]], [1], slot=3))[0] == 1
    assert _bs(policy, _state([[0.0, 4.0, 7.5]], [1], slot=4))[0] == 2
    # a full target is not taken while its condition holds; it is once it has room (its timer kept running)
    policy = A3Policy(offset_db=0.0)
    full = _state([[0.0, 4.0], [9.0, 9.0]], [0, 1], slot=1)
    assert list(_bs(policy, full, quota=1)) == [0, 1]
    assert list(_bs(policy, full, quota=2)) == [1, 1]


# --------------------------------------------------------------------------------------- the same SIR traces
@pytest.fixture(scope="module")
def traces():
    """SIR traces of a3@vmax flown on the study's scenario at 15 and 25 BSs (12 episodes each, 40 slots): per
    batch, per slot, every UAV's SIR to every BS [E, U, B], its candidates [E, U, K] and whether it flies [E, U]."""
    out = []
    for n_bs, seed in ((15, 4), (25, 5)):
        cfg = with_overrides(SkylaneConfig(), {"bs.n_bs": n_bs})
        core = AerialHighwayCore(cfg, n_envs=12, autoreset=False)
        core.reset(seed=seed)
        policy, slots = make_policy("a3@vmax", cfg), []
        for _ in range(cfg.episode.duration):
            slots.append((core.sir_db.copy(), core.cand.copy(), core.flying.copy()))
            actions, autopilot = policy.act(core, None, core.action_mask())
            if core.step(actions, autopilot).episode_done.all():
                break
        out.append(slots)
    return out


def replay(decide, slots, n_bs):
    """Each implementation flies the trace closed-loop: its decision (a BS) is its serving BS in the next slot.
    Returns the decisions of the flying UAVs, slot after slot, and how many of them were handovers."""
    n_envs, n_uavs = slots[0][2].shape
    serving = np.full((n_envs, n_uavs), NO_BS)
    decisions, handovers = [], 0
    for t, (sir, cand, flying) in enumerate(slots):
        load = np.stack([np.bincount(s[s >= 0], minlength=n_bs) for s in serving])
        state = SimpleNamespace(sir_db=sir, cand=cand, serving=serving, load=load, slot=np.full(n_envs, t))
        bs = decide(state)
        decisions.append(np.where(flying, bs, NO_BS))
        handovers += int((flying & (serving != NO_BS) & (bs != serving)).sum())
        serving = np.where(flying, bs, NO_BS)
    return np.stack(decisions), handovers


def skylane_a3(offset_db, ttt_s, k, quota):
    policy = A3Policy(offset_db=offset_db, ttt_s=ttt_s, filter_k=k)
    return lambda state: np.take_along_axis(state.cand, policy.comm(state, None, quota)[..., None], axis=2)[
        ..., 0
    ]


class TSReferenceA3:
    """Event A3 written from TS 38.331's text, one UAV and one cell at a time: 5.5.3.2 the layer-3 filter of each
    measured cell (F_0 = M_1; k = 0: none); 5.5.4.4 A3's entering condition Mn - Hys > Mp + Off (Off + Hys =
    ``offset_db``); 5.5.4.1 a cell enters cellsTriggeredList when its condition held for timeToTrigger, measured at
    the slots (its timer stops when it fails once); 5.5.6.1 a handover resets the timers. The network hands over to
    the strongest triggered cell that has room; a UAV without a serving candidate takes the strongest vacant one."""

    def __init__(self, offset_db, ttt_s, k, quota, slot_s=1.0):
        self.offset_db, self.ttt_s, self.k, self.quota, self.slot_s = offset_db, ttt_s, k, quota, slot_s
        self.filtered, self.since, self.serving = {}, {}, {}

    def measure(self, e, u, m):
        """5.5.3.2: F_n = (1 - a) F_(n-1) + a M_n, a = 1/2^(k/4), every cell of the UAV at once."""
        if (e, u) not in self.filtered or self.k == 0:
            self.filtered[e, u] = m.copy()
        else:
            a = 1 / 2 ** (self.k / 4)
            self.filtered[e, u] = (1 - a) * self.filtered[e, u] + a * m
        return self.filtered[e, u]

    def __call__(self, state):
        n_envs, n_uavs, _ = state.sir_db.shape
        out = np.full((n_envs, n_uavs), NO_BS)
        for e in range(n_envs):
            t = int(state.slot[e])
            for u in range(n_uavs):
                if t == 0:  # a new episode: no measurement yet, no timer
                    self.filtered.pop((e, u), None)
                    self.since[e, u] = {}
                F = self.measure(e, u, state.sir_db[e, u])
                p = int(state.serving[e, u])
                if self.serving.get((e, u)) != p:  # 5.5.6.1: a handover resets the timers
                    self.since[e, u] = {}
                self.serving[e, u] = p
                cands = [int(b) for b in state.cand[e, u] if b >= 0]
                room = [b for b in cands if b == p or state.load[e, b] < self.quota]
                if not cands:
                    continue
                if p not in cands:
                    out[e, u] = max(room, key=lambda b: F[b]) if room else cands[0]
                    continue
                # cell -> the slot from which its entering condition has held without a break
                since = self.since[e, u] = {
                    n: self.since[e, u].get(n, t) for n in cands if n != p and F[n] > F[p] + self.offset_db
                }
                triggered = [
                    n for n, t0 in since.items() if (t - t0) * self.slot_s >= self.ttt_s and n in room
                ]
                out[e, u] = max(triggered, key=lambda n: F[n]) if triggered else p
        return out


@pytest.mark.parametrize("k", [0, 4, 8])
def test_skylane_a3_matches_the_ts_reference(traces, k):
    compared = identical = handovers = 0
    for slots, n_bs in zip(traces, (15, 25)):
        for offset in OFFSETS:
            for ttt in (*TTT_SLOTS, 1.5):
                for quota in (5, 2):
                    ours, ho = replay(skylane_a3(offset, float(ttt), k, quota), slots, n_bs)
                    theirs, _ = replay(TSReferenceA3(offset, float(ttt), k, quota), slots, n_bs)
                    flying = ours != NO_BS
                    compared += int(flying.sum())
                    identical += int((ours == theirs)[flying].sum())
                    handovers += ho
                    np.testing.assert_array_equal(
                        ours, theirs, err_msg=f"offset {offset} ttt {ttt} k {k} Q {quota}"
                    )
    assert compared == identical and compared > 100_000 and handovers > 1_000
    print(f"k = {k}: {identical} of {compared} decisions identical ({handovers} handovers)")


# --------------------------------------------------------------------------- HandoverLab 2.8 (`reference` extra)
def handoverlab_a3(offset_db, ttt_s, k, *, engine=True):
    """HandoverLab 2.8's A3 chain (handoverlab.measurement: L3Filter, a3_condition, update_entry_times, and
    ttt_expires_before as its BaselineProcedure.measure uses it, or held_for) on skylane's candidates, one
    measurement per 1 s slot; the target as BaselineProcedure picks it (the ready cell with the largest gap),
    the timers reset at a handover (its on_attach). Candidate cells only; no quota (it has none)."""
    from handoverlab.measurement import (
        INF,
        L3Filter,
        a3_condition,
        held_for,
        ttt_expires_before,
        update_entry_times,
    )

    l3 = L3Filter(k, sample_period_s=1.0, ref_period_s=1.0)
    memory = {}

    def decide(state):
        n_envs, n_uavs, n_bs = state.sir_db.shape
        users = n_envs * n_uavs
        sir, cand = state.sir_db.reshape(users, n_bs), state.cand.reshape(users, -1)
        serving = state.serving.reshape(users)
        t = float(state.slot[0])
        if t == 0:
            f = l3.reset(sir)
            memory["te"] = np.full((users, n_bs), INF)
        else:
            f = l3.update(sir)
        is_cand = np.zeros((users, n_bs), dtype=bool)
        rows, cols = np.nonzero(cand >= 0)
        is_cand[rows, cand[rows, cols]] = True
        srv = np.maximum(serving, 0)
        connected = (serving != NO_BS) & is_cand[np.arange(users), srv]
        gap = f - f[np.arange(users), srv][:, None]
        cond = a3_condition(gap, offset_db, srv, connected) & is_cand
        te = memory["te"]
        te[serving != memory.get("serving", serving)] = INF  # a handover: BaselineProcedure.on_attach
        te = memory["te"] = update_entry_times(te, cond, t)
        memory["serving"] = serving.copy()
        ready = ttt_expires_before(te, ttt_s, t, 1.0) if engine else held_for(te, t, ttt_s) & cond
        target = np.argmax(np.where(ready, gap - offset_db, -INF), axis=1)
        strongest = np.argmax(np.where(is_cand, f, -INF), axis=1)
        bs = np.where(ready.any(axis=1), target, serving)
        bs = np.where(connected, bs, np.where(is_cand.any(axis=1), strongest, NO_BS))
        return bs.reshape(n_envs, n_uavs)

    return decide


@pytest.mark.reference
@pytest.mark.parametrize("k", KS)
def test_skylane_a3_matches_handoverlab(traces, k):
    pytest.importorskip("handoverlab")
    compared = identical = handovers = 0
    # integer TTTs through its engine's ttt_expires_before (a report at the timer's expiry, between two samples if
    # need be); TTTs between two slots through held_for (held at a measurement for at least the TTT), skylane's
    cases = [(ttt, True) for ttt in TTT_SLOTS] + [(0.5, False), (1.5, False)]
    for slots, n_bs in zip(traces, (15, 25)):
        for offset in OFFSETS:
            for ttt, engine in cases:
                ours, ho = replay(skylane_a3(offset, float(ttt), k, quota=5), slots, n_bs)
                theirs, _ = replay(handoverlab_a3(offset, float(ttt), k, engine=engine), slots, n_bs)
                flying = ours != NO_BS
                compared += int(flying.sum())
                identical += int((ours == theirs)[flying].sum())
                handovers += ho
                np.testing.assert_array_equal(ours, theirs, err_msg=f"offset {offset} ttt {ttt} k {k}")
    assert compared == identical and compared > 100_000 and handovers > 1_000
    print(f"k = {k}: {identical} of {compared} decisions identical to HandoverLab's ({handovers} handovers)")
