"""The design choices the paper leaves open, as options: each changes what it says and nothing else, and at its
default skylane is what it was (the committed results keep their keys)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skylane.agents.evaluation import evaluate
from skylane.association import candidate_sets, order_candidates
from skylane.baselines import make_policy
from skylane.config import ConfigError, SkylaneConfig, with_overrides
from skylane.env.core import AerialHighwayCore
from skylane.radio import normalised_rate

NO = -1


def _cfg(**overrides) -> SkylaneConfig:
    return with_overrides(SkylaneConfig(), {"episode.duration": 20, **overrides})


def _fly(cfg, policy, seed=3, n_envs=4, slots=20):
    """Step ``policy`` through ``slots`` slots; yields (core before the step, its result)."""
    core = AerialHighwayCore(cfg, n_envs)
    obs, mask = core.reset(seed)
    for _ in range(slots):
        before = (core.cand.copy(), core.serving.copy(), core.slot.copy(), core.sir_db.copy())
        actions, autopilot = policy.act(core, obs, mask)
        res = core.step(actions, autopilot)
        yield before, core, res
        obs, mask = res.obs, res.mask


# ----------------------------------------------------------------------------------- association.candidate_order
def test_serving_first_and_stable_orders_by_hand():
    cand = np.array([[[4, 1, 2, NO]]])  # WR-ranked
    wr = np.array([[[9.0, 5.0, 3.0, -np.inf]]])
    out, out_wr = order_candidates(cand, wr, np.array([[2]]), np.full((1, 1, 4), NO), "serving_first")
    assert out.tolist() == [[[2, 4, 1, NO]]] and out_wr.tolist() == [[[3.0, 9.0, 5.0, -np.inf]]]
    # stable: 1 and 2 stay where they were (indices 3 and 0); 4 is new and takes the lowest free index, 1
    previous = np.array([[[2, 7, NO, 1]]])
    out, out_wr = order_candidates(cand, wr, np.array([[2]]), previous, "stable")
    assert out.tolist() == [[[2, 4, NO, 1]]] and out_wr.tolist() == [[[3.0, 9.0, -np.inf, 5.0]]]
    assert order_candidates(cand, wr, np.array([[2]]), previous, "wr")[0].tolist() == cand.tolist()
    with pytest.raises(ValueError, match="serving_first"):
        order_candidates(cand, wr, np.array([[2]]), previous, "nearest")


@pytest.mark.parametrize("order", ["serving_first", "stable"])
def test_an_order_changes_the_indices_only(order):
    # SDB picks a BS, not an index, and flies the autopilot: under any order it flies the same episodes
    cfg = _cfg()
    base = evaluate(cfg, make_policy("sdb"), 6, seed=1).rows
    other = evaluate(_cfg(**{"association.candidate_order": order}), make_policy("sdb"), 6, seed=1).rows
    assert other == base


def test_serving_first_puts_the_serving_bs_at_index_0():
    cfg = _cfg(**{"association.candidate_order": "serving_first"})
    checked = 0
    for _, core, _ in _fly(cfg, make_policy("random", seed=2)):
        on = (core.serving >= 0) & (core.cand == core.serving[..., None]).any(axis=2)
        assert (core.cand[..., 0][on] == core.serving[on]).all()
        checked += on.sum()
    assert checked > 100


def test_stable_never_moves_a_staying_candidate():
    cfg = _cfg(**{"association.candidate_order": "stable"})
    checked = 0
    for (before, _, slot, _), core, res in _fly(cfg, make_policy("random", seed=2)):
        same_episode = ~res.episode_done
        for e in np.flatnonzero(same_episode & (slot > 0)):
            for k in range(core.n_uavs):
                for j, bs in enumerate(before[e, k]):
                    if bs != NO and bs in core.cand[e, k]:
                        assert core.cand[e, k, j] == bs
                        checked += 1
    assert checked > 500


# ------------------------------------------------------------------------------- association.exit_hysteresis_db
def test_exit_hysteresis_keeps_only_the_serving_bs():
    d3d = np.array([[[300.0, 400.0, 500.0]]])
    sir = np.array([[[-11.0, -12.0, -5.0]]])
    flying = np.ones((1, 1), bool)
    assert candidate_sets(d3d, sir, flying, 3, 1000.0, -10.0).tolist() == [[[2, NO, NO]]]
    # serving BS 0 at -11 dB stays a candidate with a 2 dB hysteresis; BS 1 (not serving) does not enter
    kept = candidate_sets(d3d, sir, flying, 3, 1000.0, -10.0, np.array([[0]]), 2.0)
    assert kept.tolist() == [[[0, 2, NO]]]
    # below gamma_th minus the hysteresis it leaves
    assert candidate_sets(d3d, sir, flying, 3, 1000.0, -10.0, np.array([[1]]), 1.5).tolist() == [
        [[2, NO, NO]]
    ]


def test_exit_hysteresis_in_the_env():
    cfg = _cfg(**{"association.exit_hysteresis_db": 3.0})
    gamma = cfg.association.gamma_th_db
    kept_low = 0
    for _, core, _ in _fly(cfg, make_policy("sticky")):
        sir = np.take_along_axis(core.sir_db, np.maximum(core.cand, 0), axis=2)
        valid = core.cand != NO
        serving = core.cand == core.serving[..., None]
        assert (sir[valid & ~serving] >= gamma).all()  # only the serving BS may sit below gamma_th
        assert (sir[valid & serving] >= gamma - 3.0).all()
        kept_low += (valid & serving & (sir < gamma)).sum()
    assert kept_low > 0


# -------------------------------------------------------------------------------------- observation.sir_trend_db
def test_sir_trend_replaces_the_constant_quota_entry_and_nothing_else():
    from skylane.env.observation import CANDIDATE_FEATURES, KINEMATIC_FEATURES

    trend_db = 4.0
    plain, trend = _cfg(), _cfg(**{"observation.sir_trend_db": trend_db})
    third = KINEMATIC_FEATURES * plain.observation.vehicles_count + 2 + CANDIDATE_FEATURES * np.arange(5)
    others = np.setdiff1d(np.arange(AerialHighwayCore(plain, 1).obs_dim), third)
    seen = 0
    steps = zip(
        _fly(plain, make_policy("random", seed=1)), _fly(trend, make_policy("random", seed=1)), strict=True
    )
    for (_, _, res_plain), ((_, _, _, sir_before), core, res) in steps:
        np.testing.assert_array_equal(res.obs[..., others], res_plain.obs[..., others])
        valid = core.cand != NO
        assert (res_plain.obs[..., third][valid] == 1.0).all()
        fresh = core.slot == 0  # an episode that restarted observes no change
        i = np.maximum(core.cand, 0)
        change = np.take_along_axis(core.sir_db, i, axis=2) - np.take_along_axis(sir_before, i, axis=2)
        expected = np.clip(change / trend_db, -1.0, 1.0).astype(np.float32)
        expected[fresh] = 0.0
        np.testing.assert_array_equal(res.obs[..., third][valid], expected[valid])
        seen += int((np.abs(expected[valid]) > 0.01).sum())
    assert seen > 100  # the trend is not all zeros
    assert (AerialHighwayCore(trend, 1).obs_low[third] == -1.0).all() and (
        AerialHighwayCore(plain, 1).obs_low[third] == 0.0
    ).all()


def forecast_and_next_slot(cfg: SkylaneConfig, slots: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """The forecast SIR change (dB, from the observation's entry) and the change the next slot showed, of every
    candidate of every UAV that flew the slot at constant speed and heading (where the forecast put it)."""
    from skylane.env.observation import CANDIDATE_FEATURES, KINEMATIC_FEATURES
    from skylane.traffic.layout import F_HEADING, F_SPEED

    scale = cfg.observation.sir_trend_db
    third = KINEMATIC_FEATURES * cfg.observation.vehicles_count + 2 + CANDIDATE_FEATURES * np.arange(5)
    core = AerialHighwayCore(cfg, 4)
    obs, mask = core.reset(3)
    policy = make_policy("sticky")  # the autopilot at the UAVs' own set-points: mostly straight and steady
    U = cfg.uavs.n_uavs
    forecast, seen = [], []
    for _ in range(slots):
        cand, sir, flying = core.cand.copy(), core.sir_db.copy(), core.flying.copy()
        f = core.state.traffic.f
        speed, heading = f[:, F_SPEED, :U].copy(), f[:, F_HEADING, :U].copy()
        res = core.step(*policy.act(core, obs, mask))
        f = core.state.traffic.f
        steady = flying & core.flying & (f[:, F_SPEED, :U] == speed) & (f[:, F_HEADING, :U] == heading)
        valid = (cand != NO) & steady[..., None]
        i = np.maximum(cand, 0)
        change = np.take_along_axis(core.sir_db, i, axis=2) - np.take_along_axis(sir, i, axis=2)
        forecast.append(obs[..., third][valid] * scale)  # float32 entries
        seen.append(change[valid])
        obs, mask = res.obs, res.mask
    return np.concatenate(forecast), np.concatenate(seen)


def test_sir_forecast_is_the_next_slots_sir_where_the_uav_keeps_its_velocity():
    # a UAV that flies the slot at constant speed and heading is where the forecast put it, and the default channel
    # is deterministic: the 1 s forecast's SIR change is the change the next slot shows, link by link
    scale = 60.0  # wide enough that no change is clipped
    forecast, seen = forecast_and_next_slot(
        _cfg(**{"observation.sir_trend_db": scale, "observation.sir_forecast_s": 1.0})
    )
    np.testing.assert_allclose(forecast, seen, atol=1e-4)  # float32 entries
    assert len(seen) > 100 and (np.abs(seen) > 0.05).sum() > 20  # steady UAVs whose SIR did change
    with pytest.raises(ConfigError, match="sir_forecast_s"):
        _cfg(**{"observation.sir_forecast_s": 1.0})  # no scale for the entry


def test_comm_scale_scales_the_learners_comm_reward_and_nothing_else():
    plain, scaled = _cfg(), _cfg(**{"reward.comm_scale": 10.0})
    policy = make_policy("greedy-wr")
    for (_, _, a), (_, _, b) in zip(_fly(plain, policy), _fly(scaled, policy), strict=True):
        np.testing.assert_array_equal(b.r_comm, a.r_comm * np.float32(10.0))
        np.testing.assert_array_equal(b.r_tran, a.r_tran)
        np.testing.assert_array_equal(b.obs, a.obs)
        assert b.episodes == a.episodes  # the metrics count Eq. 14 as it is
    assert any(a.episodes for _, _, a in _fly(plain, policy))  # episodes did end in the comparison
    with pytest.raises(ConfigError, match="comm_scale"):
        _cfg(**{"reward.comm_scale": 0.0})


# ------------------------------------------------------------------------------------------ reward.handover_cost
def test_per_event_cost_changes_the_learners_reward_only():
    plain, event = _cfg(), _cfg(**{"reward.handover_cost": "per_event", "reward.handover_penalty": 0.5})
    policy = make_policy("greedy-wr")  # hands over often
    handovers = 0
    for a, b in zip(_fly(plain, policy), _fly(event, policy), strict=True):
        (_, _, _, sir_db), _, res = b
        _, _, res_plain = a
        np.testing.assert_array_equal(res.serving, res_plain.serving)  # the same episodes
        served = res.serving >= 0
        link = np.take_along_axis(sir_db, np.maximum(res.serving, 0)[..., None], axis=2)[..., 0]
        want = np.where(served & res.acted, normalised_rate(link) * (1 - 0.5 * res.handover), 0.0)
        np.testing.assert_allclose(res.r_comm, want, rtol=1e-6, atol=1e-7)
        handovers += res.handover.sum()
    assert handovers > 20
    # the metrics count Eq. 14 whatever the learner is given
    assert evaluate(event, policy, 4, seed=0).rows == evaluate(plain, policy, 4, seed=0).rows


# ------------------------------------------------------------------------------------------ uavs.target_speed_mode
def test_cap_never_lets_a_uav_exceed_v():
    for v in (10.0, 15.0):
        capped = _cfg(**{"uavs.target_speed_mode": "cap", "uavs.target_speed": v})
        top = 0.0
        for _, core, res in _fly(capped, make_policy("random", seed=5), n_envs=8):
            top = max(top, float(core.traffic.speed[:, : core.n_uavs][res.acted].max()))
        assert v - 0.5 < top <= v + 1e-9
    free = 0.0
    for _, core, res in _fly(_cfg(), make_policy("random", seed=5), n_envs=8):
        free = max(free, float(core.traffic.speed[:, : core.n_uavs][res.acted].max()))
    assert free > 15.0  # the same actions without the cap fly faster than v = 10


def test_cap_caps_the_vmax_rule_at_v():
    with pytest.raises(
        ConfigError, match=r"uavs\.target_speed.*one of target_speeds"
    ):  # v must be a set-point
        _cfg(**{"uavs.target_speed_mode": "cap", "uavs.target_speed": 12.0})
    capped = _cfg(**{"uavs.target_speed_mode": "cap"})
    assert capped.uavs.top_speed == 10.0 and SkylaneConfig().uavs.top_speed == 20.0
    row = evaluate(capped, make_policy("a3@vmax"), 2, seed=0).summary
    assert row["mean_speed"] == pytest.approx(10.0, abs=0.3)


# ---------------------------------------------------------------------------------------------------- defaults
def test_options_at_their_defaults_keep_every_committed_cell_key():
    import json

    from skylane.paper.budget import PAPER as FULL
    from skylane.paper.reproduce import reproduce_cells

    fixture = Path(__file__).parent / "fixtures" / "results" / "cell_folders.json"
    cells = reproduce_cells(FULL)
    # the committed full run is still this code's full run
    assert sorted(f"{c.label}-{c.key}" for c in cells) == json.loads(fixture.read_text())["full"]
    assert "candidate_order" not in cells[0].identity()["config"]["association"]
    other = with_overrides(SkylaneConfig(), {"association.candidate_order": "stable"})
    assert other.identity_dict()["association"]["candidate_order"] == "stable"
