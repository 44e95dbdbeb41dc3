"""The numbers a refactor must not change, against tests/fixtures/regression.json (tools/regression_values.py).

The fixture holds the portable values only: the rule evaluations and a training run whose actions are all random,
which another CPU reproduces up to its rounding; the tolerances allow that (1e-9 relative for the simulator, 1e-4
for the network's weights after a few hundred updates) and nothing more. A same-CPU, byte-for-byte comparison of a
greedy training run is the tool's own job (see its docstring).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "regression.json"


def _tool():
    spec = importlib.util.spec_from_file_location(
        "regression_values", ROOT / "tools" / "regression_values.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _close(got, want, rel, path=""):
    if isinstance(want, dict):
        assert set(got) == set(want), path
        for key in want:
            _close(got[key], want[key], rel, f"{path}.{key}")
    else:
        assert got == pytest.approx(want, rel=rel, abs=1e-12), path


@pytest.mark.slow
def test_the_recorded_numbers_come_out_again():
    want = json.loads(FIXTURE.read_text())["portable"]
    got = _tool().portable_values()
    _close(got["rules"], want["rules"], 1e-9, "rules")
    run, ref = got["bddqn_random_actions"], want["bddqn_random_actions"]
    _close(
        run["train"], ref["train"], 1e-9, "train"
    )  # random actions: the episodes are the simulator's alone
    assert run["updates"] == ref["updates"]
    _close({k: run[k] for k in ("weights_sum", "weights_abs_sum")},
           {k: ref[k] for k in ("weights_sum", "weights_abs_sum")}, 1e-4, "weights")  # fmt: skip
