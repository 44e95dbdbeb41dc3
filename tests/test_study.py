"""`skylane study ablations`: variants, the study's cells, its report, summary and goal check (fake runner), and
the commands."""

from __future__ import annotations

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from experiments_fakes import fake_run
from skylane.cli.experiments import reproduce_command, study_ablations_command
from skylane.experiments.executors import InlineExecutor
from skylane.experiments.grid import Cell
from skylane.experiments.results import Results, SeedValues
from skylane.paper.budget import Budget
from skylane.paper.reproduce import reproduce_cells
from skylane.paper.study import (
    RULES,
    Variant,
    goal_check,
    load_variants,
    run_study,
    seed_misses,
    study_cells,
)


def test_every_shipped_variant_is_a_valid_config():
    variants = load_variants()
    assert {"paper", "serving_first", "stable", "per_event", "hysteresis", "cap", "gamma95", "split"} <= set(
        variants
    )
    assert variants["paper"].config() == variants["paper"].config(None) and not variants["paper"].overrides
    assert variants["stable"].config().association.candidate_order == "stable"
    assert variants["split"].config().agent.dqn.value_streams == "per_branch"


def test_a_users_variants_extend_and_replace_skylanes(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(
        '[stable]\ndoc = "mine"\nconfig.agent.dqn.gamma = 0.9\n\n[fast]\nconfig.agent.dqn.lr = 1e-3\n'
    )
    variants = load_variants(path)
    assert variants["stable"].doc == "mine" and variants["stable"].config().agent.dqn.gamma == 0.9
    assert variants["stable"].config().association.candidate_order == "wr"  # replaced, not merged
    assert variants["fast"].describe() == "agent.dqn.lr = 0.001"
    path.write_text("[bad]\nconfig.agent.dqn.gamma = 2.0\n")
    with pytest.raises(ValueError, match=r"variant 'bad'.*agent.dqn.gamma"):
        load_variants(path)
    path.write_text("[bad]\ngamma = 0.9\n")
    with pytest.raises(ValueError, match="'doc' and 'config' only"):
        load_variants(path)


def test_the_study_cells():
    variants = [load_variants()[name] for name in ("paper", "stable")]
    budget = Budget("t", episodes=4, seeds=2, eval_episodes=3, n_bs_values=(5, 15))
    cells = study_cells(variants, budget, bdqn=("stable",))
    # per seed and BS count: bddqn x 2 variants, bdqn x 1, 3 rules
    assert len(cells) == 2 * 2 * (2 + 1 + 3) and len({c.key for c in cells}) == len(cells)
    stable = [c for c in cells if c.variant == "stable"]
    assert {c.algo for c in stable} == {"bddqn", "bdqn"}
    assert all(c.config().association.candidate_order == "stable" for c in stable)
    assert stable[0].label.startswith("stable-") and stable[0].columns()["variant"] == "stable"
    rules = [c for c in cells if not c.learned]
    assert {c.algo for c in rules} == set(RULES) and all(c.variant == "" for c in rules)
    with pytest.raises(ValueError, match="--bdqn"):
        study_cells(variants, budget, bdqn=("cap",))


def test_a_study_end_to_end_with_a_fake_runner(tmp_path):
    variants = [load_variants()[name] for name in ("paper", "per_event")]
    budget = Budget("t", episodes=5, seeds=3, eval_episodes=3, n_bs_values=(5, 25))
    sweep, report = run_study(
        tmp_path, variants, budget, executor=InlineExecutor(), run_cell=fake_run, progress=False, command="t"
    )
    assert sweep.ok and report.is_file()
    text = report.read_text()
    assert "## The goal" in text and "| per_event | 25 | 3 |" in text and "| a3@vmax | 5 | 3 |" in text
    assert "- per_event: " in text and " of 6 cells meet every mark" in text
    rows = json.loads((tmp_path / "summary.json").read_text())
    assert {r["variant"] for r in rows} == {"paper", "per_event", "sdb", "a3", "a3@vmax"}
    assert all(
        {"variant", "n_bs", "seeds", "comm_optimality", "ho_rate", "transport_return", "collision_rate"}
        <= set(r)
        for r in rows
    )
    assert all(r["seeds"] == 3 for r in rows)
    study = json.loads((tmp_path / "study.json").read_text())
    assert [g["variant"] for g in study["goal"]] == ["paper", "per_event"]
    for name in ("study_comm_optimality", "study_ho_rate"):
        assert (tmp_path / "figures" / f"{name}.png").stat().st_size > 1000


def _row(variant, n_bs, **values):
    base = {"comm_optimality": 0.97, "transport_return": 39.8, "collision_rate": 0.0, "ho_rate": 0.05}
    return {"variant": variant, "n_bs": n_bs, **base, **values}


def test_the_goal_check():
    rules = [_row("a3@vmax", n, ho_rate=0.15) for n in (5, 25)]
    good = [_row("v", 5), _row("v", 25)]
    assert goal_check(good + rules, "v", (5, 25))["reached"] is True
    weak = [_row("v", 5), _row("v", 25, comm_optimality=0.9)]
    check = goal_check(weak + rules, "v", (5, 25))
    assert check["reached"] is False and check["comm_optimality"] is False
    assert check["worst_comm_optimality"] == 0.9
    assert goal_check([_row("v", 5), *rules], "v", (5, 25)) == {"variant": "v", "complete": False}
    chatty = [_row("v", 5, ho_rate=0.2), _row("v", 25)]
    assert goal_check(chatty + rules, "v", (5, 25))["ho_below_a3_vmax"] is False


class _PerSeed:
    """Per-seed evaluation values {(group, n_bs, metric): {seed: value}}, as Results gives them."""

    def __init__(self, table):
        self.table = table

    def eval_values(self, metric, group, target_speed, n_bs):
        values = self.table.get((group, n_bs, metric), {})
        return SeedValues(np.array(sorted(values)), np.array([values[s] for s in sorted(values)]))

    def bound_values(self, metric, group, target_speed, n_bs):
        return self.eval_values(metric, group, target_speed, n_bs), "own"


def test_the_goal_cell_by_cell_names_what_the_iqm_hides():
    table = {}
    for n_bs in (5, 25):
        for seed in (0, 1):
            cell = {"comm_optimality": 0.97, "transport_return": 39.8, "collision_rate": 0.0, "ho_rate": 0.10}
            if (n_bs, seed) == (25, 1):
                cell.update(transport_return=37.0, collision_rate=0.05)
            if (n_bs, seed) == (5, 1):
                cell.update(comm_optimality=0.9499)
            if (n_bs, seed) == (5, 0):
                cell.update(ho_rate=0.12)  # equal to the rule's: not lower
            for metric, value in cell.items():
                table.setdefault(("v", n_bs, metric), {})[seed] = value
            table.setdefault(("a3@vmax", n_bs, "ho_rate"), {})[seed] = 0.12
    checked, misses = seed_misses(_PerSeed(table), "v", (5, 25))
    assert checked == 4
    assert list(misses.items()) == [
        ((5, 0), ["HO rate 12.00% (A3@vmax 12.00%)"]),
        ((5, 1), ["comm optimality 94.99%"]),
        ((25, 1), ["transport 37.00", "collisions 5.00%"]),
    ]
    assert seed_misses(_PerSeed(table), "other", (5, 25)) == (0, {})


def test_reproduce_under_a_variant_changes_only_its_fields():
    budget = Budget("t", episodes=5, seeds=1, eval_episodes=3, smooth_window=2, n_bs_values=(5, 15))
    base = Variant("v", overrides={"reward": {"handover_cost": "per_event"}}).config()
    cells = reproduce_cells(budget, base)
    assert all(c.config().reward.handover_cost == "per_event" for c in cells)
    assert [c.label for c in cells] == [c.label for c in reproduce_cells(budget)]
    assert {c.key for c in cells}.isdisjoint({c.key for c in reproduce_cells(budget)})


def _cli():
    app = typer.Typer()
    app.command("ablations")(study_ablations_command)
    app.command("reproduce")(reproduce_command)
    return app


def test_the_commands(tmp_path):
    runner = CliRunner()
    result = runner.invoke(_cli(), ["ablations", "--out", str(tmp_path), "--list"])
    assert result.exit_code == 0 and "serving_first" in result.output and "candidate_order" in result.output
    result = runner.invoke(_cli(), ["ablations", "--out", str(tmp_path), "--variant", "nope"])
    assert result.exit_code == 2 and "unknown" in result.output
    result = runner.invoke(_cli(), ["ablations", "--out", str(tmp_path), "--quick", "--full"])
    assert result.exit_code == 2
    result = runner.invoke(
        _cli(), ["reproduce", "--out", str(tmp_path), "--variant", "nope", "--report-only"]
    )
    assert result.exit_code == 2 and "--variant 'nope' is unknown" in result.output


def test_report_only_reports_on_the_finished_cells(tmp_path):
    variants = [load_variants()["paper"]]
    budget = Budget("t", episodes=4, seeds=2, eval_episodes=2, n_bs_values=(5,))
    cells = study_cells(variants, budget)
    from skylane.experiments.sweep import run_sweep

    run_sweep(
        [c for c in cells if c.seed == 0],
        tmp_path,
        run_cell=fake_run,
        executor=InlineExecutor(),
        progress=False,
    )

    def never(cell, work_dir):
        raise AssertionError("report_only ran a cell")

    sweep, report = run_study(tmp_path, variants, budget, run_cell=never, progress=False, report_only=True)
    text = report.read_text()
    assert "**Partial report**: 4 of 8 cells are done" in text and not sweep.ran
    rows = json.loads((tmp_path / "summary.json").read_text())
    assert {r["seeds"] for r in rows} == {1}


BAD_NAMES = ("../../x", "/abs/path", ".hidden", "-flag", "a b", "a|b", "a\nb", "", "x" * 65, "sdb", "a3",
             "a3@vmax", "bddqn", "random@idle", "nan", "NaN", "inf", "1", "1e5", "1_000", "True", "false", "None")  # fmt: skip


@pytest.mark.parametrize("name", BAD_NAMES)
def test_a_variant_name_that_cannot_be_a_path_is_refused_at_load(tmp_path, name):
    path = tmp_path / "mine.toml"
    path.write_text(f"[{json.dumps(name)}]\nconfig.agent.dqn.lr = 1e-3\n")
    with pytest.raises(ValueError, match=r"mine.toml: variant") as err:
        load_variants(path)
    assert "\n" not in str(err.value)  # one line, the name shown as a repr
    if name:  # "" is a cell of no variant
        with pytest.raises(ValueError, match="variant"):
            Cell("bddqn", 10.0, 5, 0, 1, 1, variant=name)


def test_every_committed_variant_name_is_valid_and_keeps_its_cell_keys():
    # every variant of skylane's own file passes the name check at load (the screenings' variants among them); that
    # their committed cells keep their folders is tests/test_config.py::test_committed_results_keep_their_cell_keys
    from skylane.folders import check_name

    variants = load_variants()
    assert "serving_split_event_forecast2_c1_x30" in variants and len(variants) >= 32
    for name in variants:
        check_name(name, "variant")


def test_a_traversal_name_writes_nothing_outside_out(tmp_path):
    mine = tmp_path / "mine.toml"
    mine.write_text('["../../escape"]\nconfig.agent.dqn.lr = 1e-3\n')
    out = tmp_path / "a" / "b" / "out"
    for args in (
        [
            "ablations",
            "--out",
            str(out),
            "--variants",
            str(mine),
            "--variant",
            "../../escape",
            "--workers",
            "0",
        ],
        ["reproduce", "--variants", str(mine), "--variant", "../../escape", "--workers", "0"],
    ):
        result = CliRunner().invoke(_cli(), args)
        assert result.exit_code == 2 and "'../../escape' is invalid" in result.output, result.output
        assert "Traceback" not in result.output
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["mine.toml"]


def test_a_cell_folder_is_checked_to_stay_under_out(tmp_path):
    from skylane.folders import BadName, inside

    assert inside(tmp_path, tmp_path / "cells" / "x") == tmp_path / "cells" / "x"
    with pytest.raises(BadName, match="lies outside"):
        inside(tmp_path / "cells", tmp_path / "cells" / ".." / ".." / "x")
    (tmp_path / "cells").mkdir()
    (tmp_path / "cells" / "link").symlink_to(tmp_path.parent)
    with pytest.raises(BadName, match="lies outside"):
        inside(tmp_path / "cells", tmp_path / "cells" / "link" / "x")


def test_the_goal_needs_every_cell_and_the_episode_ratio_sees_collisions():
    # the IQMs meet every mark, yet one cell misses one: the goal is not reached
    rules = [_row("a3@vmax", n, ho_rate=0.15) for n in (5, 25)]
    good = [_row("v", 5), _row("v", 25)]
    assert goal_check(good + rules, "v", (5, 25), {})["reached"] is True
    check = goal_check(good + rules, "v", (5, 25), {(25, 3): ["collisions 7.50%"]})
    assert check["every_cell"] is False and check["reached"] is False and check["collision_rate"] is True
    # comm_optimality_episode: the comm return over A3@vmax's optimum in the same episode; a policy whose UAV collided
    # keeps its own-trajectory optimality, and this ratio shows what the lost slots cost
    row = {"target_speed": 10.0, "n_bs": 5}
    evals = [
        {**row, "algo": "a3@vmax", "seed": 0, "episode": 0, "comm_return": 8.0, "comm_oracle": 10.0},
        {**row, "algo": "a3@vmax", "seed": 0, "episode": 1, "comm_return": 9.0, "comm_oracle": 12.0},
        {**row, "algo": "v", "seed": 0, "episode": 0, "comm_return": 9.5, "comm_oracle": 10.0},
        {**row, "algo": "v", "seed": 0, "episode": 1, "comm_return": 6.0, "comm_oracle": 6.0},  # collided
    ]
    results = Results([], evals)
    seeds, values = results.episode_optimality("v", 10.0, 5)
    assert seeds.tolist() == [0] and values.tolist() == [pytest.approx((0.95 + 0.5) / 2)]
    assert results.episode_optimality("a3@vmax", 10.0, 5).values.tolist() == [pytest.approx((0.8 + 0.75) / 2)]


def test_a_study_on_another_base_config_runs_every_cell_there_and_says_so(tmp_path):
    # --config FILE: the base scenario of every cell (the variant's overrides on top, the rules under it), named in
    # REPORT.md and study.json; the paper-faithful study's records keep their form (no base_changed)
    from skylane.config import SkylaneConfig, with_overrides

    spatial = with_overrides(SkylaneConfig(), {"radio.shadowing": "spatial", "radio.los_mode": "spatial"})
    variants = [load_variants()[name] for name in ("paper", "serving_split_event_forecast2_c1_x30_exact")]
    budget = Budget("t", episodes=2, seeds=1, eval_episodes=2, n_bs_values=(5,))
    cells = study_cells(variants, budget, base=spatial)
    assert all(
        c.config().radio.shadowing == "spatial" and c.config().radio.los_mode == "spatial" for c in cells
    )
    exact = [c for c in cells if c.variant == "serving_split_event_forecast2_c1_x30_exact"]
    assert exact and all(c.config().observation.radio_map == "exact" for c in exact)
    assert {c.key for c in cells}.isdisjoint({c.key for c in study_cells(variants, budget)})
    _, report = run_study(tmp_path / "s", variants, budget, executor=InlineExecutor(), run_cell=fake_run,
                          progress=False, command="t", base=spatial)  # fmt: skip
    assert "radio.los_mode = spatial, radio.shadowing = spatial" in report.read_text()
    assert json.loads((tmp_path / "s" / "study.json").read_text())["base_changed"].startswith("radio.")
    run_study(tmp_path / "p", variants[:1], budget, executor=InlineExecutor(), run_cell=fake_run, progress=False,
              command="t")  # fmt: skip
    assert "base_changed" not in json.loads((tmp_path / "p" / "study.json").read_text())
    # the CLI reads the file, and a bad one fails before anything runs
    (tmp_path / "bad.toml").write_text('[radio]\nshadowing = "sometimes"\n')
    result = CliRunner().invoke(_cli(), ["ablations", "--out", str(tmp_path / "c"), "--config", str(tmp_path / "bad.toml"),
                                         "--variant", "paper", "--workers", "0"])  # fmt: skip
    assert result.exit_code == 2 and "radio.shadowing" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "c").exists()
