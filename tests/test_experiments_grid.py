"""Experiment grids (skylane.experiments.grid): expansion, cell keys, TOML grids."""

from __future__ import annotations

import dataclasses

import pytest

import skylane
from skylane.config import SkylaneConfig, with_overrides
from skylane.experiments.grid import EVAL_SEED_OFFSET, Cell, GridSpec, load_grid, unique_cells


def test_grid_expands_full_factorial_in_stable_order():
    spec = GridSpec(algos=("bddqn", "sdb"), target_speeds=(10, 20), n_bs=(5, 15), seeds=(0, 1, 2), episodes=7)
    cells = spec.cells()
    assert len(cells) == 2 * 2 * 2 * 3  # algorithms x speeds x BS counts x seeds
    assert [c.label for c in cells[:4]] == [
        "bddqn-v10-bs5-s0",
        "bddqn-v10-bs5-s1",
        "bddqn-v10-bs5-s2",
        "bddqn-v10-bs15-s0",
    ]
    assert len({c.key for c in cells}) == len(cells)
    assert all(c.episodes == (7 if c.algo == "bddqn" else 0) for c in cells)  # baselines do not train


def test_cell_config_applies_the_axes():
    cfg = Cell("bdqn", 20.0, 25, 3, 10, 5).config()
    assert (cfg.agent.algo, cfg.uavs.target_speed, cfg.bs.n_bs, cfg.seed) == ("bdqn", 20.0, 25, 3)
    assert Cell("sdb", 10.0, 15, 3, 0, 5).config().agent.algo == SkylaneConfig().agent.algo
    assert Cell("sdb", 10.0, 15, 3, 0, 5).eval_seed == EVAL_SEED_OFFSET + 3


def test_key_is_stable_and_sensitive_to_everything_that_matters(monkeypatch):
    cell = Cell("bddqn", 10.0, 15, 0, 100, 20)
    assert cell.key == Cell("bddqn", 10, 15, 0, 100, 20).key  # 10 and 10.0 are the same speed
    assert len(cell.key) == 16 and int(cell.key, 16) >= 0
    others = [
        Cell("bdqn", 10.0, 15, 0, 100, 20),
        Cell("bddqn", 20.0, 15, 0, 100, 20),
        Cell("bddqn", 10.0, 10, 0, 100, 20),
        Cell("bddqn", 10.0, 15, 1, 100, 20),
        Cell("bddqn", 10.0, 15, 0, 101, 20),
        Cell("bddqn", 10.0, 15, 0, 100, 21),
        Cell("bddqn", 10.0, 15, 0, 100, 20, with_overrides(SkylaneConfig(), {"agent.dqn.lr": 1e-3})),
    ]
    assert cell.key not in {c.key for c in others}
    key = cell.key
    monkeypatch.setattr(skylane, "__version__", "99.0")
    assert Cell("bddqn", 10.0, 15, 0, 100, 20).key != key  # a new skylane version is a new cell


def test_unique_cells_drops_repeats():
    a, b = Cell("sdb", 10, 15, 0, 0, 5), Cell("sdb", 10, 15, 1, 0, 5)
    assert unique_cells([a, b, dataclasses.replace(a)]) == [a, b]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"algo": "ppo"}, "unknown"),
        ({"episodes": 0}, "at least 1"),
        ({"eval_episodes": 0}, "eval_episodes"),
        ({"seed": EVAL_SEED_OFFSET}, "seed"),
    ],
)
def test_bad_cells_fail_with_a_message(kwargs, match):
    args = {
        "algo": "bddqn",
        "target_speed": 10.0,
        "n_bs": 15,
        "seed": 0,
        "episodes": 5,
        "eval_episodes": 5,
        **kwargs,
    }
    with pytest.raises(ValueError, match=match):
        Cell(**args)


def test_load_grid_from_toml(tmp_path):
    (tmp_path / "base.toml").write_text("[uavs]\nn_uavs = 3\n")
    (tmp_path / "grid.toml").write_text(
        '[grid]\nalgos = ["bddqn", "sdb"]\ntarget_speeds = [10, 20]\nn_bs = [15]\nseeds = 2\n'
        'episodes = 12\neval_episodes = 4\nconfig = "base.toml"\n\n[config.agent]\nlr = 0.001\n'
    )
    spec = load_grid(tmp_path / "grid.toml")
    assert spec.seeds == (0, 1) and spec.target_speeds == (10.0, 20.0) and spec.episodes == 12
    assert spec.base.uavs.n_uavs == 3 and spec.base.agent.dqn.lr == 0.001
    assert len(spec.cells()) == 2 * 2 * 1 * 2
    assert spec.replace(seeds=None, episodes=3).episodes == 3  # unset CLI flags keep the file's values


@pytest.mark.parametrize(
    "text, match",
    [
        ("[grid]\nalgo = ['bddqn']\n", "unknown \\[grid\\] key"),
        ("[gird]\n", "unknown table"),
        ("[grid]\nalgos = ['ppo']\n", "unknown"),
        ("[config.agent]\nlr = -1\n", "agent.dqn.lr"),
    ],
)
def test_load_grid_rejects_typos_and_bad_values(tmp_path, text, match):
    (tmp_path / "g.toml").write_text(text)
    with pytest.raises(ValueError, match=match):
        load_grid(tmp_path / "g.toml")


SPLIT = {
    "agent.dqn.branch_rewards": "split",
    "agent.dqn.value_streams": "per_branch",
    "agent.dqn.branch_gammas": [0.8, 0.0],
    "reward.comm_scale": 30.0,
    "reward.handover_cost": "per_event",
    "observation.sir_trend_db": 6.0,
    "observation.sir_forecast_s": 2.0,
}


def test_ddqn_under_split_rewards_learns_the_sum_and_keeps_every_other_choice():
    base = with_overrides(SkylaneConfig(), SPLIT)
    ddqn, bddqn = (Cell(a, 10.0, 15, 0, 5, 2, base).config() for a in ("ddqn", "bddqn"))
    assert (ddqn.agent.dqn.branch_rewards, ddqn.agent.dqn.value_streams, ddqn.agent.dqn.branch_gammas) == (
        "sum",
        "shared",
        (),
    )
    assert ddqn.reward.comm_scale == 1.0 and bddqn.reward.comm_scale == 30.0
    assert bddqn.agent.dqn.branch_rewards == "split" and bddqn.agent.dqn.branch_gammas == (0.8, 0.0)
    # nothing else moves: the environment, the per-event cost and the forecast are the variant's
    same = dataclasses.replace(
        ddqn, agent=bddqn.agent, reward=dataclasses.replace(ddqn.reward, comm_scale=30.0)
    )
    assert same == bddqn


def test_ddqn_cells_without_split_rewards_keep_their_config_and_key():
    base = with_overrides(
        SkylaneConfig(), {"reward.comm_scale": 30.0, "association.candidate_order": "stable"}
    )
    cell = Cell("ddqn", 10.0, 15, 0, 5, 2, base)
    assert cell.config().reward.comm_scale == 30.0
    plain = dataclasses.replace(base, seed=0, bs=dataclasses.replace(base.bs, n_bs=15))
    plain = dataclasses.replace(plain, agent=dataclasses.replace(plain.agent, algo="ddqn"))
    assert cell.config() == dataclasses.replace(
        plain, uavs=dataclasses.replace(plain.uavs, target_speed=10.0)
    )
