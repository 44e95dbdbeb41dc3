"""Bad input through the commands: a message naming the culprit, never a traceback; and one progress library."""

from __future__ import annotations

import ast
from pathlib import Path

from typer.testing import CliRunner

from skylane.cli import app

runner = CliRunner()
BINARY = b"\x89PNG\r\n\x1a\n\xff\xfe\x00"


def test_a_binary_config_is_named_by_every_command(tmp_path):
    bad = tmp_path / "weird.toml"
    bad.write_bytes(BINARY)
    for args in (
        ["config", "show", str(bad)],
        ["train", "--config", str(bad), "--out", str(tmp_path / "run"), "--episodes", "1"],
        ["evaluate", "--policy", "sdb", "--config", str(bad), "--episodes", "1"],
        ["sweep", "--config", str(bad), "--out", str(tmp_path / "sweep"), "--algo", "sdb", "--workers", "0"],
    ):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        assert "weird.toml" in res.output and "UTF-8" in res.output, (args, res.output)
        assert res.exception is None or isinstance(res.exception, SystemExit), (args, res.exception)


def test_the_report_says_what_bit_identity_covers(tmp_path):
    from skylane.paper.report import render_report

    text = render_report([], {"machine": "AMD EPYC", "budget": {}}, {}, [])
    assert "Bit-identical results hold on the same CPU model only" in text and "AMD EPYC" in text


def test_one_progress_library():
    src = Path(__file__).parents[1] / "src" / "skylane"
    for path in src.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n.split(".")[0] == "tqdm" for n in names), path  # rich draws every bar


def test_a_replay_too_small_to_learn_is_refused_at_load(tmp_path):
    import pytest

    from skylane.config import ConfigError, SkylaneConfig, with_overrides

    for overrides in ({"agent.dqn.buffer_size": 999}, {"agent.dqn.buffer_size": 16, "agent.dqn.learning_starts": 0,
                                                      "agent.dqn.batch_size": 32}):  # fmt: skip
        with pytest.raises(ConfigError, match=r"buffer_size.*no update"):
            with_overrides(SkylaneConfig(), overrides)
    bad = tmp_path / "small.toml"
    bad.write_text("[agent.dqn]\nbuffer_size = 500\n")
    res = runner.invoke(app, ["config", "validate", str(bad)])
    assert res.exit_code == 2 and "buffer_size" in res.output and "learning_starts (1000)" in res.output


def test_validate_catches_what_the_run_would_reject(tmp_path):
    for text, shown in (
        ("[uavs]\ntarget_speeds = [10]\n", "target_speeds"),
        ("[uavs]\ntarget_speeds = [5, 10, 20, 30]\n", "evenly spaced"),
        ("[uavs]\nspawn_x_m = [300, 301]\n", "cannot place"),
    ):
        path = tmp_path / "c.toml"
        path.write_text(text)
        res = runner.invoke(app, ["config", "validate", str(path)])
        assert res.exit_code == 2 and shown in res.output and "c.toml" in res.output, (text, res.output)
        assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    path.write_text("[uavs]\nspawn_x_m = [250, 550]\n")
    assert runner.invoke(app, ["config", "validate", str(path)]).exit_code == 0


def test_budget_flags_out_of_range_are_refused_not_replaced(tmp_path):
    for args in (["--seeds", "0"], ["--seeds", "-2"], ["--episodes", "0"], ["--episodes", "-1"],
                 ["--eval-episodes", "-1"], ["--seeds", "2000000000"], ["--seeds", "1000001"]):  # fmt: skip
        for command in (["reproduce"], ["study", "ablations"], ["sweep", "--algo", "sdb"]):
            res = runner.invoke(app, [*command, "--out", str(tmp_path / "out"), "--workers", "0", *args])
            assert res.exit_code == 2 and args[0] in res.output, (command, args, res.output)
    assert not (tmp_path / "out").exists()


def test_episode_counts_beyond_any_run_are_refused_not_run_for_ever(tmp_path):
    huge = "99999999999999999999"
    for args in (
        ["evaluate", "--policy", "sdb", "--episodes", huge],
        ["train", "--out", str(tmp_path / "t"), "--episodes", huge],
        ["sweep", "--algo", "sdb", "--out", str(tmp_path / "s"), "--eval-episodes", huge],
        ["sweep", "--algo", "bddqn", "--out", str(tmp_path / "s"), "--episodes", "1000001"],
        ["reproduce", "--out", str(tmp_path / "r"), "--eval-episodes", "1000001"],
        ["study", "ablations", "--out", str(tmp_path / "a"), "--episodes", huge],
    ):
        res = runner.invoke(app, args)
        assert res.exit_code == 2 and "1000000" in res.output and "episodes" in res.output, (args, res.output)
    assert not any(tmp_path.iterdir())


def _no_traceback(res) -> None:
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert "Traceback" not in res.output and len(res.output.strip().splitlines()) <= 6, (
        res.output
    )  # a usage error: 5 lines


def test_hostile_files_are_named_in_one_line(tmp_path):
    import os

    cases = {
        "deep.toml": "x = " + "[" * 5000 + "]" * 5000 + "\n",
        "big.toml": f'[bs]\nn_bs = "{"9" * 1_000_000}"\n',
        "grid5.toml": "grid = 5\n",
        "gridconfig.toml": "[grid]\nconfig = 5\n",
        "long.toml": "[episode]\nduration = 100000\n",
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
    os.mkfifo(tmp_path / "fifo.toml")
    for args in (
        ["config", "validate", str(tmp_path / "deep.toml")],
        ["config", "validate", str(tmp_path / "big.toml")],
        ["config", "validate", str(tmp_path / "long.toml")],
        ["config", "validate", str(tmp_path / "fifo.toml")],
        ["config", "validate", "/dev/urandom"],
        ["sweep", "--grid", str(tmp_path / "grid5.toml"), "--out", str(tmp_path / "o"), "--workers", "0"],
        [
            "sweep",
            "--grid",
            str(tmp_path / "gridconfig.toml"),
            "--out",
            str(tmp_path / "o"),
            "--workers",
            "0",
        ],
    ):
        res = runner.invoke(app, args)
        _no_traceback(res)
        assert len(res.output) < 1000, (args, len(res.output))
    bom = tmp_path / "bom.toml"
    bom.write_bytes("\ufeff[bs]\nn_bs = 10\n".encode())
    assert runner.invoke(app, ["config", "validate", str(bom)]).exit_code == 0
    variants = tmp_path / "v.toml"
    variants.write_text("[mine]\nconfig = 7\n")
    _no_traceback(
        runner.invoke(app, ["study", "ablations", "--out", str(tmp_path / "s"), "--variants", str(variants)])
    )


def test_bad_options_of_render_plot_and_evaluate_are_named(tmp_path):
    import torch

    from skylane.agents import train
    from skylane.config import SkylaneConfig, save_config, with_overrides

    for args in (
        ["render", "--seed", "-1", "--out", str(tmp_path / "a.gif")],
        ["plot", "radio", "--seed", "-1", "--out", str(tmp_path / "p")],
        ["render", "--frame", str(tmp_path / "x.txt"), "--out", str(tmp_path / "a.gif")],
        ["render", "--frame", str(tmp_path), "--out", str(tmp_path / "a.gif")],
    ):
        _no_traceback(runner.invoke(app, args))
    (tmp_path / "a_file").write_text("")
    res = runner.invoke(
        app, ["render", "--out", str(tmp_path / "a_file" / "a.gif")]
    )  # a GIF that cannot be written
    _no_traceback(res)
    assert "cannot write" in res.output and "Exception ignored" not in res.output
    small = {"episode.duration": 3, "bs.n_bs": 6, "agent.dqn.learning_starts": 4, "agent.dqn.buffer_size": 50,
             "agent.dqn.hidden": [8], "agent.dqn.value_hidden": 4, "agent.dqn.advantage_hidden": 4}  # fmt: skip
    run = train(
        with_overrides(SkylaneConfig(), small), 1, tmp_path / "run", progress=False, tensorboard=False
    )
    for args in (["--target-speed", "99"], ["--n-bs", "0"]):
        _no_traceback(
            runner.invoke(app, ["evaluate", "--checkpoint", str(run.checkpoint), "--episodes", "1", *args])
        )
    state = torch.load(run.checkpoint, weights_only=True)
    for key in ("architecture", "config"):
        broken = tmp_path / f"no_{key}.pt"
        torch.save({k: v for k, v in state.items() if k != key}, broken)
        for args in (["evaluate", "--checkpoint", str(broken), "--episodes", "1"],
                     ["render", "--checkpoint", str(broken), "--out", str(tmp_path / "b.gif")]):  # fmt: skip
            res = runner.invoke(app, args)
            _no_traceback(res)
            assert "no_" in res.output, res.output
    save_config(with_overrides(SkylaneConfig(), small), tmp_path / "c.toml")
    bad = dict(state, config={**state["config"], "agent": {**state["config"]["agent"], "algo": "nope"}})
    torch.save(bad, tmp_path / "algo.pt")
    _no_traceback(
        runner.invoke(app, ["evaluate", "--checkpoint", str(tmp_path / "algo.pt"), "--episodes", "1"])
    )


def test_an_unreachable_ray_address_fails_within_seconds(tmp_path):
    import time

    start = time.perf_counter()
    res = runner.invoke(app, ["sweep", "--out", str(tmp_path / "o"), "--algo", "sdb", "--backend", "ray",
                              "--address", "127.0.0.1:1"])  # fmt: skip
    _no_traceback(res)
    assert "does not answer" in res.output and time.perf_counter() - start < 30


def test_parquet_without_pyarrow_is_a_message_on_the_cli(tmp_path, no_pyarrow):
    res = runner.invoke(app, ["sweep", "--out", str(tmp_path / "o"), "--algo", "sdb", "--workers", "0",
                              "--eval-episodes", "1", "--format", "parquet"])  # fmt: skip
    _no_traceback(res)
    assert "pyarrow" in res.output and not (tmp_path / "o" / "cells").exists()
