"""Sweeps (skylane.experiments.sweep/store/executors): resume, failures, retries, atomic writes, executors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments_fakes import FAIL_FLAG, fake_run, flaky_run
from skylane.experiments import store as store_module
from skylane.experiments.executors import InlineExecutor
from skylane.experiments.grid import GridSpec
from skylane.experiments.store import CellOutcome, ResultStore, read_rows
from skylane.experiments.sweep import run_sweep
from skylane.files import atomic_write_text

SPEC = GridSpec(
    algos=("bddqn", "ddqn", "sdb"),
    target_speeds=(10.0,),
    n_bs=(15,),
    seeds=(0, 1),
    episodes=6,
    eval_episodes=3,
)


def counting(calls):
    def run(cell, work_dir):
        calls.append(cell.label)
        return fake_run(cell, work_dir)

    return run


def test_sweep_writes_tidy_tables_and_resume_skips_finished_cells(tmp_path):
    calls: list[str] = []
    cells = SPEC.cells()
    report = run_sweep(cells, tmp_path, run_cell=counting(calls), executor=InlineExecutor(), progress=False)
    assert report.ok and len(report.ran) == 6 and sorted(calls) == sorted(c.label for c in cells)
    train = read_rows(report.tables["train"])
    evals = read_rows(report.tables["eval"])
    # one row per (cell, episode): 2 learned algos x 2 seeds x 6 episodes; 6 cells x 3 evaluation episodes
    assert len(train) == 2 * 2 * 6 and len(evals) == 6 * 3
    assert {"cell", "algo", "target_speed", "n_bs", "seed", "episode", "transport_return"} <= set(train[0])
    assert sorted({r["episode"] for r in evals}) == [0, 1, 2]

    calls.clear()
    again = run_sweep(cells, tmp_path, run_cell=counting(calls), executor=InlineExecutor(), progress=False)
    assert calls == [] and len(again.skipped) == 6 and not again.ran
    assert read_rows(again.tables["eval"]) == evals

    # a lost result (a cell killed before its result.json) is the only cell that runs again
    lost = cells[2]
    (ResultStore(tmp_path).cell_dir(lost) / "result.json").unlink()
    run_sweep(cells, tmp_path, run_cell=counting(calls), executor=InlineExecutor(), progress=False)
    assert calls == [lost.label]


def test_cells_run_seed_major_then_longest_first(tmp_path):
    # a sweep stopped part-way should hold the first seeds of every configuration, baselines included
    calls: list[str] = []
    run_sweep(SPEC.cells(), tmp_path, run_cell=counting(calls), executor=InlineExecutor(), progress=False)
    assert calls == [
        "bddqn-v10-bs15-s0",
        "ddqn-v10-bs15-s0",
        "sdb-v10-bs15-s0",
        "bddqn-v10-bs15-s1",
        "ddqn-v10-bs15-s1",
        "sdb-v10-bs15-s1",
    ]


def test_failing_cell_is_recorded_and_retried(tmp_path):
    cells = SPEC.cells()
    ResultStore(tmp_path).claim()  # skylane's folder, with the test's flag beside its files
    (tmp_path / FAIL_FLAG).write_text("")
    report = run_sweep(cells, tmp_path, run_cell=flaky_run, executor=InlineExecutor(), progress=False)
    store = ResultStore(tmp_path)
    ddqn = [c for c in cells if c.algo == "ddqn"]
    assert sorted(report.failed) == sorted(c.key for c in ddqn) and len(report.ran) == 4
    failure = store.read_failure(ddqn[0])
    assert failure["status"] == "failed" and "RuntimeError: ddqn exploded on purpose" in failure["error"]
    assert "Traceback (most recent call last)" in failure["error"] and "flaky_run" in failure["error"]
    assert not store.is_done(ddqn[0]) and store.is_failed(ddqn[0])

    # without --retry-failed the failures are reported, not re-run
    (tmp_path / FAIL_FLAG).unlink()
    again = run_sweep(cells, tmp_path, run_cell=flaky_run, executor=InlineExecutor(), progress=False)
    assert not again.ran and sorted(again.failed) == sorted(report.failed)

    retried = run_sweep(
        cells, tmp_path, run_cell=flaky_run, executor=InlineExecutor(), retry_failed=True, progress=False
    )
    assert retried.ok and sorted(retried.ran) == sorted(c.key for c in ddqn)
    assert store.is_done(ddqn[0]) and not (store.cell_dir(ddqn[0]) / "failed.json").exists()
    assert len(read_rows(retried.tables["eval"])) == 6 * 3


def test_atomic_write_keeps_the_old_file_when_interrupted(tmp_path, monkeypatch):
    target = tmp_path / "result.json"
    atomic_write_text(target, "old")

    def crash(src, dst):
        raise KeyboardInterrupt  # killed between writing the temporary file and moving it into place

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(target, "new")
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_result_json_is_written_last(tmp_path, monkeypatch):
    cell = SPEC.cells()[0]
    store = ResultStore(tmp_path)
    outcome = CellOutcome(cell.key, True, 1.0, [{"a": 1}], [{"a": 2}], {"x": 1.0})
    real = store_module.atomic_write

    def fail_on_eval(path, write):
        if path.name == "eval.csv.gz":
            raise OSError("disk full")
        return real(path, write)

    monkeypatch.setattr(store_module, "atomic_write", fail_on_eval)
    with pytest.raises(OSError):
        store.write_outcome(cell, outcome)
    assert not store.is_done(cell)  # train.csv is there, but without result.json the cell is pending
    assert store.pending([cell]) == [cell]
    monkeypatch.setattr(store_module, "atomic_write", real)
    store.write_outcome(cell, outcome)
    assert store.is_done(cell) and json.loads((store.cell_dir(cell) / "result.json").read_text())[
        "summary"
    ] == {"x": 1.0}


KILL_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from experiments_fakes import slow_run
from skylane.experiments.executors import LocalExecutor
from skylane.experiments.grid import GridSpec
from skylane.experiments.sweep import run_sweep

cells = GridSpec(algos=("sdb",), seeds=tuple(range(8)), eval_episodes=2).cells()
run_sweep(cells, {out!r}, run_cell=slow_run, executor=LocalExecutor(workers=1), progress=False)
"""


def test_killed_sweep_loses_only_the_cell_in_flight(tmp_path):
    out = tmp_path / "sweep"
    script = KILL_SCRIPT.format(tests=str(Path(__file__).parent), out=str(out))
    proc = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True)
    cells = GridSpec(algos=("sdb",), seeds=tuple(range(8)), eval_episodes=2).cells()
    store = ResultStore(out)
    deadline = time.monotonic() + 60
    while not any(store.is_done(c) for c in cells):  # the first cell is recorded
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    done = [c for c in cells if store.is_done(c)]
    assert proc.returncode != 0 and 1 <= len(done) < len(cells)
    assert not any(store.is_failed(c) for c in cells)  # an interrupted cell is not a failure
    # the worker of the cell in flight was stopped with the sweep
    pids = {
        int((store.work_dir(c) / "pid").read_text()) for c in cells if (store.work_dir(c) / "pid").exists()
    }
    time.sleep(0.5)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    calls: list[str] = []
    report = run_sweep(cells, out, run_cell=counting(calls), executor=InlineExecutor(), progress=False)
    assert sorted(calls) == sorted(c.label for c in cells if c not in done) and report.ok


def test_cell_tables_are_gzipped_deterministically_and_old_plain_ones_still_read(tmp_path):
    import gzip

    cell = SPEC.cells()[0]
    store = ResultStore(tmp_path)
    outcome = CellOutcome(cell.key, True, 1.0, [{"a": 1.5}], [{"b": 2}], {"x": 1.0})
    store.write_outcome(cell, outcome)
    folder = store.cell_dir(cell)
    first = (folder / "train.csv.gz").read_bytes()
    store.write_outcome(cell, outcome)
    assert (folder / "train.csv.gz").read_bytes() == first  # no time stamp in the gzip header
    assert store.cell_rows(cell, "train")[0]["a"] == 1.5 and not (folder / "train.csv").exists()
    # a cell written before the compression: its plain CSV is read the same way
    text = gzip.decompress((folder / "eval.csv.gz").read_bytes()).decode()
    (folder / "eval.csv.gz").unlink()
    (folder / "eval.csv").write_text(text)
    assert store.cell_rows(cell, "eval") == [{**cell.columns(), "episode": 0, "b": 2}]
