"""The study's diagnostics (skylane.paper.diagnostics, ``skylane diagnose NAME``) on tiny inputs: a few episodes of
short scenarios, a policy trained for a few episodes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from skylane.agents import load_policy, train
from skylane.baselines import make_policy
from skylane.cli import app
from skylane.config import SkylaneConfig, load_config, save_config, with_overrides
from skylane.env.core import AerialHighwayCore
from skylane.paper.diagnostics import comm_q, foresight, handovers, rule_ceiling

TINY = {
    "episode.duration": 4,
    "bs.n_bs": 8,
    "agent.dqn.learning_starts": 10,
    "agent.dqn.buffer_size": 200,
    "agent.dqn.hidden": [16, 16],
    "agent.dqn.value_hidden": 8,
    "agent.dqn.advantage_hidden": 8,
}
# a comm branch that learns the present slot's reward alone (what comm-q reads)
MYOPIC = {
    "agent.dqn.branch_rewards": "split",
    "agent.dqn.value_streams": "per_branch",
    "agent.dqn.branch_gammas": [0.9, 0.0],
}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    return train(with_overrides(SkylaneConfig(), TINY), 3, out, progress=False, tensorboard=False).checkpoint


@pytest.fixture(scope="module")
def myopic_checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("myopic")
    config = with_overrides(SkylaneConfig(), TINY | MYOPIC)
    return train(config, 3, out, progress=False, tensorboard=False).checkpoint


def test_the_ceiling_tools_agree_with_each_other_and_the_oracle():
    # on the study's episodes: the myopic rule flown in the env (tools/rule_ceiling.py) earns the planner's h = 0
    # (tools/foresight.py), and the planner that sees the whole episode earns the optimum
    rules = dict(rule_ceiling.rules([3.0], [0.0], [0]))
    flown = rule_ceiling.measure(15, 1, 3, rules["myopic@vmax"])
    planned = foresight.measure(15, 1, 3, [0, 2, 39])
    assert flown["comm_optimality"] == pytest.approx(planned["optimality_h0"], rel=1e-6)  # float32 rewards
    assert flown["ho_rate"] == pytest.approx(planned["ho_rate_h0"], abs=1e-12)
    assert planned["optimality_h39"] == pytest.approx(1.0, abs=1e-12)
    assert planned["optimality_h0"] < planned["optimality_h2"] < 1.0
    # seed by seed (a goal is judged per cell): the IQM is that of the per-seed values, and one seed is itself
    two = rule_ceiling.measure(15, 2, 3, rules["myopic@vmax"])
    assert two["per_seed"]["comm_optimality"][0] == flown["comm_optimality"]
    assert two["comm_optimality"] == pytest.approx(
        float(np.mean(two["per_seed"]["comm_optimality"])), abs=1e-15
    )
    assert planned["per_seed"]["optimality_h2"] == [planned["optimality_h2"]]


def test_the_rule_ceiling_tunes_a3_over_offset_ttt_and_k(tmp_path, capsys):
    tool = rule_ceiling
    rules = dict(tool.rules([3.0, 6.0], [0.0, 2.0], [0, 8]))
    assert len(rules) == 3 + 8 and "a3(off=6,ttt=2s,k=8)@vmax" in rules
    policy = rules["a3(off=6,ttt=2s,k=8)@vmax"]()
    assert (policy.offset_db, policy.ttt_s, policy.filter_k, policy.n_slots, policy.transport) == (
        6,
        2,
        8,
        3,
        "vmax",
    )
    # the grid's default point is a3@vmax as the study's cells fly it; TTT and the filter make fewer handovers
    default = tool.measure(15, 1, 2, rules["a3(off=3,ttt=0s,k=0)@vmax"])
    assert default == tool.measure(15, 1, 2, lambda: make_policy("a3@vmax"))
    assert tool.measure(15, 1, 2, rules["a3(off=3,ttt=2s,k=0)@vmax"])["ho_rate"] < default["ho_rate"]
    assert tool.measure(15, 1, 2, rules["a3(off=3,ttt=0s,k=8)@vmax"])["ho_rate"] < default["ho_rate"]

    out = tmp_path / "ceiling.json"
    tool.main(["--seeds", "1", "--episodes", "1", "--n-bs", "5", "--offset", "3", "--ttt-s", "0", "1", "--k", "0", "4",
               "--json", str(out)])  # fmt: skip
    rows = json.loads(out.read_text())
    assert [r["rule"] for r in rows][3:] == [f"a3(off=3,ttt={t}s,k={k})@vmax" for t in (0, 1) for k in (0, 4)]
    assert "best at 5 BSs:" in capsys.readouterr().out
    # a bad grid value fails before anything runs, naming the field; the former --ttt (slots) is no --ttt-s
    for argv, message in (
        (["--k", "10"], "association.a3_filter_k"),
        (["--ttt", "1"], "unrecognized arguments"),
    ):
        with pytest.raises(SystemExit) as exit_:
            tool.main(argv)
        assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_the_comm_q_diagnosis_scores_candidates_as_the_myopic_rule_does():
    tool = comm_q
    cfg = with_overrides(SkylaneConfig(), {"bs.n_bs": 15, "episode.duration": 12})
    core = AerialHighwayCore(cfg, n_envs=3)
    rule = make_policy("myopic", cfg)
    obs, mask = core.reset(5)
    for _ in range(10):
        reward = tool.present_reward(core.state, cfg)
        choice = rule.comm(core.state, mask, cfg.association.quota)
        has = (core.cand >= 0).any(-1) & core.flying
        best = np.nanargmax(np.where(core.cand >= 0, reward, -np.inf), axis=2)
        assert (choice[has] == best[has]).all()  # n_uavs <= quota: every candidate is vacant
        res = core.step(*rule.act(core, obs, mask))
        obs, mask = res.obs, res.mask


def test_the_ceiling_tools_measure_the_scenario_of_a_config_file(tmp_path):
    # --config FILE is the base scenario of both tools: the paper's defaults written out measure as the defaults do,
    # and another channel (here i.i.d. shadowing) measures its own episodes, on which A3 and the planner both move
    from skylane.config import save_config

    rule, planner = rule_ceiling, foresight
    noisy = with_overrides(SkylaneConfig(), {"radio.shadowing": True})
    save_config(noisy, tmp_path / "noisy.toml")
    a3 = lambda: make_policy("a3@vmax")  # noqa: E731
    default = rule.measure(5, 1, 2, a3)
    assert rule.measure(5, 1, 2, a3, SkylaneConfig()) == default
    assert rule.measure(5, 1, 2, a3, load_config(tmp_path / "noisy.toml")) != default
    assert planner.measure(5, 1, 2, [0], noisy) != planner.measure(5, 1, 2, [0])


def test_the_handover_diagnosis_counts_voluntary_and_forced_handovers(checkpoint):
    tool = handovers
    agent = load_policy(checkpoint)
    rows = {"agent": tool.diagnose(agent, agent.config, 6, seed=3, learner=agent.learner)}
    for name in ("max-sir", "greedy-wr", "sticky@vmax"):
        rows[name] = tool.diagnose(make_policy(name, agent.config, seed=3), agent.config, 6, seed=3)
    for row in rows.values():
        assert 0.0 <= row["HO per UAV-slot"] <= 1.0 and 0.0 <= row["voluntary share"] <= 1.0
    assert rows["greedy-wr"]["HO per UAV-slot"] > 0  # it herds between BSs (docs/MODEL.md section 7.8)
    # with 5 UAVs and quota 5 no choice is redirected: max-SIR leaves a BS that is still a candidate only for a
    # stronger one, and the agent's chosen candidate is its argmax, never below staying
    weaker = rows["max-sir"]["to a weaker BS"]
    assert weaker == 0.0 or np.isnan(weaker)
    assert rows["agent"].get("median Q margin over staying", 0.0) >= 0.0
    # sticky stays while its BS is a candidate: every handover it makes is forced
    assert rows["sticky@vmax"]["voluntary share"] == 0.0


def test_the_comm_q_diagnosis_reads_a_myopic_branch_and_refuses_another(myopic_checkpoint, checkpoint):
    agent = load_policy(myopic_checkpoint)
    one = comm_q.diagnose(agent, 4, seed=3)
    assert one == comm_q.diagnose(
        load_policy(myopic_checkpoint), 4, seed=3
    )  # the same episodes, the same numbers
    assert one["UAV-slots"] > 0 and 0.0 <= one["wrong best candidate"] <= 1.0
    assert 0.0 <= one["|Q - r| median"] <= one["|Q - r| p90"]
    assert 0.0 <= one["|dQ - dr| vs staying, median"] <= one["|dQ - dr| vs staying, p90"]
    assert one["true margin best - 2nd, median"] >= 0.0
    # the paper's branches (one gamma for both) are no myopic comm branch: exit 2, naming what it needs
    result = CliRunner().invoke(app, ["diagnose", "comm-q", str(checkpoint), "--episodes", "2"])
    assert result.exit_code == 2 and "branch_gammas" in result.output
    result = CliRunner().invoke(app, ["diagnose", "comm-q", str(checkpoint.parent / "nothing.pt")])
    assert result.exit_code == 2 and "nothing.pt" in result.output


def test_skylane_diagnose_handovers_prints_the_agent_beside_the_rules(checkpoint):
    result = CliRunner().invoke(
        app, ["diagnose", "handovers", str(checkpoint), "--episodes", "2", "--seed", "1"]
    )
    assert result.exit_code == 0, result.output
    rows = [line.split(" | ")[0].strip("| ") for line in result.output.splitlines() if line.startswith("| ")]
    assert rows == ["policy", "agent", *handovers.RULES]


def test_skylane_diagnose_foresight_writes_its_rows_and_refuses_a_bad_config(tmp_path):
    short = with_overrides(SkylaneConfig(), {"episode.duration": 6})
    save_config(short, tmp_path / "short.toml")
    out = tmp_path / "foresight.json"
    argv = [
        "diagnose",
        "foresight",
        "--seeds",
        "1",
        "--episodes",
        "2",
        "--n-bs",
        "5",
        "15",
        "--horizons",
        "0",
        "5",
    ]
    result = CliRunner().invoke(app, [*argv, "--config", str(tmp_path / "short.toml"), "--json", str(out)])
    assert result.exit_code == 0, result.output
    rows = json.loads(out.read_text())
    assert [r["n_bs"] for r in rows] == [5, 15]
    # horizon 5 sees the whole 6-slot episode: the optimum; the myopic planner no more than that
    for row in rows:
        assert row["optimality_h5"] == pytest.approx(1.0, abs=1e-12) and row["optimality_h0"] <= 1.0 + 1e-9
    (tmp_path / "bad.toml").write_text("[episode]\nduration = 0\n")
    result = CliRunner().invoke(app, [*argv, "--config", str(tmp_path / "bad.toml")])
    assert result.exit_code == 2 and "episode.duration" in result.output


def test_the_spatial_goal_is_judged_cell_by_cell_against_the_same_seeds_references(tmp_path):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "spatial_goal", Path(__file__).parents[1] / "tools" / "spatial_goal.py"
    )
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)

    def cell(label, **summary):
        folder = tmp_path / "study" / "cells" / f"{label}-0123"
        folder.mkdir(parents=True)
        base = {"ho_rate": 0.2, "transport_return": 39.8, "collision_rate": 0.0, "comm_optimality": 0.9}
        (folder / "result.json").write_text(json.dumps({"label": label, "summary": base | summary}))

    cell("v-bddqn-v10-bs15-s0", comm_optimality=0.95)  # meets every mark of seed 0
    cell("v-bddqn-v10-bs15-s1", comm_optimality=0.95)  # seed 1's tuned rule is 0.94: 0.95 < 0.96
    cell("v-bddqn-v10-bs25-s0", comm_optimality=0.99, ho_rate=0.5)  # more handovers than A3@vmax
    for seed in (0, 1):
        cell(f"a3@vmax-v10-bs15-s{seed}", ho_rate=0.3)
    cell("a3@vmax-v10-bs25-s0", ho_rate=0.3)
    rule = "a3(off=4,ttt=0s,k=0)@vmax"
    rules = [{"rule": rule, "n_bs": n, "per_seed": {"comm_optimality": [0.92, 0.94]}} for n in (15, 25)]
    foresight = [{"n_bs": n, "per_seed": {"optimality_h1": [0.9, 0.9]}} for n in (15, 25)]
    rows = tool.judge(tmp_path / "study", tool.references(rules, foresight, rule))
    assert [(r["n_bs"], r["seed"], r["met"]) for r in rows] == [(15, 0, True), (15, 1, False), (25, 0, False)]
    assert not rows[1]["marks"]["rule + 2"] and rows[1]["marks"]["planner h = 1"]
    assert rows[2]["marks"] == {
        "rule + 2": True, "planner h = 1": True, "HO < A3@vmax": False,
        "transport >= 39.5": True, "collisions <= 1 %": True,
    }  # fmt: skip
    assert "| v | bddqn | 15 | 1 | 95.0 % | 96.0 % **x** |" in tool.table(rows)
