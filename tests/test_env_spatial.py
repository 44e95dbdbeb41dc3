"""The spatial channel in the env (radio.shadowing / radio.los_mode = "spatial") and the radio maps of the forecast
(observation.radio_map): determinism, persistence along the path, what each map knows, the views' radio infos, and
the config's old spellings."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from skylane.baselines import make_policy
from skylane.config import ConfigError, SkylaneConfig, from_dict, with_overrides
from skylane.env.core import AerialHighwayCore
from skylane.env.gym import AerialHighwayEnv, AerialHighwayVectorEnv
from skylane.env.parallel import AerialHighwayParallelEnv
from skylane.radio import RadioParams, link_budget
from test_options import forecast_and_next_slot

SPATIAL = {"radio.shadowing": "spatial", "radio.los_mode": "spatial"}


def _cfg(**overrides) -> SkylaneConfig:
    return with_overrides(SkylaneConfig(), {"episode.duration": 20, **overrides})


def _trace(cfg: SkylaneConfig, seed: int, slots: int = 25) -> list[np.ndarray]:
    core = AerialHighwayCore(cfg, n_envs=2)
    obs, mask = core.reset(seed)
    policy = make_policy("random", seed=1)
    out = [obs, core.state.waves.copy()]
    for _ in range(slots):  # past the first episode's end: the autoreset draws new fields
        res = core.step(policy.act(core, None, mask)[0])
        mask = res.mask
        out += [res.obs, res.r_comm, core.sir_db.copy(), core.shadow_db.copy(), core.los.copy()]
    return out


def test_one_seed_gives_bit_identical_episodes_and_new_fields_each_episode():
    cfg = _cfg(**SPATIAL)
    a, b, c = _trace(cfg, 4), _trace(cfg, 4), _trace(cfg, 5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    core = AerialHighwayCore(cfg, n_envs=2)
    core.reset(4)
    first = core.state.waves.copy()
    assert first.shape == (2, 4, 4, 15, 32) and not np.array_equal(first[0], first[1])  # each copy its own
    core.new_episodes()
    assert not np.array_equal(core.state.waves, first)


def test_the_default_channel_draws_no_field_and_keeps_its_generators_stream():
    core = AerialHighwayCore(_cfg(), n_envs=2)
    core.reset(0)
    assert core.state.waves.size == 0 and np.all(core.shadow_db == 0.0)
    assert np.all((core.los > 0.0) & (core.los <= 1.0))  # P_LoS, the mean model's weight
    # the spatial channel draws its fields after the layout and the vehicles: those are the default's
    spatial = AerialHighwayCore(_cfg(**SPATIAL), n_envs=2)
    spatial.reset(0)
    np.testing.assert_array_equal(spatial.bs_xy, core.bs_xy)
    np.testing.assert_array_equal(spatial.state.traffic.f, core.state.traffic.f)


def _link_series(cfg: SkylaneConfig, slots: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Each link's shadowing in consecutive slots of one episode, and whether the UAV flew both."""
    core = AerialHighwayCore(cfg, n_envs=8)
    obs, mask = core.reset(2)
    policy = make_policy("sticky")
    shadows, flying = [core.shadow_db.copy()], [core.flying.copy()]
    for _ in range(slots - 1):
        res = core.step(*policy.act(core, obs, mask))
        obs, mask = res.obs, res.mask
        shadows.append(core.shadow_db.copy())
        flying.append(core.flying.copy())
    return np.stack(shadows), np.stack(flying)


def test_the_shadowing_persists_from_slot_to_slot_only_on_the_spatial_channel():
    # a UAV at 10-20 m/s moves 10-20 m per slot; TR 38.901's UMa SF d_cor is 37 / 50 m: consecutive slots keep
    # most of their shadowing (exp(-15 / 40) ~ 0.7), where iid draws keep none
    for shadowing, lo, hi in (("spatial", 0.5, 0.95), ("iid", -0.1, 0.1)):
        s, flying = _link_series(_cfg(**{"radio.shadowing": shadowing, "radio.los_mode": "spatial"}))
        both = (flying[1:] & flying[:-1])[..., None] & np.ones(s.shape[-1], dtype=bool)
        rho = np.corrcoef(s[1:][both], s[:-1][both])[0, 1]
        assert lo < rho < hi, (shadowing, rho)


def test_the_exact_map_forecasts_the_realised_channel_and_the_mean_map_does_not():
    # steady UAVs' forecast SIR changes against the next slot's (as test_options checks on the mean channel)
    forecast = {"observation.sir_trend_db": 60.0, "observation.sir_forecast_s": 1.0}
    exact, seen = forecast_and_next_slot(_cfg(**SPATIAL, **forecast, **{"observation.radio_map": "exact"}))
    assert len(seen) > 100
    np.testing.assert_allclose(
        exact, seen, atol=1e-4
    )  # float32 entries: the fields are functions of the position
    mean, seen = forecast_and_next_slot(_cfg(**SPATIAL, **forecast))  # radio_map = "mean", the default
    assert (
        np.abs(mean - seen).max() > 3.0
    )  # the mean map misses the shadowing and LoS state the UAV flies into


def test_the_conditional_map_forecasts_better_than_the_mean_map_from_the_same_measurement():
    # the mean map plus the present deviation times exp(-travel / d_cor): the conditional mean of the correlated
    # field, so its forecast error (against the next slot's SIR, where the UAV kept its velocity) is well below the
    # mean map's, and the exact map's stays zero; measured 3.6 -> 2.9 dB RMS with the LoS-state field, 3.2 -> 2.1 dB
    # with the shadowing field alone (15 slots, 4 copies)
    forecast = {"observation.sir_trend_db": 60.0, "observation.sir_forecast_s": 1.0}
    for channel, ratio in ((SPATIAL, 0.85), ({"radio.shadowing": "spatial"}, 0.75)):
        rms = {}
        for radio_map in ("mean", "conditional"):
            got, seen = forecast_and_next_slot(
                _cfg(**channel, **forecast, **{"observation.radio_map": radio_map})
            )
            assert len(seen) > 100
            rms[radio_map] = float(np.sqrt(np.mean((got - seen) ** 2)))
        assert rms["conditional"] < ratio * rms["mean"], (channel, rms)


def test_the_conditional_forecast_is_the_mean_map_plus_the_decayed_deviation():
    """conditional_sir_forecast against the formula in NumPy: powers (dBm) rx_ahead_mean + rho (rx_now -
    rx_now_mean), rho = exp(-travel / (w d_LoS + (1 - w) d_NLoS)), then Eq. 9 as skylane.radio.sir_db computes it;
    a link whose power dwarfs the rest is capped."""
    from skylane.radio.fast import conditional_sir_forecast
    from skylane.radio.link import SIR_CAP_DB, sir_db

    rng = np.random.default_rng(0)
    rows, n_bs = 6, 4
    ahead, now_mean = rng.uniform(-110, -70, (2, rows, n_bs))
    now = now_mean + rng.normal(0.0, 6.0, (rows, n_bs))
    los = rng.integers(0, 2, (rows, n_bs)).astype(float)
    travel = rng.uniform(0.0, 40.0, rows)
    now[0, 0] = ahead[0, 0] = now_mean[0, 0] = 20.0  # 70+ dB above the rest: the SIR cap
    out = np.empty((rows, n_bs))
    conditional_sir_forecast(ahead, now_mean, now, los, travel, 37.0, 50.0, 0.0, SIR_CAP_DB, out)
    rho = np.exp(-travel[:, None] / (los * 37.0 + (1.0 - los) * 50.0))
    want = sir_db(ahead + rho * (now - now_mean))
    assert want[0, 0] == SIR_CAP_DB
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-9)


def test_on_a_channel_without_a_field_the_exact_and_conditional_maps_are_the_mean_map():
    forecast = {"observation.sir_trend_db": 20.0, "observation.sir_forecast_s": 2.0}
    for channel in ({}, {"radio.shadowing": "iid", "radio.los_mode": "random"}):
        a = _trace(_cfg(**channel, **forecast), 6)
        for radio_map in ("exact", "conditional"):
            b = _trace(_cfg(**channel, **forecast, **{"observation.radio_map": radio_map}), 6)
            assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True)), radio_map


def test_the_map_error_moves_the_forecast_and_not_the_channel():
    forecast = {
        "observation.sir_trend_db": 20.0,
        "observation.sir_forecast_s": 2.0,
        "observation.radio_map": "exact",
    }
    clean = AerialHighwayCore(_cfg(**SPATIAL, **forecast), 2)
    noisy = AerialHighwayCore(_cfg(**SPATIAL, **forecast, **{"observation.radio_map_error_db": 4.0}), 2)
    obs_clean, _ = clean.reset(1)
    obs_noisy, _ = noisy.reset(1)
    np.testing.assert_array_equal(noisy.sir_db, clean.sir_db)  # the oracle's (realised) SIRs
    np.testing.assert_array_equal(noisy.state.waves, clean.state.waves)  # the error is a field of its own
    assert not np.array_equal(obs_noisy, obs_clean)
    # with the mean channel, the error field alone is drawn: the exact map is the mean one plus that field
    plain = AerialHighwayCore(_cfg(**forecast, **{"observation.radio_map_error_db": 4.0}), 2)
    plain.reset(1)
    assert plain.state.waves.shape == (2, 4, 4, 15, 32) and np.all(plain.shadow_db == 0.0)


def test_the_realised_links_are_the_link_budget_of_the_state():
    cfg = _cfg(**SPATIAL)
    core = AerialHighwayCore(cfg, 3)
    core.reset(8)
    U = cfg.uavs.n_uavs
    f = core.state.traffic.f
    xyz = np.stack([f[:, 0, :U], f[:, 1, :U], np.full((3, U), cfg.highway.altitude_m)], axis=-1)
    budget = link_budget(cfg.radio.radio_params(), core.bs_xy, xyz, waves=core.state.waves)
    np.testing.assert_array_equal(core.sir_db, budget.sir_db)
    np.testing.assert_array_equal(core.shadow_db, budget.shadow_db)
    np.testing.assert_array_equal(core.los, budget.los)
    assert set(np.unique(core.los)) <= {0.0, 1.0}


def test_the_views_give_the_radio_state_on_request():
    cfg = _cfg(**SPATIAL)
    env = AerialHighwayEnv(cfg, radio_info=True)
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["shadow_db"], env.core.shadow_db[0])
    _, _, _, _, info = env.step(env.action_space.sample(mask=None))
    assert info["los"].shape == (5, 15) and np.array_equal(info["shadow_db"], env.core.shadow_db[0])
    assert "shadow_db" not in AerialHighwayEnv(cfg).reset(seed=0)[1]  # off by default
    vec = AerialHighwayVectorEnv(2, cfg, radio_info=True)
    _, info = vec.reset(seed=0)
    assert info["shadow_db"].shape == (2, 5, 15) and info["_los"].all()
    par = AerialHighwayParallelEnv(cfg, radio_info=True)
    _, infos = par.reset(seed=0)
    np.testing.assert_array_equal(infos["uav_2"]["shadow_db"], par.core.shadow_db[0, 2])
    _, _, _, _, infos = par.step({a: par.action_space(a).sample() for a in par.agents})
    np.testing.assert_array_equal(infos["uav_0"]["los"], par.core.los[0, 0])


# ------------------------------------------------------------------------------------------------------ the config
def test_the_old_spellings_read_and_write_as_before():
    for old, new in ((False, "none"), (True, "iid")):
        cfg = from_dict(SkylaneConfig, {"radio": {"shadowing": old}})
        assert cfg.radio.shadowing == new and cfg.radio.radio_params().shadowing == new
        assert (
            cfg.to_dict()["radio"]["shadowing"] is old
        )  # serialised as before: committed cells keep their keys
        assert with_overrides(SkylaneConfig(), {"radio.shadowing": new}).to_dict() == cfg.to_dict()
    assert SkylaneConfig().to_dict()["radio"]["shadowing"] is False
    assert with_overrides(SkylaneConfig(), SPATIAL).to_dict()["radio"]["shadowing"] == "spatial"
    # the defaults' identity (what cell keys hash) is what it was before the spatial channel
    text = json.dumps(SkylaneConfig().identity_dict(), sort_keys=True)
    assert "radio_map" not in text
    assert hashlib.sha256(text.encode()).hexdigest()[:16] == "27a16f24f6a5b370"
    assert RadioParams(shadowing=True).shadowing == "iid"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            {"radio.shadowing": "spatially"},
            r"'radio.shadowing' = 'spatially' is invalid: allowed one of 'none'",
        ),
        ({"radio.shadowing": 1}, r"'radio.shadowing' = 1 is invalid: allowed a string"),
        (
            {"radio.los_mode": "field"},
            r"'radio.los_mode' = 'field' is invalid: allowed one of 'mean', 'random'",
        ),
        (
            {"observation.radio_map": "exact"},
            r"'observation.radio_map' = 'exact' is invalid: allowed 'mean' unless",
        ),
        (
            {
                "observation.sir_trend_db": 5.0,
                "observation.sir_forecast_s": 2.0,
                "observation.radio_map_error_db": 2.0,
            },
            r"'observation.radio_map_error_db' = 2.0 is invalid: allowed 0 unless radio_map = 'exact'",
        ),
        ({"observation.radio_map_error_db": 31.0}, r"'observation.radio_map_error_db' = 31.0 is invalid"),
    ],
)
def test_bad_values_fail_at_load_time(overrides, message):
    with pytest.raises(ConfigError, match=message):
        with_overrides(SkylaneConfig(), overrides)
