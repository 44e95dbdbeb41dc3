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
    from skylane.experiments.report import render_report

    text = render_report([], {"machine": "AMD EPYC", "budget": {}}, {}, [])
    assert "Bit-identical results hold on the same CPU model only" in text and "AMD EPYC" in text


def test_one_progress_library():
    src = Path(__file__).parents[1] / "src" / "skylane"
    for path in src.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n.split(".")[0] == "tqdm" for n in names), path  # rich draws every bar
