"""Hostile input as properties (issue 29's probe classes): names, budgets, replay sizes and config files drawn by
Hypothesis. Each is either refused with a one-line message (ValueError; exit code 2 on the CLI) or accepted and
usable: never a traceback, never a value the run then cannot use."""

from __future__ import annotations

import math

import tomli_w
from hypothesis import example, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from skylane.cli import app
from skylane.cli.common import MAX_EPISODES
from skylane.cli.experiments import MAX_SEEDS
from skylane.config import ConfigError, SkylaneConfig, with_overrides
from skylane.experiments.store import _parse
from skylane.folders import check_name, inside

runner = CliRunner()
FAST = settings(max_examples=40, deadline=None)
names = st.one_of(
    st.text(max_size=70),
    st.text(alphabet="abc.@-_|/\\ \n19", max_size=12),
    st.sampled_from(["sdb", "a3@vmax", "nan", "Inf", "1e3", "True", "none", "..", "../x", "ok.name-1"]),
)


def _refused_in_one_line(run) -> str:
    try:
        run()
    except ValueError as err:  # BadName, ConfigError: one line that says what is wrong
        assert "\n" not in str(err) and len(str(err)) < 400, str(err)
        return str(err)
    return ""


@FAST
@given(names)
@example("a3@vmax")
@example("../../x")
def test_a_name_is_refused_or_safe_as_a_path_a_csv_value_and_a_table_cell(tmp_path_factory, name):
    if _refused_in_one_line(lambda: check_name(name)):
        return
    root = tmp_path_factory.getbasetemp() / "out"
    assert inside(root / "cells", root / "cells" / f"{name}-bddqn-v10-bs5-s0-0123456789abcdef")
    assert _parse(name) == name  # read back from a table as the same string
    assert not set(name) & set("|\n\r/\\ ") and not name.startswith((".", "-"))


@FAST
@given(st.dictionaries(names, st.just({"config": {"agent": {"dqn": {"lr": 1e-3}}}}), min_size=1, max_size=3))
def test_a_variants_file_loads_only_valid_names(tmp_path_factory, tables):
    from skylane.paper.study import load_variants

    path = tmp_path_factory.mktemp("v") / "mine.toml"
    path.write_text(tomli_w.dumps(tables))
    loaded: dict = {}
    if _refused_in_one_line(lambda: loaded.update(load_variants(path))):
        return
    for name in tables:
        assert check_name(name) == name and name in loaded


@FAST
@given(
    buffer_size=st.integers(1, 5000),
    learning_starts=st.integers(0, 5000),
    batch_size=st.integers(1, 5000),
)
def test_a_replay_that_is_accepted_can_make_updates(buffer_size, learning_starts, batch_size):
    changes = {"agent.dqn.buffer_size": buffer_size, "agent.dqn.learning_starts": learning_starts}
    changes["agent.dqn.batch_size"] = batch_size
    try:
        dqn = with_overrides(SkylaneConfig(), changes).agent.dqn
    except ConfigError as err:
        assert "buffer_size" in str(err)
        return
    assert dqn.buffer_size >= max(dqn.batch_size, dqn.learning_starts)


@FAST
@example(flag="--episodes", value=1_000_001)  # past the cap: refused, not run for ever
@given(
    flag=st.sampled_from(["--seeds", "--episodes", "--eval-episodes"]),
    value=st.one_of(st.integers(-(10**12), 10**12), st.integers(-3, 3)),
)
def test_a_sweeps_budget_flag_is_refused_or_used_as_given(tmp_path_factory, flag, value):
    out = tmp_path_factory.mktemp("sweep") / "out"
    res = runner.invoke(app, ["sweep", "--out", str(out), "--algo", "sdb", "--dry-run", flag, str(value)])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    usable = 1 <= value <= (MAX_SEEDS if flag == "--seeds" else MAX_EPISODES)
    assert res.exit_code == (0 if usable else 2), (flag, value, res.output)
    if usable and flag == "--seeds":
        assert len(res.output.strip().splitlines()) == value  # one cell per seed, none dropped or added


toml_values = st.recursive(
    st.one_of(st.integers(-(10**6), 10**6), st.floats(allow_nan=True), st.booleans(), st.text(max_size=8)),
    lambda inner: st.lists(inner, max_size=3),
    max_leaves=4,
)


@settings(max_examples=30, deadline=None)
@given(
    field=st.sampled_from([
        "bs.n_bs", "uavs.target_speed", "uavs.target_speeds", "uavs.spawn_x_m", "episode.duration",
        "agent.dqn.buffer_size", "agent.dqn.batch_size", "association.quota", "observation.sir_range_db",
    ]),
    value=toml_values,
)  # fmt: skip
def test_a_config_value_is_refused_by_name_or_loads(tmp_path_factory, field, value):
    section, key = field.rsplit(".", 1)
    table: dict = {}
    node = table
    for part in section.split("."):
        node = node.setdefault(part, {})
    node[key] = value
    path = tmp_path_factory.mktemp("c") / "c.toml"
    try:
        path.write_text(tomli_w.dumps(table))
    except (TypeError, ValueError):  # not representable in TOML
        return
    from skylane.config import load_config

    message = _refused_in_one_line(lambda: load_config(path))
    if message:
        assert key in message or "<file>" in message, message
    elif isinstance(value, float) and not math.isfinite(value):
        raise AssertionError(f"{field} = {value} accepted")
