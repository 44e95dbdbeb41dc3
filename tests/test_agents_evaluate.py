"""Evaluation (one path for learned agents and baselines), its seed scheme, and the train / evaluate commands."""

from __future__ import annotations

import importlib
import importlib.util
import json

import numpy as np
import pytest
import torch
import typer
from typer.testing import CliRunner

from skylane.agents import CheckpointError, evaluate, evaluation_seed, load_policy, train
from skylane.baselines import make_policy
from skylane.cli.agents import evaluate_command, train_command
from skylane.config import SkylaneConfig, save_config, with_overrides

# the package's `evaluate` is the function; the module (and its EVAL_BATCH) is this
evaluate_module = importlib.import_module("skylane.agents.evaluation")
SUMMARY = (
    "transport_return",
    "comm_return",
    "ho_rate",
    "collision_rate",
    "outage",
    "mean_rate_mbps",
    "mean_speed",
)


def scenario(**overrides) -> SkylaneConfig:
    base = {
        "episode.duration": 4,
        "bs.n_bs": 8,
        "agent.dqn.learning_starts": 10,
        "agent.dqn.buffer_size": 200,
    }
    base |= {"agent.dqn.hidden": [16, 16], "agent.dqn.value_hidden": 8, "agent.dqn.advantage_hidden": 8}
    return with_overrides(SkylaneConfig(), base | overrides)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    return train(scenario(), 3, out, progress=False, tensorboard=False).checkpoint


def test_evaluation_seeds_are_disjoint_from_training_seeds():
    seeds = {evaluation_seed(s, c) for s in range(20) for c in range(5)}
    assert len(seeds) == 100  # distinct per (seed, chunk)
    assert min(seeds) >= 2**63 > 2**62  # training resets with config.seed < 2**63
    assert evaluation_seed(3, 1) == evaluation_seed(3, 1)


def test_episodes_do_not_depend_on_how_many_are_asked(monkeypatch):
    monkeypatch.setattr(evaluate_module, "EVAL_BATCH", 2)  # 3 episodes = chunks [0, 1] and [2]
    config = scenario()
    three = evaluate(config, make_policy("greedy-wr", config), 3, seed=4).rows
    two = evaluate(config, make_policy("greedy-wr", config), 2, seed=4).rows
    assert [r["episode"] for r in three] == [0, 1, 2]
    assert three[:2] == two
    other = evaluate(config, make_policy("greedy-wr", config), 2, seed=5).rows
    assert other != two


def test_summary_is_the_mean_of_the_rows():
    config = scenario()
    result = evaluate(config, make_policy("sdb", config), 3, seed=0)
    assert result.summary["episodes"] == 3 and len(result.rows) == 3
    for key in SUMMARY:
        assert result.summary[key] == pytest.approx(np.mean([row[key] for row in result.rows]))
    row = result.rows[0]
    assert row["total_return"] == pytest.approx(row["transport_return"] + row["comm_return"])


def test_to_frame_and_csv_hold_one_row_per_episode(tmp_path):
    pd = pytest.importorskip("pandas")
    config = scenario()
    result = evaluate(config, make_policy("sdb", config), 3, seed=2)
    frame = result.to_frame()
    assert isinstance(frame, pd.DataFrame) and frame.index.name == "episode"
    assert frame.index.tolist() == [0, 1, 2] and set(SUMMARY) <= set(frame.columns)
    for key in SUMMARY:  # the frame's means are the summary's
        assert frame[key].mean() == pytest.approx(result.summary[key])
    config_file = save_config(config, tmp_path / "small.toml")
    path = tmp_path / "out" / "episodes.csv"
    args = ["evaluate", "--policy", "sdb", "--episodes", "3", "--seed", "2", "--config", str(config_file)]
    run = CliRunner().invoke(cli(), [*args, "--csv", str(path), "--json"])
    assert run.exit_code == 0, run.output
    table = pd.read_csv(path, index_col="episode")
    pd.testing.assert_frame_equal(table[list(SUMMARY)], frame[list(SUMMARY)], check_dtype=False)


def test_greedy_policy_acts_within_the_mask_and_is_deterministic(checkpoint):
    from skylane.env.core import AerialHighwayCore

    policy = load_policy(checkpoint)
    core = AerialHighwayCore(policy.config, 3)
    obs, mask = core.reset(evaluation_seed(0, 0))
    actions, autopilot = policy.act(core, obs, mask)
    assert autopilot is None and actions.shape == (3, core.n_uavs, 2) and actions.dtype == np.int64
    comm_ok = np.take_along_axis(mask[..., 5:], actions[..., 1:], axis=2)[..., 0]
    assert comm_ok[mask[..., 5:].any(axis=2)].all()
    again, _ = policy.act(core, obs, mask)
    assert np.array_equal(actions, again)
    a = evaluate(policy.config, policy, 2, seed=1).rows
    assert a == evaluate(policy.config, load_policy(checkpoint), 2, seed=1).rows


def test_a_checkpoint_on_another_scenario_is_a_clear_error(checkpoint):
    policy = load_policy(checkpoint)
    with pytest.raises(ValueError, match="n_rf"):
        evaluate(scenario(**{"association.n_rf": 3}), policy, 1, seed=0)


def test_a_saved_policy_is_small_and_acts_like_the_checkpoint(checkpoint, tmp_path):
    from skylane.agents import save_policy

    policy = load_policy(checkpoint)
    path = save_policy(policy, tmp_path / "policy.safetensors")
    assert path.stat().st_size < checkpoint.stat().st_size / 5  # weights only: no replay, optimiser or target
    again = load_policy(path)
    cfg = policy.config
    a, b = evaluate(cfg, policy, 3, seed=5).rows, evaluate(cfg, again, 3, seed=5).rows
    assert a == b


def test_a_saved_policy_is_byte_stable_and_loads_without_pickle(checkpoint, tmp_path, monkeypatch):
    """Two saves of one policy (and a save of the policy read back) give the same bytes; reading one needs neither
    torch.load nor pickle, and its metadata carries the config and architecture (safetensors' JSON)."""
    import pickle

    from safetensors import safe_open

    from skylane.agents import save_policy

    policy = load_policy(checkpoint)
    one = save_policy(policy, tmp_path / "one.safetensors").read_bytes()
    two = save_policy(policy, tmp_path / "two.safetensors").read_bytes()
    assert one == two

    def refused(*args, **kwargs):
        raise AssertionError("a policy file must load without torch.load / pickle")

    with monkeypatch.context() as m:
        m.setattr(torch, "load", refused)
        m.setattr(pickle, "loads", refused)
        m.setattr(pickle, "load", refused)
        again = load_policy(tmp_path / "one.safetensors")
    assert save_policy(again, tmp_path / "three.safetensors").read_bytes() == one
    with safe_open(tmp_path / "one.safetensors", framework="pt") as fh:
        record = json.loads(fh.metadata()["skylane"])["record"]
        assert record["architecture"] == policy.architecture and record["config"] == policy.config.to_dict()
        assert set(fh.keys()) == {f"learner/online/{k}" for k in policy.state_dict()["learner"]["online"]}


def test_a_policy_file_written_as_a_torch_checkpoint_still_loads(checkpoint, tmp_path):
    """Cells written before skylane saved safetensors keep a torch policy.pt: it loads and acts alike."""
    from skylane.agents.checkpoint import fingerprint, save_checkpoint

    policy = load_policy(checkpoint)
    arch = policy.architecture
    state = {
        "architecture": arch,
        "architecture_fingerprint": fingerprint(arch),
        "config": policy.config.to_dict(),
    }
    old = save_checkpoint({**state, **policy.state_dict()}, tmp_path / "policy.pt")
    cfg = policy.config
    assert evaluate(cfg, load_policy(old), 2, seed=4).rows == evaluate(cfg, policy, 2, seed=4).rows


def test_a_damaged_or_non_finite_policy_file_is_refused(checkpoint, tmp_path):
    """A flipped bit in the weights or in the record fails the file's sha256; NaN weights (a valid checksum) are
    refused by name."""
    from skylane.agents import save_policy

    policy = load_policy(checkpoint)
    data = bytearray(save_policy(policy, tmp_path / "policy.safetensors").read_bytes())
    header = 8 + int.from_bytes(data[:8], "little")
    flipped = bytearray(data)
    flipped[header + 1000] ^= 0x10  # a bit of the first tensor's data
    (tmp_path / "flipped.safetensors").write_bytes(bytes(flipped))
    with pytest.raises(CheckpointError, match="sha256"):
        load_policy(tmp_path / "flipped.safetensors")
    at = data.index(b'\\"gamma\\": 0.')  # the record's agent.dqn.gamma, as JSON within the metadata's JSON
    edited = bytearray(data)
    edited[at + 13] = ord("9") if edited[at + 13] != ord("9") else ord("1")  # the digit after "0."
    (tmp_path / "edited.safetensors").write_bytes(bytes(edited))
    with pytest.raises(CheckpointError, match="sha256"):
        load_policy(tmp_path / "edited.safetensors")
    with torch.no_grad():
        next(iter(policy.learner.online.parameters()))[0, 0] = float("nan")
    save_policy(policy, tmp_path / "nan.safetensors")
    with pytest.raises(CheckpointError, match=r"non-finite weights in learner/online/.*\(1 of"):
        load_policy(tmp_path / "nan.safetensors")
    for name in ("flipped", "nan"):  # the CLI says so in one line, exit code 2
        result = CliRunner().invoke(
            cli(), ["evaluate", "--checkpoint", str(tmp_path / f"{name}.safetensors")]
        )
        assert result.exit_code == 2 and "Traceback" not in result.output
        assert ("sha256" if name == "flipped" else "non-finite") in result.output


def test_the_bounds_are_in_every_row_and_can_be_left_out():
    cfg = scenario()
    rows = evaluate(cfg, make_policy("a3@vmax"), 3, seed=2).rows
    for row in rows:
        assert row["comm_optimality"] == pytest.approx(row["comm_return"] / row["comm_oracle"])
        assert 0 <= row["min_ho_rate"] <= row["ho_rate"] and row["oracle_exact"] is True
    plain = evaluate(cfg, make_policy("a3@vmax"), 3, seed=2, bounds=False).rows
    assert [{k: r[k] for k in p} for r, p in zip(rows, plain, strict=True)] == plain  # nothing else changes
    assert "comm_oracle" not in plain[0]


def test_load_policy_refuses_what_is_not_a_checkpoint(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        load_policy(bad)


def cli() -> typer.Typer:
    app = typer.Typer()
    app.command("train")(train_command)
    app.command("evaluate")(evaluate_command)
    return app


def test_train_and_evaluate_commands(tmp_path):
    runner = CliRunner()
    config_file = save_config(scenario(), tmp_path / "small.toml")
    out = tmp_path / "run"
    args = [
        "train",
        "--algo",
        "bdqn",
        "--episodes",
        "2",
        "--seed",
        "3",
        "--target-speed",
        "15",
        "--n-bs",
        "6",
    ]
    result = runner.invoke(cli(), [*args, "--out", str(out), "--config", str(config_file), "--device", "cpu"])
    assert result.exit_code == 0, result.output
    saved = (out / "config.toml").read_text()
    assert 'algo = "bdqn"' in saved and "n_bs = 6" in saved and "target_speed = 15.0" in saved
    assert "seed = 3" in saved and "duration = 4" in saved  # the file's values where no option was given

    result = runner.invoke(
        cli(), ["evaluate", "--checkpoint", str(out / "checkpoint.pt"), "--episodes", "2", "--json"]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["episodes"] == 2 and set(SUMMARY) <= set(summary)

    result = runner.invoke(
        cli(), ["evaluate", "--policy", "sdb", "--episodes", "1", "--config", str(config_file)]
    )
    assert result.exit_code == 0 and "transport_return" in result.output

    args = ["evaluate", "--policy", "a3", "--transport", "vmax", "--episodes", "2", "--json"]
    result = runner.invoke(cli(), [*args, "--config", str(config_file)])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert {"comm_oracle", "comm_optimality", "min_ho_rate"} <= set(summary) and summary[
        "oracle_exact"
    ] is True
    assert 0 < summary["comm_optimality"] <= 1 and summary["min_ho_rate"] <= summary["ho_rate"]
    result = runner.invoke(
        cli(), ["evaluate", "--checkpoint", str(out / "checkpoint.pt"), "--transport", "vmax"]
    )
    assert result.exit_code == 2 and "--transport" in result.output

    result = runner.invoke(cli(), ["evaluate", "--policy", "sdb", "--checkpoint", str(out / "checkpoint.pt")])
    assert result.exit_code == 2
    result = runner.invoke(
        cli(), ["train", "--episodes", "2", "--out", str(out), "--config", str(config_file)]
    )
    assert result.exit_code == 2 and "--resume" in result.output


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without a CUDA GPU")
def test_train_on_a_missing_gpu_is_a_clear_error(tmp_path):
    config_file = save_config(scenario(), tmp_path / "small.toml")
    args = ["train", "--episodes", "1", "--out", str(tmp_path / "run"), "--config", str(config_file)]
    result = CliRunner().invoke(cli(), [*args, "--device", "cuda"])
    assert (
        result.exit_code == 1 and "no CUDA GPU" in result.output
    )  # the machine, not the command: a runtime error


def test_train_prints_json(tmp_path):
    config_file = save_config(scenario(), tmp_path / "small.toml")
    args = [
        "train",
        "--episodes",
        "2",
        "--out",
        str(tmp_path / "run"),
        "--config",
        str(config_file),
        "--json",
    ]
    result = CliRunner().invoke(cli(), args)
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert out["episodes"] == 2 and out["checkpoint"].endswith("checkpoint.pt") and out["wall_s"] > 0


def test_a_checkpoint_keeps_what_its_policy_observes_under_another_config(tmp_path):
    from skylane.agents.evaluation import policy_scenario

    trained = scenario(**{"association.candidate_order": "stable", "observation.sir_trend_db": 3.0})
    out = train(trained, 1, tmp_path / "run", progress=False, tensorboard=False).checkpoint
    # a scenario file that says nothing of the observation: the policy's settings win, the scenario's stay
    file_cfg = scenario(**{"bs.n_bs": 6})
    cfg = policy_scenario(trained, file_cfg, {"bs.n_bs": 6})
    assert (
        cfg.association.candidate_order == "stable"
        and cfg.observation.sir_trend_db == 3.0
        and cfg.bs.n_bs == 6
    )
    # one that sets an observed value differently is refused, naming it, unless asked for
    with pytest.raises(ValueError, match=r"association.candidate_order = 'wr' \(the policy's: 'stable'\)"):
        policy_scenario(trained, file_cfg, {"association.candidate_order": "wr"})
    assert policy_scenario(trained, file_cfg, {"association.candidate_order": "wr"}, True) == file_cfg
    path = tmp_path / "scenario.toml"
    save_config(scenario(), path)  # every key written: candidate_order = "wr", sir_trend_db = 0
    args = ["evaluate", "--checkpoint", str(out), "--config", str(path), "--episodes", "1", "--json"]
    result = CliRunner().invoke(cli(), args)
    assert result.exit_code == 2 and "changes what the policy observes" in result.output, result.output
    assert "--override-observation" in result.output
    result = CliRunner().invoke(cli(), [*args, "--override-observation"])
    assert result.exit_code == 0, result.output
    path.write_text("[bs]\nn_bs = 6\n[episode]\nduration = 4\n")
    result = CliRunner().invoke(cli(), args)
    assert result.exit_code == 0 and json.loads(result.output)["episodes"] == 1, result.output


def test_the_oracle_is_not_exact_under_exit_hysteresis():
    from skylane.experiments.results import Results
    from skylane.paper.report import values_table

    plain = evaluate(scenario(), make_policy("sdb"), 2, seed=0).summary
    hyst = evaluate(
        scenario(**{"association.exit_hysteresis_db": 3.0}), make_policy("sdb"), 2, seed=0
    ).summary
    assert plain["oracle_exact"] is True and hyst["oracle_exact"] is False
    row = {"cell": "c", "target_speed": 10.0, "n_bs": 8, "seed": 0, "episode": 0, "comm_return": 1.0,
           "comm_oracle": 1.1, "comm_optimality": 1 / 1.1}  # fmt: skip
    rows = [{**row, "algo": "sdb", "oracle_exact": True}, {**row, "algo": "a3", "oracle_exact": False}]
    table = "\n".join(values_table(Results([], rows)))
    assert "(exact)" in table.splitlines()[-1] and "(not exact)" in table.splitlines()[-2]
