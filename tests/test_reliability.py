"""Nothing lost, nothing run twice, every bad input named: the failure modes found by hostile testing, each with the
test that failed before its fix."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from experiments_fakes import fake_run
from skylane.agents import train
from skylane.agents.checkpoint import CheckpointError
from skylane.cli.agents import train_command
from skylane.config import ConfigError, SkylaneConfig, load_config, with_overrides
from skylane.experiments.executors import InlineExecutor, make_executor
from skylane.experiments.grid import GridSpec, load_grid
from skylane.experiments.store import FolderLocked, ResultStore
from skylane.experiments.sweep import run_sweep
from skylane.files import atomic_write_text

TINY = {"episode.duration": 4, "bs.n_bs": 6, "agent.dqn.learning_starts": 8, "agent.dqn.buffer_size": 100}
TINY |= {"agent.dqn.hidden": [8, 8], "agent.dqn.value_hidden": 4, "agent.dqn.advantage_hidden": 4}


def tiny() -> SkylaneConfig:
    return with_overrides(SkylaneConfig(), TINY)


# --------------------------------------------------------------------------------------------------- training
def test_resume_without_its_metrics_csv_is_an_error(tmp_path):
    train(tiny(), 2, tmp_path, progress=False, tensorboard=False)
    (tmp_path / "metrics.csv").unlink()
    with pytest.raises(CheckpointError, match=r"metrics\.csv is missing.*2 episodes"):
        train(tiny(), 4, tmp_path, resume=True, progress=False, tensorboard=False)


def test_a_resumed_metrics_csv_has_one_line_ending(tmp_path):
    train(tiny(), 2, tmp_path, progress=False, tensorboard=False)
    train(tiny(), 4, tmp_path, resume=True, progress=False, tensorboard=False)
    data = (tmp_path / "metrics.csv").read_bytes()
    assert b"\r" not in data and data.count(b"\n") == 5  # header + 4 episodes


def test_a_killed_checkpoint_write_leaves_no_temp_file_behind(tmp_path):
    train(tiny(), 2, tmp_path, progress=False, tensorboard=False)
    stale = tmp_path / ".checkpoint.pt.abc123.tmp"  # what a SIGKILL during save_checkpoint leaves
    stale.write_bytes(b"half a checkpoint")
    train(tiny(), 3, tmp_path, resume=True, progress=False, tensorboard=False)
    assert not stale.exists()


def test_train_resume_on_an_empty_folder_is_an_error(tmp_path):
    app = typer.Typer()
    app.command()(train_command)
    result = CliRunner().invoke(app, ["--out", str(tmp_path / "empty"), "--resume", "--episodes", "1"])
    assert result.exit_code == 2 and "holds no checkpoint.pt to resume" in result.output


def test_atomic_writes_reach_the_disk_before_the_rename(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: synced.append(fd) or real(fd))
    atomic_write_text(tmp_path / "result.json", "{}")
    assert len(synced) == 2  # the file, then its folder (the rename)
    assert (tmp_path / "result.json").read_text() == "{}"


# ----------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("speed", [99.0, 12.0])
def test_a_target_speed_off_the_set_points_is_refused(speed):
    with pytest.raises(
        ConfigError, match=r"uavs.target_speed.*one of target_speeds \[5.0, 10.0, 15.0, 20.0\]"
    ):
        with_overrides(SkylaneConfig(), {"uavs.target_speed": speed})


def test_an_empty_trunk_is_refused_at_load_time(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[agent]\nhidden = []\n")
    with pytest.raises(ConfigError, match=r"agent.dqn.hidden"):
        load_config(path)


def test_a_binary_config_file_is_named_not_a_traceback(tmp_path):
    path = tmp_path / "c.toml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(ConfigError, match="UTF-8 TOML text file"):
        load_config(path)
    from skylane.cli import app

    result = CliRunner().invoke(app, ["config", "validate", str(path)])
    assert result.exit_code == 2 and "UTF-8" in result.output


@pytest.mark.parametrize(("value", "shown"), [("2.5", "2.5"), ('"ten"', "'ten'"), ("0", "0")])
def test_grid_episodes_must_be_a_positive_integer(tmp_path, value, shown):
    path = tmp_path / "g.toml"
    path.write_text(f"[grid]\nalgos = ['sdb']\nepisodes = {value}\n")
    with pytest.raises(ValueError, match=f"grid 'episodes' = {shown} is invalid: allowed an integer >= 1"):
        load_grid(path)


def test_no_workers_with_ray_is_refused_not_taken_as_every_core(tmp_path):
    from skylane.cli import app

    args = ["sweep", "--algo", "sdb", "--out", str(tmp_path / "out"), "--backend", "ray", "--workers", "0"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2 and "--workers 0" in res.output and "local only" in res.output, res.output
    assert not (tmp_path / "out").exists()


def test_negative_workers_are_refused():
    with pytest.raises(ValueError, match="workers = -1 is invalid"):
        make_executor("local", workers=-1)


def test_parquet_without_pyarrow_fails_before_any_cell_runs(tmp_path, no_pyarrow):
    ran = []
    cells = GridSpec(algos=("sdb",), eval_episodes=2).cells()
    with pytest.raises(ValueError, match="pyarrow"):
        run_sweep(cells, tmp_path, run_cell=lambda c, w: ran.append(c) or fake_run(c, w), executor=InlineExecutor(),
                  progress=False, table_format="parquet")  # fmt: skip
    assert not ran
    with pytest.raises(ValueError, match="xlsx"):
        run_sweep(
            cells, tmp_path, run_cell=fake_run, executor=InlineExecutor(), progress=False, table_format="xlsx"
        )


# ------------------------------------------------------------------------------------------- one sweep at a time
def test_a_second_sweep_on_a_locked_folder_fails_at_once_naming_the_holder(tmp_path):
    code = textwrap.dedent(
        f"""
        import time
        from skylane.experiments.store import ResultStore
        with ResultStore({str(tmp_path)!r}).locked():
            print("locked", flush=True)
            time.sleep(60)
        """
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        cells = GridSpec(algos=("sdb",), eval_episodes=2).cells()
        start = time.perf_counter()
        with pytest.raises(FolderLocked, match=f"pid {holder.pid} on host"):
            run_sweep(cells, tmp_path, run_cell=fake_run, executor=InlineExecutor(), progress=False)
        assert time.perf_counter() - start < 5
        assert not ResultStore(tmp_path).is_done(cells[0])
    finally:
        holder.kill()
        holder.wait()
    # the holder died without unlocking: the OS released its lock, and the folder is usable again
    report = run_sweep(cells, tmp_path, run_cell=fake_run, executor=InlineExecutor(), progress=False)
    assert report.ok and len(report.ran) == 1


def test_the_lock_is_reentrant_within_a_process(tmp_path):
    store = ResultStore(tmp_path)
    with store.locked(), store.locked():
        assert (tmp_path / ".lock").read_text().startswith(f"pid {os.getpid()} ")


# ------------------------------------------------------------------------------------------ orphaned workers
@pytest.mark.slow
def test_workers_die_with_a_killed_sweep(tmp_path):
    tests = Path(__file__).parent
    out = tmp_path / "out"  # the script beside it: a results folder holds only what skylane writes
    code = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(tests)!r})
        from experiments_fakes import sleepy_run
        from skylane.experiments.executors import LocalExecutor
        from skylane.experiments.grid import GridSpec
        from skylane.experiments.sweep import run_sweep
        if __name__ == "__main__":
            run_sweep(GridSpec(algos=("sdb",), seeds=(0, 1), eval_episodes=2).cells(), {str(out)!r},
                      run_cell=sleepy_run, executor=LocalExecutor(2), progress=False)
        """
    )
    script = tmp_path / "sweep.py"
    script.write_text(code)
    parent = subprocess.Popen([sys.executable, str(script)], env={**os.environ, "PYTHONPATH": str(tests)})
    pids: list[int] = []
    deadline = time.time() + 60
    while len(pids) < 2 and time.time() < deadline:
        pids = [int(p.read_text()) for p in out.glob("cells/*/work/pid") if p.read_text()]
        time.sleep(0.2)
    assert len(pids) == 2, "the workers never started their cells"
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 10
    alive = pids
    while alive and time.time() < deadline:
        alive = [p for p in pids if _alive(p)]
        time.sleep(0.2)
    assert not alive, f"workers {alive} outlived their sweep"
    assert not list(out.glob("cells/*/result.json"))  # nothing half-recorded


def _children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (dead, not yet reaped) counts as dead
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False


FAULT_SWEEP = """
import sys
sys.path.insert(0, {tests!r})
from experiments_fakes import slow_fake_run
from skylane.experiments.executors import LocalExecutor
from skylane.experiments.grid import GridSpec
from skylane.experiments.sweep import run_sweep
if __name__ == "__main__":
    cells = GridSpec(algos=("sdb", "a3", "bddqn"), n_bs=(5, 15), seeds=(0, 1), episodes=3, eval_episodes=2).cells()
    run_sweep(cells, sys.argv[1], run_cell=slow_fake_run, executor=LocalExecutor(2), progress=False,
              retry_failed=True)
"""


@pytest.mark.slow
def test_sweeps_killed_at_random_points_lose_nothing_and_run_nothing_twice(tmp_path):
    import random

    from experiments_fakes import fake_run as plain
    from skylane.experiments.store import read_rows

    tests = Path(__file__).parent
    script = tmp_path / "sweep.py"
    script.write_text(FAULT_SWEEP.format(tests=str(tests)))
    out = tmp_path / "out"
    cells = GridSpec(
        algos=("sdb", "a3", "bddqn"), n_bs=(5, 15), seeds=(0, 1), episodes=3, eval_episodes=2
    ).cells()
    rng = random.Random(7)
    watched = 0
    for attempt in range(20):
        proc = subprocess.Popen([sys.executable, str(script), str(out)])
        # the kill point is random within the sweep's working time, counted from when its workers are up: a loaded
        # machine can take seconds to start Python, import skylane and fork the pool, and a kill before that tests
        # nothing of the workers
        up = time.time() + 60
        while len(_children(proc.pid)) < 3 and proc.poll() is None and time.time() < up:
            time.sleep(0.05)
        time.sleep(rng.uniform(0.0, 1.7))
        if rng.random() < 0.5:  # a worker first (its cells in flight are recorded as failed, then retried)
            pids = [int(p) for f in out.glob("cells/*/work/pids") for p in f.read_text().split()]
            live = [p for p in pids if _alive(p)]
            if live:
                os.kill(rng.choice(live), signal.SIGKILL)
                time.sleep(rng.uniform(0.0, 0.5))
        children = _children(proc.pid)  # the workers and multiprocessing's resource tracker
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = (
            time.time() + 15
        )  # the watchdog polls every 0.5 s; a loaded machine may be slow to schedule it
        while any(_alive(p) for p in children) and time.time() < deadline:
            time.sleep(0.1)
        orphans = [p for p in children if _alive(p)]
        assert not orphans, f"attempt {attempt}: processes {orphans} outlived their sweep"
        watched += len(children) >= 3  # two workers and the tracker were up when the sweep died
    assert watched >= 10
    proc = subprocess.run([sys.executable, str(script), str(out)], timeout=120)
    assert proc.returncode == 0
    store = ResultStore(out)
    assert all(store.is_done(c) for c in cells)
    # the same tables as one uninterrupted run (each cell once, none half-written)
    clean = tmp_path / "clean"
    run_sweep(cells, clean, run_cell=plain, executor=InlineExecutor(), progress=False)
    for kind in ("train", "eval"):
        key = lambda r: (r["cell"], r["episode"])  # noqa: E731
        got = sorted(read_rows(out / f"{kind}_episodes.csv"), key=key)
        want = sorted(read_rows(clean / f"{kind}_episodes.csv"), key=key)
        assert got == want, kind


def _scalars(tb_dir: Path, tag: str) -> list[int]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tb_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return [e.step for e in acc.Scalars(tag)] if tag in acc.Tags()["scalars"] else []


def test_a_killed_and_resumed_run_logs_each_step_once(tmp_path, monkeypatch):
    from skylane.agents import training

    real_step = training.TrainingRun.step
    calls = {"rows": 0}

    def dies_after_three_episodes(self):
        rows, losses = real_step(self)
        calls["rows"] += len(rows)
        if calls["rows"] >= 3:
            raise KeyboardInterrupt("SIGKILL stand-in: no final checkpoint")
        return rows, losses

    monkeypatch.setattr(training.TrainingRun, "step", dies_after_three_episodes)
    with pytest.raises(KeyboardInterrupt):
        train(tiny(), 6, tmp_path, progress=False, checkpoint_every=2)  # checkpoint after episode 2 only
    monkeypatch.setattr(training.TrainingRun, "step", real_step)
    train(tiny(), 6, tmp_path, resume=True, progress=False, checkpoint_every=2)
    for tag in ("charts/episodic_return", "charts/transport_return", "charts/comm_return"):
        steps = _scalars(tmp_path / "tb", tag)
        assert len(steps) == 6 and len(set(steps)) == 6, (tag, steps)
    assert len(_scalars(tmp_path / "tb", "charts/episodic_length")) == 6


def test_tensorboard_has_cleanrls_tags_and_the_config(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    train(tiny(), 2, tmp_path, progress=False)
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    scalars = set(acc.Tags()["scalars"])
    assert {
        "charts/episodic_return",
        "charts/episodic_length",
        "charts/collision_rate",
        "charts/SPS",
    } <= scalars
    text = acc.Tensors("config/text_summary")[0].tensor_proto.string_val[0].decode()
    assert "n_bs = 6" in text  # the resolved config, as TOML


def test_an_empty_checkpoint_gives_a_reason(tmp_path):
    from skylane.agents.checkpoint import load_checkpoint

    (tmp_path / "checkpoint.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match="is empty"):
        load_checkpoint(tmp_path / "checkpoint.pt")
    (tmp_path / "checkpoint.pt").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(CheckpointError, match=r"not a loadable skylane checkpoint: \S"):
        load_checkpoint(tmp_path / "checkpoint.pt")


def test_a_checkpoint_that_would_run_code_is_refused_in_one_line_without_advice_to_run_it(tmp_path):
    import torch

    from skylane.agents.checkpoint import load_checkpoint

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {tmp_path / 'ran'}",))

    torch.save({"format": "skylane-agent-checkpoint", "x": Payload()}, tmp_path / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"Python code to run \(posix\.system\)") as err:
        load_checkpoint(tmp_path / "checkpoint.pt")
    assert "\n" not in str(err.value) and "weights_only" not in str(err.value)
    assert not (tmp_path / "ran").exists()


def test_a_damaged_checkpoint_in_a_sweep_cell_is_moved_aside_not_retried_forever(tmp_path):
    from skylane.experiments.runner import train_and_evaluate

    cell = GridSpec(algos=("bddqn",), n_bs=(6,), episodes=2, eval_episodes=2, base=tiny()).cells()[0]
    work = tmp_path / "work"
    work.mkdir()
    (work / "checkpoint.pt").write_bytes(b"garbage")
    (work / "metrics.csv").write_text("episode\n0\n")
    run = train_and_evaluate(cell, work)
    assert len(run.train_rows) == 2 and "moved to" in run.summary["restarted"]
    kept = list(work.glob("damaged-*/checkpoint.pt"))
    assert len(kept) == 1 and kept[0].read_bytes() == b"garbage"


def test_unusable_out_paths_are_named(tmp_path, monkeypatch):
    import errno

    from skylane.cli import app

    runner = CliRunner()
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    res = runner.invoke(app, ["sweep", "--out", str(a_file), "--algo", "sdb", "--workers", "0"])
    assert res.exit_code == 2 and "is a file" in res.output
    res = runner.invoke(app, ["plot", "radio", "--out", str(a_file)])
    assert res.exit_code == 2 and "is a file" in res.output
    folder = tmp_path / "movie.gif"
    folder.mkdir()
    res = runner.invoke(app, ["render", "--out", str(folder)])
    assert res.exit_code == 2 and "is a folder" in res.output
    # a read-only file system (as root, permissions alone would not stop the write)
    read_only = tmp_path / "ro"
    real_mkdir = Path.mkdir

    def mkdir(self, *args, **kwargs):
        if str(self).startswith(str(read_only)):
            raise OSError(errno.EROFS, "Read-only file system", str(self))
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    res = runner.invoke(app, ["sweep", "--out", str(read_only / "x"), "--algo", "sdb", "--workers", "0"])
    assert res.exit_code == 1 and "cannot write the results" in res.output and "Read-only" in res.output


# ------------------------------------------------------------------------------------- folders of the user's own
def _users_folder(tmp_path: Path) -> tuple[Path, dict[str, bytes]]:
    """A folder of a user's own files with the names skylane writes."""
    folder = tmp_path / "mine"
    files = {"config.toml": b"# my notes\n", "REPORT.md": b"# my report\n", "figures/fig.png": b"\x89PNG mine",
             "train_episodes.csv": b"mine\n"}  # fmt: skip
    for name, content in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(content)
    return folder, files


def test_out_refuses_a_folder_skylane_did_not_make(tmp_path):
    from skylane.cli import app

    folder, files = _users_folder(tmp_path)
    for args in (
        ["train", "--out", str(folder), "--episodes", "1"],
        ["sweep", "--out", str(folder), "--algo", "sdb", "--workers", "0", "--eval-episodes", "1"],
        ["reproduce", "--out", str(folder), "--workers", "0", "--episodes", "1", "--seeds", "1"],
        ["study", "ablations", "--out", str(folder), "--variant", "paper", "--workers", "0"],
    ):
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        assert (
            "skylane did not make it" in res.output
            and "REPORT.md" in res.output
            and "config.toml" in res.output
        )
        assert res.exception is None or isinstance(res.exception, SystemExit), (args, res.exception)
    assert {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    } == files
    with pytest.raises(ValueError, match="skylane did not make it"):
        train(tiny(), 1, folder, progress=False, tensorboard=False)
    with pytest.raises(ValueError, match="skylane did not make it"):
        run_sweep(GridSpec(algos=("sdb",), eval_episodes=1).cells(), folder, run_cell=fake_run,
                  executor=InlineExecutor(), progress=False)  # fmt: skip
    assert not (folder / ".skylane").exists()


def test_a_folder_skylane_made_is_marked_and_used_again(tmp_path):
    from skylane.folders import MARKER

    cells = GridSpec(algos=("sdb",), eval_episodes=1).cells()
    run_sweep(cells, tmp_path / "new", run_cell=fake_run, executor=InlineExecutor(), progress=False)
    assert (tmp_path / "new" / MARKER).is_file()
    (tmp_path / "new" / "notes.txt").write_text(
        "mine, beside skylane's files"
    )  # a marked folder stays skylane's
    again = run_sweep(cells, tmp_path / "new", run_cell=fake_run, executor=InlineExecutor(), progress=False)
    assert again.skipped == [cells[0].key]
    train(tiny(), 1, tmp_path / "run", progress=False, tensorboard=False)
    assert (tmp_path / "run" / MARKER).is_file()


def test_folders_of_earlier_skylane_versions_are_adopted(tmp_path):
    from skylane.folders import MARKER

    # a sweep's folder and a training run without the marker (written before it existed)
    cells = GridSpec(algos=("sdb",), eval_episodes=1).cells()
    old = tmp_path / "sweep"
    run_sweep(cells, old, run_cell=fake_run, executor=InlineExecutor(), progress=False)
    (old / MARKER).unlink()
    (old / "REPORT.md").write_text("# skylane's report\n")
    assert run_sweep(cells, old, run_cell=fake_run, executor=InlineExecutor(), progress=False).skipped
    assert (old / MARKER).is_file()
    run = tmp_path / "run"
    train(tiny(), 1, run, progress=False, tensorboard=False, checkpoint_every=1)
    (run / MARKER).unlink()
    assert train(tiny(), 2, run, resume=True, progress=False, tensorboard=False).episodes == 2
    assert (run / MARKER).is_file()


def test_report_only_takes_no_write_lock_and_writes_no_marker(tmp_path):
    import fcntl

    from skylane.folders import MARKER
    from skylane.paper.budget import Budget
    from skylane.paper.study import load_variants, run_study, study_cells

    variants = [load_variants()["paper"]]
    budget = Budget("t", episodes=2, seeds=1, eval_episodes=1, n_bs_values=(5,))
    run_sweep(
        study_cells(variants, budget), tmp_path, run_cell=fake_run, executor=InlineExecutor(), progress=False
    )
    (tmp_path / MARKER).unlink()  # as the committed studies under docs/results
    with open(tmp_path / ".lock", "a+") as held:  # a sweep in progress holds the lock
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        sweep, report = run_study(tmp_path, variants, budget, progress=False, report_only=True)
    assert len(sweep.skipped) == 4 and "4 of 4 done" in report.read_text()
    assert not (tmp_path / MARKER).exists()


# ------------------------------------------------------------------------------------------ damaged results
def _two_cells(tmp_path):
    cells = GridSpec(algos=("sdb", "a3"), eval_episodes=2).cells()
    run_sweep(cells, tmp_path, run_cell=fake_run, executor=InlineExecutor(), progress=False)
    return cells, ResultStore(tmp_path)


def test_a_cell_with_a_missing_or_swapped_table_is_named_and_run_again(tmp_path):
    import json

    cells, store = _two_cells(tmp_path)
    result = store.read_result(cells[0])
    assert set(result["files"]) == {"train.csv.gz", "eval.csv.gz"} and result["commit"]
    (store.cell_dir(cells[0]) / "eval.csv.gz").unlink()
    assert not store.is_done(cells[0]) and store.is_done(cells[1])
    assert store.damaged(cells) == [(cells[0], "eval.csv.gz is missing")]
    again = run_sweep(cells, tmp_path, run_cell=fake_run, executor=InlineExecutor(), progress=False)
    assert again.ran == [cells[0].key] and again.damaged == [f"{cells[0].label}: eval.csv.gz is missing"]
    assert store.is_done(cells[0]) and len(store.table("eval")) == 4
    # one cell's table copied over another's: the checksum tells
    a, b = (store.cell_dir(c) / "eval.csv.gz" for c in cells)
    b.write_bytes(a.read_bytes())
    assert store.damaged(cells) == [(cells[1], "eval.csv.gz does not match its sha256 in result.json")]
    # a cell written before the checksums: its tables are read, and must be its own
    path = store.cell_dir(cells[1]) / "result.json"
    old = json.loads(path.read_text())
    del old["files"]
    path.write_text(json.dumps(old))
    assert store.damaged(cells) == [(cells[1], "eval.csv.gz holds another cell's rows")]
    b.write_bytes(a.read_bytes()[:40])  # truncated
    [(_, why)] = store.damaged(cells)
    assert why.startswith("eval.csv.gz is damaged (EOFError")


def test_a_cell_folder_linked_out_of_the_results_is_refused_in_one_line(tmp_path):
    """A cell folder replaced by a link to a folder elsewhere: the sweep (and its --dry-run) names it and writes
    nothing there, instead of a BadName traceback from the check of which cells are done."""
    import shutil

    from skylane.cli import app

    out = tmp_path / "out"
    cells, store = _two_cells(out)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "mine.txt").write_text("mine\n")
    shutil.rmtree(store.cell_dir(cells[0]))
    (out / "cells" / store.cell_dir(cells[0]).name).symlink_to(elsewhere)
    for extra in ([], ["--dry-run"]):
        args = [
            "sweep",
            "--algo",
            "sdb",
            "--algo",
            "a3",
            "--eval-episodes",
            "2",
            "--workers",
            "0",
            "--out",
            str(out),
        ]
        res = CliRunner().invoke(app, [*args, *extra])
        assert res.exit_code == 2 and "lies outside" in res.output and "link" in res.output, (
            extra,
            res.output,
        )
        assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert [p.name for p in elsewhere.iterdir()] == ["mine.txt"]


def test_damaged_json_is_a_damaged_cell_or_a_one_line_error(tmp_path):
    from skylane.cli import app
    from skylane.paper.budget import Budget
    from skylane.paper.study import load_variants, run_study, study_cells

    variants = [load_variants()["paper"]]
    budget = Budget("t", episodes=2, seeds=1, eval_episodes=1, n_bs_values=(5,))
    cells = study_cells(variants, budget)
    run_sweep(cells, tmp_path, run_cell=fake_run, executor=InlineExecutor(), progress=False)
    store = ResultStore(tmp_path)
    (store.cell_dir(cells[1]) / "result.json").write_text('{"key": ')
    sweep, report = run_study(tmp_path, variants, budget, progress=False, report_only=True)
    assert len(sweep.skipped) == 3 and sweep.damaged == [
        f"{cells[1].label}: result.json does not read as JSON"
    ]
    text = report.read_text()
    assert (
        "3 of 4 done" in text and "1 of them damaged, reported as missing" in text and cells[1].label in text
    )
    (tmp_path / "invocations.json").write_text("[{")
    res = CliRunner().invoke(app, ["reproduce", "--out", str(tmp_path), "--report-only", "--no-progress"])
    assert res.exit_code == 1 and "invocations.json is damaged" in res.output, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception


def test_resume_with_fewer_episodes_than_the_checkpoint_holds_is_refused(tmp_path):
    from skylane.cli import app

    train(tiny(), 3, tmp_path, progress=False, tensorboard=False, checkpoint_every=1)
    with pytest.raises(ValueError, match=r"holds 3 training episodes, more than the 2 asked for"):
        train(tiny(), 2, tmp_path, resume=True, progress=False, tensorboard=False)
    assert (
        train(tiny(), 3, tmp_path, resume=True, progress=False, tensorboard=False).episodes == 3
    )  # finished
    config = tmp_path / "tiny.toml"
    from skylane.config import save_config

    save_config(tiny(), config)
    res = CliRunner().invoke(app, ["train", "--out", str(tmp_path), "--config", str(config), "--episodes", "2",
                                   "--resume", "--json"])  # fmt: skip
    assert res.exit_code == 2 and "holds 3 training episodes, more than the 2" in res.output, res.output


def test_the_random_baselines_episode_i_does_not_depend_on_the_number_of_episodes():
    from skylane.agents.evaluation import EVAL_BATCH, evaluate
    from skylane.baselines import make_policy

    config = with_overrides(SkylaneConfig(), {"episode.duration": 4, "bs.n_bs": 6})
    for name in ("random", "sdb@random"):
        few = evaluate(config, make_policy(name, config, seed=3), 3, seed=1, bounds=False).rows
        many = evaluate(config, make_policy(name, config, seed=3), EVAL_BATCH + 2, seed=1, bounds=False).rows
        assert [r["total_return"] for r in few] == [r["total_return"] for r in many[:3]], name


def test_a_checkpoint_that_loads_but_does_not_restore_is_a_checkpoint_error(tmp_path):
    import torch

    train(tiny(), 1, tmp_path, progress=False, tensorboard=False)
    path = tmp_path / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    arrays = state["core"]["arrays"]
    del arrays[next(iter(arrays))]  # the fingerprints still match
    torch.save(state, path)
    with pytest.raises(CheckpointError, match=r"checkpoint\.core\.arrays has no entry"):
        train(tiny(), 2, tmp_path, resume=True, progress=False, tensorboard=False)


def test_a_checkpoint_whose_weights_do_not_fit_says_so_in_one_line(tmp_path):
    import torch

    train(tiny(), 1, tmp_path, progress=False, tensorboard=False)
    path = tmp_path / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    online = state["learner"]["online"]
    name = next(n for n, v in online.items() if v.ndim == 2)
    online[name] = online[name][:, :1].clone()  # the architecture record (and its fingerprint) unchanged
    torch.save(state, path)
    with pytest.raises(CheckpointError, match=r"does not restore \(RuntimeError: .*size mismatch") as err:
        train(tiny(), 2, tmp_path, resume=True, progress=False, tensorboard=False)
    assert "\n" not in str(err.value) and "\t" not in str(err.value)


def test_a_checkpoint_whose_architecture_and_config_name_other_learners_is_refused(tmp_path):
    import torch

    from skylane.agents.checkpoint import fingerprint
    from skylane.agents.evaluation import load_policy

    train(tiny(), 1, tmp_path, progress=False, tensorboard=False)
    path = tmp_path / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    state["architecture"] = {**state["architecture"], "algo": "ppo"}
    state["architecture_fingerprint"] = fingerprint(state["architecture"])  # consistent, so it loads
    torch.save(state, path)
    with pytest.raises(CheckpointError, match=r"architecture records algorithm 'ppo', its config 'bddqn'"):
        load_policy(path)


def _float_array(arrays: dict) -> str:
    return next(
        k for k, v in arrays.items() if v["__ndarray__"].is_floating_point() and v["__ndarray__"].ndim >= 2
    )


@pytest.mark.parametrize(
    "damage, shown",
    [
        (lambda st, k: st["core"]["arrays"][k].update(__ndarray__=st["core"]["arrays"][k]["__ndarray__"].int()),
         r"checkpoint\.core\.arrays\.\w+ has dtype int32, this run's is float"),
        (lambda st, k: st["core"]["arrays"][k].update(__ndarray__=st["core"]["arrays"][k]["__ndarray__"][..., :1]),
         r"checkpoint\.core\.arrays\.\w+ has shape \[.*, 1\], this run's is"),
        (lambda st, k: st["core"]["traffic"].update(f={"__ndarray__": st["core"]["traffic"]["f"]["__ndarray__"][:, :1]}),
         r"checkpoint\.core\.traffic\.f has shape"),
        (lambda st, k: st["core"]["rngs"].pop(), r"checkpoint\.core\.rngs has 0 entries, this run's has 1"),
        (lambda st, k: st.update(obs=st["obs"].int()), r"checkpoint\.obs has dtype int32, this run's is float32"),
        (lambda st, k: st.update(mask=st["mask"][..., :2]), r"checkpoint\.mask has shape"),
        (lambda st, k: st["core"]["arrays"][k]["__ndarray__"].view(-1)[0].fill_(float("nan")),
         r"checkpoint\.core\.arrays\.\w+ holds NaN"),
        (lambda st, k: st["replay"].update(pos=10**9), r"checkpoint\.replay: size \d+ / position 1000000000 do not fit"),
    ],
)  # fmt: skip
def test_a_checkpoint_whose_arrays_do_not_fit_the_core_is_refused_at_load(tmp_path, damage, shown):
    """Fingerprints that match over arrays of another dtype or shape: refused at load, naming the array, not a numba
    typing error (or a read past an array's end) at the first step; a sweep's cell then moves it aside."""
    import torch

    from skylane.experiments.runner import train_and_evaluate

    cell = GridSpec(algos=("bddqn",), n_bs=(6,), episodes=2, eval_episodes=1, base=tiny()).cells()[0]
    train(
        cell.config(), 1, tmp_path / "run", progress=False, tensorboard=False
    )  # the cell's own first episode
    path = tmp_path / "run" / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    damage(state, _float_array(state["core"]["arrays"]))
    torch.save(state, path)
    with pytest.raises(CheckpointError, match=shown):
        train(cell.config(), 2, tmp_path / "run", resume=True, progress=False, tensorboard=False)
    from skylane.cli import app
    from skylane.config import save_config

    config = save_config(cell.config(), tmp_path / "cell.toml")
    args = ["train", "--out", str(tmp_path / "run"), "--config", str(config), "--episodes", "2", "--resume"]
    res = CliRunner().invoke(app, args)  # the CLI: exit code 2, as evaluate gives for a damaged file
    assert res.exit_code == 2 and "checkpoint." in res.output and len(res.output.strip().splitlines()) == 1
    run = train_and_evaluate(cell, tmp_path / "run")
    assert len(run.train_rows) == 2 and "moved to" in run.summary["restarted"]


def test_a_cell_that_fails_on_a_full_disk_says_so(tmp_path, monkeypatch):
    import shutil

    from skylane.experiments.runner import execute_cell

    def torch_on_a_full_disk(cell, work_dir):
        raise RuntimeError("[enforce fail at inline_container.cc:626] . unexpected pos 3264 vs 3152")

    cell = GridSpec(algos=("sdb",), eval_episodes=1).cells()[0]
    monkeypatch.setattr(shutil, "disk_usage", lambda path: shutil._ntuple_diskusage(10**9, 10**9, 0))
    outcome = execute_cell(cell, str(tmp_path / "work"), torch_on_a_full_disk)
    assert not outcome.ok and "unexpected pos" in outcome.error
    assert outcome.error.strip().splitlines()[-1].endswith("(ENOSPC)")
    monkeypatch.undo()
    assert "ENOSPC" not in execute_cell(cell, str(tmp_path / "work"), torch_on_a_full_disk).error
