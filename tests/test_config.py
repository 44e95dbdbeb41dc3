"""The validated config tree: the defaults, TOML round trip, and a clear error for each kind of bad input."""

from __future__ import annotations

import pytest

from skylane.config import (
    BaseStationConfig,
    ConfigError,
    SkylaneConfig,
    load_config,
    save_config,
    with_overrides,
)


def test_defaults_are_spec_defaults():
    cfg = SkylaneConfig()
    assert (cfg.area.width_m, cfg.area.height_m) == (2000.0, 1000.0)
    assert cfg.bs.n_bs == 15 and cfg.radio.h_bs_m == 0.0 and cfg.radio.fc_ghz == 2.1
    assert cfg.highway.lanes_count == 5 and cfg.highway.lane_width_m == 4.0
    # lane k centre at y = 500 + (k - 2) * 4 (docs/MODEL.md section 2)
    assert cfg.highway.lane0_y_m == 492.0
    assert cfg.highway.altitudes_m == (100.0,) * 5
    assert cfg.uavs.n_uavs == 5 and cfg.uavs.target_speeds == (5.0, 10.0, 15.0, 20.0)
    assert (cfg.uavs.v_min, cfg.uavs.v_max) == (5.0, 20.0)
    assert cfg.association.n_rf == 5 and cfg.association.quota == 5 and cfg.association.gamma_th_db == -10.0
    assert (cfg.reward.w1, cfg.reward.w2, cfg.reward.w3) == (0.3, 0.7, 1.0)
    assert cfg.episode.duration == 40 and cfg.episode.simulation_frequency == 15
    assert (cfg.agent.dqn.lr, cfg.agent.dqn.gamma, cfg.agent.dqn.batch_size) == (5e-4, 0.8, 32)


def test_toml_round_trip(tmp_path):
    cfg = with_overrides(
        SkylaneConfig(),
        {
            "bs.n_bs": 7,
            "bs.layout": "fixed",
            "bs.positions_m": [[float(i), 10.0] for i in range(7)],
            "highway.lane_altitudes_m": [60.0, 70.0, 80.0, 90.0, 100.0],
            "agent.dqn.dueling": "mean",
        },
    )
    path = save_config(cfg, tmp_path / "cfg.toml")
    assert load_config(path) == cfg
    assert cfg.bs.positions_m[3] == (3.0, 10.0)


def test_partial_file_takes_defaults(tmp_path):
    (tmp_path / "c.toml").write_text("[bs]\nn_bs = 10\n")
    cfg = load_config(tmp_path / "c.toml")
    assert cfg.bs.n_bs == 10 and cfg.uavs == SkylaneConfig().uavs


@pytest.mark.parametrize(
    ("toml", "field", "fragment"),
    [
        ("[uavs]\nn_uavs = -3\n", "uavs.n_uavs", "[1, 256]"),  # negative count
        ("[radio]\nscenario = 'dense-urban'\n", "radio.scenario", "'uma-av'"),  # unknown scenario
        ("[bs]\nn_bss = 4\n", "bs.n_bss", "n_bs"),  # typo: unknown key, lists the known ones
        ("seeed = 3\n", "seeed", "seed"),  # typo at the root
        ("[highway]\naltitude_m = 20.0\n", "highway.altitude_m", "uma-av"),  # below UMa-AV's 22.5 m
        ("[highway]\naltitude_m = 350.0\n", "highway.altitude_m", "300"),  # above h_max = 300 m
        ("[radio]\nfc_ghz = 'high'\n", "radio.fc_ghz", "finite number"),  # wrong type
        ("[uavs]\nn_uavs = 2.5\n", "uavs.n_uavs", "integer"),  # float for an int
        ("[radio]\nnoise = 1\n", "radio.noise", "true or false"),  # int for a bool
        ("[agent]\ngamma = 1.5\n", "agent.dqn.gamma", "[0.0, 1.0]"),
        ("[agent]\nlr = 0.0\n", "agent.dqn.lr", "(0.0, 1.0]"),  # open lower bound
        ("[uavs]\ntarget_speeds = [10.0, 5.0]\n", "uavs.target_speeds", "increasing"),
        ("[highway]\nlane_altitudes_m = [100.0, 90.0]\n", "highway.lane_altitudes_m", "lanes_count = 5"),
        (
            "[episode]\nsimulation_frequency = 10\npolicy_frequency = 3\n",
            "episode.simulation_frequency",
            "multiple",
        ),
        ("[bs]\nlayout = 'fixed'\n", "bs.positions_m", "n_bs = 15"),
        ("[bs]\nn_bs = 1\nlayout = 'fixed'\npositions_m = [[2500.0, 10.0]]\n", "bs.positions_m[0]", "inside"),
        ("bs = 3\n", "bs", "a table"),
    ],
)
def test_bad_values_fail_at_load_time(tmp_path, toml, field, fragment):
    (tmp_path / "bad.toml").write_text(toml)
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "bad.toml")
    assert info.value.field == field
    message = str(info.value)
    assert field in message and fragment in message


def test_altitude_range_follows_the_scenario():
    # 250 m is valid for UMa-AV (22.5, 300] but RMa-AV also accepts it; 15 m only RMa-AV (10, 300]
    with_overrides(SkylaneConfig(), {"radio.scenario": "rma-av", "highway.altitude_m": 15.0})
    with pytest.raises(ConfigError, match="umi-av"):
        with_overrides(SkylaneConfig(), {"radio.scenario": "umi-av", "highway.altitude_m": 15.0})


def test_direct_construction_is_validated_too():
    with pytest.raises(ConfigError, match="n_bs"):
        BaseStationConfig(n_bs=0)


def test_unparseable_toml(tmp_path):
    (tmp_path / "x.toml").write_text("[bs\n")
    with pytest.raises(ConfigError, match="valid TOML"):
        load_config(tmp_path / "x.toml")


def test_override_of_unknown_path():
    with pytest.raises(ConfigError, match="known"):
        with_overrides(SkylaneConfig(), {"nosuch.field": 1})


def test_the_flat_agent_layout_of_before_agent_dqn_still_reads(tmp_path):
    """[agent] lr = ... (the layout before [agent.dqn]) in files, dicts, dotted overrides and old checkpoints."""
    from skylane.config import from_dict, with_table

    nested = with_overrides(SkylaneConfig(), {"agent.dqn.lr": 1e-3, "agent.dqn.hidden": [64]})
    assert with_overrides(SkylaneConfig(), {"agent.lr": 1e-3, "agent.hidden": [64]}) == nested
    assert with_table(SkylaneConfig(), {"agent": {"lr": 1e-3, "hidden": [64]}}) == nested
    path = tmp_path / "old.toml"
    path.write_text("[agent]\nalgo = 'bdqn'\nlr = 0.001\nhidden = [64]\n")
    old = load_config(path)
    assert old.agent.algo == "bdqn" and old.agent.dqn.lr == 1e-3 and old.agent.dqn.hidden == (64,)
    # a flat key given over a table (a variant's override merged into a resolved config) wins
    merged = from_dict(SkylaneConfig, {"agent": {"dqn": {"gamma": 0.8}, "gamma": 0.95}})
    assert merged.agent.dqn.gamma == 0.95
    # a bad value is named by its canonical path
    with pytest.raises(ConfigError, match=r"agent\.dqn\.lr"):
        path.write_text("[agent]\nlr = -1.0\n")
        load_config(path)


def test_cell_keys_are_taken_in_the_flat_agent_layout():
    """Cell keys and resume fingerprints hash identity_dict(), whose agent table keeps the layout of before
    [agent.dqn], so results recorded before it keep their keys."""
    identity = SkylaneConfig().identity_dict()["agent"]
    assert "dqn" not in identity and identity["lr"] == 5e-4 and identity["algo"] == "bddqn"
    assert SkylaneConfig().to_dict()["agent"]["dqn"]["lr"] == 5e-4


def test_committed_results_keep_their_cell_keys():
    """Every cell of the committed studies, computed by today's code, has the key it was stored under: the full
    reproduction, the headline variant's (serving_split_event_forecast2_c1_x30, from skylane's own variants.toml)
    and the ablation study full_fc30. The folder names are a fixture (tests/fixtures/results/cell_folders.json, the
    committed cells' names; their files are in git history, docs/results/*/manifest.json)."""
    import json
    from pathlib import Path

    from skylane.paper import reproduce, study
    from skylane.paper.budget import BUDGETS

    folders = json.loads((Path(__file__).parent / "fixtures" / "results" / "cell_folders.json").read_text())
    variants = study.load_variants()

    def names(cells):
        return sorted(f"{c.label}-{c.key}" for c in cells)

    assert names(reproduce.reproduce_cells(BUDGETS["reproduce"]["full"])) == folders["full"]
    headline = variants["serving_split_event_forecast2_c1_x30"].config()
    assert (
        names(reproduce.reproduce_cells(BUDGETS["reproduce"]["full"], headline))
        == folders["full_forecast2_c1_x30"]
    )
    fc30 = (
        "serving_split_event_trend_c1",
        "serving_split_event_forecast2_c1_x10",
        "serving_split_event_forecast2_c1_x30",
    )
    assert (
        names(study.study_cells([variants[n] for n in fc30], BUDGETS["study"]["full"]))
        == folders["ablations/full_fc30"]
    )


def test_an_empty_table_that_names_no_section_is_refused():
    # an empty table sets nothing, so it used to pass unseen ({"nosuch": {}}); a known empty section changes nothing
    from skylane.config import ConfigError, with_table

    for table, field in (({"nosuch": {}}, "'nosuch'"), ({"bs": {"nosuch": {}}}, "'bs.nosuch'")):
        with pytest.raises(ConfigError, match=field):
            with_table(SkylaneConfig(), table)
    assert with_table(SkylaneConfig(), {"bs": {}, "agent": {"dqn": {}}}) == SkylaneConfig()
