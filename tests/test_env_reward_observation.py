"""Rewards (Eqs. 13-14 with docs/MODEL.md section 6's normalisation) and the observation layout, by hand and in the core."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.config import SkylaneConfig, with_overrides
from skylane.env.core import AerialHighwayCore
from skylane.env.reward import comm_reward, transport_reward
from skylane.radio import normalised_rate


def test_transport_reward_eq_13_by_hand():
    speed = np.array([10.0, 20.0, 25.0, 5.0, 20.0])
    collided = np.array([False, False, False, False, True])
    r = transport_reward(speed, collided, v_min=5.0, v_max=20.0, w1=0.3, w2=0.7)
    # 10 m/s: 0.3 * (10 - 5) / 15 = 0.1 -> lmap(0.1, [-0.7, 0.3], [0, 1]) = (0.1 + 0.7) / 1.0 = 0.8
    # 20 m/s: 0.3 -> 1.0; 25 m/s is clipped to 1 -> 1.0; 5 m/s: 0 -> 0.7
    # 20 m/s and collided: 0.3 - 0.7 = -0.4 -> 0.3
    assert r.tolist() == pytest.approx([0.8, 1.0, 1.0, 0.7, 0.3])
    assert r.dtype == np.float32


def test_comm_reward_eq_14_by_hand():
    r = comm_reward(
        norm_rate=np.array([0.5, 0.5, 0.5, 0.8]),
        ho_probability=np.array([0.25, 1.5, 0.0, 0.0]),
        connected=np.array([True, True, True, False]),
        w3=1.0,
    )
    # 0.5 * (1 - 0.25) = 0.375; xi >= 1 leaves nothing; no handover keeps R~; disconnected: 0
    assert r.tolist() == pytest.approx([0.375, 0.0, 0.5, 0.0])


def test_core_rewards_match_the_equations():
    cfg = with_overrides(SkylaneConfig(), {"uavs.n_uavs": 3})
    core = AerialHighwayCore(cfg, n_envs=1)
    core.reset(seed=4)
    sir_before = core.sir_db.copy()
    res = core.step(np.tile(np.array([1, 0]), (1, 3, 1)))  # IDLE, best-WR candidate; first attachment: xi = 0
    assert not res.handover.any()
    for k in range(3):
        i = res.serving[0, k]
        assert i >= 0
        expected = normalised_rate(sir_before[0, k, i], cfg.reward.sir_ref_db)
        assert res.r_comm[0, k] == pytest.approx(expected, rel=1e-6)
        speed = core.traffic.speed[0, k]
        assert res.r_tran[0, k] == pytest.approx((0.3 * np.clip((speed - 5) / 15, 0, 1) + 0.7), rel=1e-6)


def test_observation_layout_by_hand():
    cfg = with_overrides(
        SkylaneConfig(),
        {
            "uavs.n_uavs": 2,
            "bs.n_bs": 2,
            "bs.layout": "fixed",
            "bs.positions_m": [[400.0, 450.0], [800.0, 550.0]],
        },
    )
    core = AerialHighwayCore(cfg, n_envs=1)
    obs, mask = core.reset(seed=0)
    x, y, v = core.traffic.x[0], core.traffic.y[0], core.traffic.speed[0]
    o = obs[0, 0]
    # ego row: presence, x = 0, lateral offset / (5 lanes * 4 m), vx / 40, vy / 40 (heading 0 at reset)
    assert o[:5] == pytest.approx([1, 0, (y[0] - 500) / 20, v[0] / 40, 0], abs=1e-6)
    # the other UAV, relative to the ego: dx / 100 m, dy / 20 m, dv / 40 (both at the same speed)
    assert o[5:10] == pytest.approx(
        [1, np.clip((x[1] - x[0]) / 100, -1, 1), (y[1] - y[0]) / 20, 0, 0], abs=1e-6
    )
    assert (o[10:25] == 0).all()  # rows 2-4 absent
    kin = 25
    for s in range(5):
        i = core.cand[0, 0, s]
        row = o[kin + 5 * s : kin + 5 * s + 5]
        if i < 0:
            assert (row == 0).all() and not mask[0, 0, 5 + s]
            continue
        sir = np.clip(2 * (core.sir_db[0, 0, i] + 30) / 60 - 1, -1, 1)
        # valid, SIR mapped from [-30, 30] dB, Q_i / Q_max = 1, n_i / Q_i = 0 (nobody attached yet), not serving
        assert row == pytest.approx([1, sir, 1, 0, 0], abs=1e-6)
    feasible = (core.cand[0, 0] >= 0).sum()
    assert o[kin + 25 :] == pytest.approx([feasible / 5, 0, 0])
