"""skylane.oracle: the exact association optimum against brute force, hand-worked cases, the env itself (replaying
the optimal sequence earns exactly the optimum) and every rule baseline (none beats it)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skylane.agents.evaluation import evaluate
from skylane.baselines import POLICIES, make_policy
from skylane.config import SkylaneConfig, with_overrides
from skylane.env.core import AerialHighwayCore
from skylane.oracle import best_association, best_comm_return, fewest_handovers, lookahead_comm_return
from skylane.radio import normalised_rate

REF = 5.0


def _one_uav(cand, sir, flying):
    """[T, K] inputs of one UAV -> the [T, 1, 1, K] layout of the oracle."""
    return (
        np.asarray(cand)[:, None, None],
        np.asarray(sir, float)[:, None, None],
        np.asarray(flying)[:, None, None],
    )


def _score(seq, cand, sir, flying):
    """Eq. 14 summed over an episode for one association sequence, counting handovers as the env does."""
    handovers, prev, ret = 0, -1, 0.0
    for t, b in enumerate(seq):
        if prev >= 0 and b >= 0 and b != prev:
            handovers += 1
        if b >= 0:
            k = list(cand[t]).index(b)
            ret += float(normalised_rate(sir[t][k], REF)) * (1 - min(1.0, handovers / (t + 1)))
        prev = b
    return ret, handovers


def _brute(cand, sir, flying):
    """Every sequence that serves the UAV whenever it has a candidate: (best, its fewest handovers, fewest overall)."""
    options = []
    for t in range(len(cand)):
        c = [b for b in cand[t] if b >= 0] if flying[t] else []
        options.append(c or [-1])
    best, best_h, fewest = -1.0, 0, 10**9
    for seq in itertools.product(*options):
        ret, h = _score(seq, cand, sir, flying)
        fewest = min(fewest, h)
        if ret > best + 1e-12 or (abs(ret - best) <= 1e-12 and h < best_h):
            best, best_h = ret, h
    return best, best_h, fewest


@st.composite
def _case(draw):
    T = draw(st.integers(1, 6))
    K = draw(st.integers(1, 3))
    n_bs = draw(st.integers(K, 5))
    cand = np.full((T, K), -1)
    for t in range(T):
        n = draw(st.integers(0, K))
        cand[t, :n] = draw(st.permutations(range(n_bs)))[:n]
    sir = np.array(draw(st.lists(st.floats(-15, 15), min_size=T * K, max_size=T * K))).reshape(T, K)
    flying = np.array(draw(st.lists(st.booleans(), min_size=T, max_size=T)))
    return cand, sir, flying


@settings(max_examples=300, deadline=None)
@given(_case())
def test_the_oracle_is_the_brute_force_optimum(case):
    cand, sir, flying = case
    best, handovers = best_comm_return(*_one_uav(cand, sir, flying), sir_ref_db=REF)
    fewest = fewest_handovers(_one_uav(cand, sir, flying)[0], _one_uav(cand, sir, flying)[2])
    want, want_h, want_fewest = _brute(cand, sir, flying)
    assert best[0, 0] == pytest.approx(want, abs=1e-12)
    assert handovers[0, 0] == want_h
    assert fewest[0, 0] == want_fewest
    # the sequence it returns earns what it says, with the handovers it says
    seq = best_association(*_one_uav(cand, sir, flying), sir_ref_db=REF)[:, 0, 0]
    assert _score(seq, cand, sir, flying) == (pytest.approx(want, abs=1e-12), want_h)


def _r(sir_db):
    return float(normalised_rate(sir_db, REF))


def test_a_forced_handover():
    # BS 3 is the only candidate of slots 1-2, BS 7 of slot 3: one handover, paid from slot 3 on
    cand = [[3, -1], [3, -1], [7, -1]]
    sir = [[-5.0, 0], [-4.0, 0], [-3.0, 0]]
    best, h = best_comm_return(*_one_uav(cand, sir, [True] * 3), sir_ref_db=REF)
    assert h[0, 0] == 1
    assert best[0, 0] == pytest.approx(_r(-5) + _r(-4) + _r(-3) * (1 - 1 / 3), abs=1e-15)
    assert fewest_handovers(_one_uav(cand, sir, [True] * 3)[0], np.ones((3, 1, 1), bool))[0, 0] == 1


def test_an_outage_costs_the_slot_and_no_handover():
    # slot 2 has no candidate: an outage (reward 0); attaching to another BS after it is no handover
    cand = [[3], [-1], [7]]
    sir = [[-5.0], [0.0], [-3.0]]
    best, h = best_comm_return(*_one_uav(cand, sir, [True] * 3), sir_ref_db=REF)
    assert h[0, 0] == 0
    assert best[0, 0] == pytest.approx(_r(-5) + _r(-3), abs=1e-15)
    # out of the airspace is no better than an outage
    best, _ = best_comm_return(*_one_uav(cand, sir, [True, True, False]), sir_ref_db=REF)
    assert best[0, 0] == pytest.approx(_r(-5), abs=1e-15)


def _ping_pong_case(b_sir_db):
    """BS 1 at -8 dB for 10 slots; BS 2 a candidate only in slot 9, at ``b_sir_db``."""
    cand = [[1, -1]] * 8 + [[1, 2], [1, -1]]
    sir = [[-8.0, 0.0]] * 8 + [[-8.0, b_sir_db], [-8.0, 0.0]]
    return _one_uav(cand, sir, [True] * 10)


def test_a_ping_pong_that_pays():
    # late in the episode a handover costs little (xi = 1/9 at slot 9, 2/10 at slot 10): going to BS 2 for one slot
    # and back earns R(2) 8/9 + R(1) 8/10 against 2 R(1) for staying
    stay = 10 * _r(-8)
    pong = 8 * _r(-8) + _r(5) * (1 - 1 / 9) + _r(-8) * (1 - 2 / 10)
    assert pong > stay
    best, h = best_comm_return(*_ping_pong_case(5.0), sir_ref_db=REF)
    assert h[0, 0] == 2 and best[0, 0] == pytest.approx(pong, abs=1e-14)
    seq = best_association(*_ping_pong_case(5.0), sir_ref_db=REF)[:, 0, 0]
    assert list(seq) == [1] * 8 + [2, 1]


def test_a_ping_pong_that_does_not_pay():
    stay = 10 * _r(-8)
    pong = 8 * _r(-8) + _r(-7.5) * (1 - 1 / 9) + _r(-8) * (1 - 2 / 10)
    assert pong < stay
    best, h = best_comm_return(*_ping_pong_case(-7.5), sir_ref_db=REF)
    assert h[0, 0] == 0 and best[0, 0] == pytest.approx(stay, abs=1e-14)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="flying has shape"):
        best_comm_return(np.zeros((3, 1, 1, 2), int), np.zeros((3, 1, 1, 2)), np.ones((3, 1), bool))
    with pytest.raises(ValueError, match="expected \\[T, E, U, K\\]"):
        fewest_handovers(np.zeros((3, 2), int), np.ones((3,), bool))


def _brute_lookahead(cand, sir, flying, horizon):
    """The receding-horizon planner by enumeration: at each slot every plan of the window from the actual state, the
    best one's first step (ties: fewer handovers in the window, then the first candidate in list order)."""
    T = len(cand)
    options = [([b for b in cand[t] if b >= 0] if flying[t] else []) or [-1] for t in range(T)]
    b, H, total = -1, 0, 0.0
    for t in range(T):
        if options[t] == [-1]:
            b = -1
            continue
        best = None
        for plan in itertools.product(*options[t : min(T, t + horizon + 1)]):
            prev, dh, value = b, 0, 0.0
            for w, c in enumerate(plan, start=t):
                if prev >= 0 and c >= 0 and c != prev:
                    dh += 1
                if c >= 0:
                    value += float(normalised_rate(sir[w][list(cand[w]).index(c)], REF)) * (
                        1 - min(1.0, (H + dh) / (w + 1))
                    )
                prev = c
            key = (value, -dh, -list(cand[t]).index(plan[0]))
            if best is None or key > best[0]:
                best = (key, plan[0])
        c = best[1]
        if b >= 0 and c != b:
            H += 1
        b = c
        total += float(normalised_rate(sir[t][list(cand[t]).index(c)], REF)) * (1 - min(1.0, H / (t + 1)))
    return total, H


@st.composite
def _distinct_case(draw):
    """As ``_case``, with distinct SIRs below the rate's saturation, so that no two plans tie."""
    cand, _, flying = draw(_case())
    T, K = cand.shape
    values = draw(st.lists(st.floats(-15, 4.5), min_size=T * K, max_size=T * K, unique=True))
    return cand, np.array(values).reshape(T, K), flying


@settings(max_examples=200, deadline=None)
@given(_distinct_case(), st.integers(0, 6))
def test_the_lookahead_planner_is_the_brute_force_planner(case, horizon):
    cand, sir, flying = case
    got, handovers = lookahead_comm_return(*_one_uav(cand, sir, flying), horizon=horizon, sir_ref_db=REF)
    want, want_h = _brute_lookahead(cand, sir, flying, horizon)
    assert got[0, 0] == pytest.approx(want, abs=1e-12)
    assert handovers[0, 0] == want_h


@settings(max_examples=100, deadline=None)
@given(_case())
def test_a_planner_that_sees_the_whole_episode_earns_the_optimum(case):
    cand, sir, flying = case
    best, _ = best_comm_return(*_one_uav(cand, sir, flying), sir_ref_db=REF)
    for horizon in (len(cand) - 1, 100):
        got, _ = lookahead_comm_return(*_one_uav(cand, sir, flying), horizon=horizon, sir_ref_db=REF)
        assert got[0, 0] == pytest.approx(best[0, 0], abs=1e-12)
    myopic, _ = lookahead_comm_return(*_one_uav(cand, sir, flying), horizon=0, sir_ref_db=REF)
    assert myopic[0, 0] <= best[0, 0] + 1e-12


def test_the_myopic_planner_takes_a_ping_pong_that_foresight_refuses():
    # slot 9's BS 2 at -7 dB beats BS 1's -8 dB by more than the handover's cost in slot 9 (xi = 1/9), so the myopic
    # planner goes, and is forced back in slot 10 (two handovers, xi = 2/10 there): less than staying. With one slot
    # of foresight the planner sees the return coming and stays, as the optimum does
    case = _ping_pong_case(-7.0)
    stay = 10 * _r(-8)
    pong = 8 * _r(-8) + _r(-7) * (1 - 1 / 9) + _r(-8) * (1 - 2 / 10)
    assert _r(-7) * (1 - 1 / 9) > _r(-8) and pong < stay
    myopic, h0 = lookahead_comm_return(*case, horizon=0, sir_ref_db=REF)
    ahead, h1 = lookahead_comm_return(*case, horizon=1, sir_ref_db=REF)
    assert h0[0, 0] == 2 and myopic[0, 0] == pytest.approx(pong, abs=1e-14)
    assert h1[0, 0] == 0 and ahead[0, 0] == pytest.approx(stay, abs=1e-14)
    with pytest.raises(ValueError, match="horizon = -1 is invalid"):
        lookahead_comm_return(*case, horizon=-1)


def _fly(core, seed, choose):
    """One episode per env copy on the autopilot (its trajectories do not depend on the association); ``choose(t,
    core)`` gives the comm action. Returns the recorded (cand, sir, flying) and the per-UAV comm return."""
    core.reset(seed)
    E, U = core.n_envs, core.n_uavs
    cands, sirs, flyings, ret = [], [], [], np.zeros((E, U))
    done = np.zeros(E, bool)
    t = 0
    while not done.all():
        flying_now = core.flying & ~done[:, None]
        cands.append(core.cand.copy())
        sirs.append(np.take_along_axis(core.sir_db, np.maximum(core.cand, 0), axis=2))
        flyings.append(flying_now)
        actions = np.ones((E, U, 2), dtype=np.int64)
        actions[..., 1] = choose(t, core)
        res = core.step(actions, np.ones((E, U), bool))
        ret += np.where(flying_now, res.r_comm, 0.0)
        done |= res.episode_done
        t += 1
    return (np.stack(cands), np.stack(sirs), np.stack(flyings)), ret


def test_replaying_the_optimal_sequence_in_the_env_earns_the_optimum():
    cfg = with_overrides(SkylaneConfig(), {"episode.duration": 15})
    core = AerialHighwayCore(cfg, n_envs=4)
    sdb = make_policy("sdb")
    (cand, sir, flying), _ = _fly(
        core, 7, lambda t, c: sdb.comm(c.state, c.action_mask(), c.config.association.quota)
    )
    best, _ = best_comm_return(cand, sir, flying)
    seq = best_association(cand, sir, flying)

    def follow(t, c):
        hit = c.cand == seq[t][..., None]
        assert (
            hit.any(axis=2) | (seq[t] < 0) | ~c.flying
        ).all()  # the same trajectories: the BS is a candidate
        return np.argmax(hit, axis=2)

    (cand2, _, _), ret = _fly(core, 7, follow)
    np.testing.assert_array_equal(np.sort(cand2, axis=-1), np.sort(cand, axis=-1))  # the order is WR's
    np.testing.assert_allclose(ret, best, rtol=1e-6)  # the env's rewards are float32


def test_the_myopic_rule_in_the_env_earns_what_the_planner_without_foresight_earns():
    # the env's Eq. 14 rewards of the myopic rule, flown with its own choices, against the planner at horizon 0 on
    # the trajectories it recorded: one rule, two implementations (the env's xi after the slot's handover)
    cfg = with_overrides(SkylaneConfig(), {"bs.n_bs": 15, "episode.duration": 25})
    core = AerialHighwayCore(cfg, n_envs=6)
    myopic = make_policy("myopic", cfg)
    (cand, sir, flying), ret = _fly(
        core, 3, lambda t, c: myopic.comm(c.state, c.action_mask(), c.config.association.quota)
    )
    planned, handovers = lookahead_comm_return(cand, sir, flying, 0)
    assert handovers.sum() > 0  # the case exercises handovers
    np.testing.assert_allclose(ret, planned, rtol=1e-6)  # the env's rewards are float32


@pytest.mark.parametrize("name", [*POLICIES, "a3@vmax", "sticky@vmax"])
def test_no_rule_beats_the_oracle_or_its_handover_floor(name):
    cfg = with_overrides(SkylaneConfig(), {"bs.n_bs": 10, "episode.duration": 20})
    rows = evaluate(cfg, make_policy(name, cfg, seed=3), 6, seed=11).rows
    for row in rows:
        assert row["oracle_exact"]
        assert row["comm_return"] <= row["comm_oracle"] * (1 + 1e-6) + 1e-6  # float32 rewards
        assert row["min_ho_rate"] <= row["ho_rate"] + 1e-12
        assert 0.0 < row["comm_optimality"] <= 1.0 + 1e-6


def test_an_overflowing_scenario_is_not_marked_exact_and_is_bracketed():
    # the quota-free optimum is no bound there (tests/test_oracle_bracket.py has a case it falls short of the
    # optimum under the quota); the bracket's upper bound is
    cfg = with_overrides(SkylaneConfig(), {"association.quota": 2, "episode.duration": 10})
    result = evaluate(cfg, make_policy("sdb"), 2, seed=0)
    assert result.summary["oracle_exact"] is False
    assert all(row["comm_return"] <= row["comm_upper"] * (1 + 1e-6) + 1e-6 for row in result.rows)
