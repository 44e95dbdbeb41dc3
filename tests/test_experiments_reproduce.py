"""`skylane reproduce` / `skylane sweep` end to end: figures and REPORT.md from a fake runner, the commands,
and a tiny real sweep (the real train-then-evaluate cell) on local worker processes and on a local Ray
instance."""

from __future__ import annotations

import json
import os

import pytest
import typer
from typer.testing import CliRunner

from experiments_fakes import fake_run, real_or_fail
from skylane.cli.experiments import reproduce_command, sweep_command
from skylane.config import SkylaneConfig, with_overrides
from skylane.experiments.executors import InlineExecutor, LocalExecutor
from skylane.experiments.grid import GridSpec
from skylane.experiments.store import ResultStore, read_rows
from skylane.experiments.sweep import run_sweep
from skylane.paper.budget import BUDGETS, Budget
from skylane.paper.reproduce import reproduce, reproduce_cells

FULL, QUICK = BUDGETS["reproduce"]["full"], BUDGETS["reproduce"]["quick"]

PANELS = [f"fig{f}{p}" for f in (3, 4, 5) for p in "abc"] + ["bounds_a", "bounds_b"]


def test_reproduce_cells_cover_the_three_figures_once():
    cells = reproduce_cells(Budget("t", episodes=5, seeds=2, eval_episodes=3, smooth_window=2))
    # Fig. 3: {bdqn, bddqn} x {10, 20} at 15 BSs; Fig. 4 adds ddqn and sdb at (10, 15); Fig. 5 adds {bdqn,
    # bddqn, sdb} at 5, 10, 20, 25 BSs: 4 + 2 + 3 * 4 = 18 configurations; the bounds add {a3, a3@vmax} at v = 10
    # and every BS count, and a3@vmax at (20, 15): 18 + 2 * 5 + 1 = 29, x 2 seeds
    assert len(cells) == 29 * 2 and len({c.key for c in cells}) == len(cells)
    assert {c.algo for c in cells if not c.learned} == {"sdb", "a3", "a3@vmax"}
    assert sum(c.learned for c in cells) == (4 + 1 + 2 * 4) * 2
    assert FULL.episodes == 2000 and FULL.seeds == 5 and QUICK.seeds >= 3


def test_reproduce_writes_every_panel_and_the_report(tmp_path):
    budget = Budget("t", episodes=12, seeds=3, eval_episodes=3, smooth_window=3, n_bs_values=(5, 15, 25))
    sweep, report = reproduce(
        tmp_path,
        budget,
        executor=InlineExecutor(),
        run_cell=fake_run,
        progress=False,
        command="skylane reproduce --test",
    )
    assert sweep.ok and report == tmp_path / "REPORT.md"
    for name in [*PANELS, "overview"]:
        for ext in ("png", "pdf"):
            path = tmp_path / "figures" / f"{name}.{ext}"
            assert path.is_file() and path.stat().st_size > 1000, path
    text = report.read_text()
    assert "skylane reproduce --test" in text and "| 7 |" in text and "figures/fig4a.png" in text
    assert "## Measured values" in text and "| sdb | 10 | 25 | 3 |" in text
    # every claim has its feasibility line; the learned agents' bounds come from A3@vmax's trajectories (dagger)
    allows = text.split("## What the model allows")[1].split("## Measured values")[0]
    assert all(f"\n| {i} |" in allows for i in range(1, 8))
    assert (
        "**infeasible for any policy at the learned agents' speed**" not in allows
    )  # the fake floor is 0.4%
    assert (
        "| bddqn | 10 | 15 | 3 |" in text and " †" in text.split("| bddqn | 10 | 15 | 3 |")[1].splitlines()[0]
    )
    meta = json.loads((tmp_path / "reproduce.json").read_text())
    assert meta["budget"]["episodes"] == 12 and meta["cells"] == len(sweep.ran) and meta["wall_s"] > 0


def _never_called(cell, work_dir):
    raise AssertionError(f"--report-only ran cell {cell.label}")


def test_report_only_draws_a_partial_report_from_the_finished_cells(tmp_path):
    budget = Budget("t", episodes=12, seeds=3, eval_episodes=3, smooth_window=3, n_bs_values=(5, 15, 25))
    cells = reproduce_cells(budget)
    finished = [c for c in cells if c.seed < 2]  # a run stopped after two of its three seeds
    run_sweep(finished, tmp_path, run_cell=fake_run, executor=InlineExecutor(), progress=False)
    sweep, report = reproduce(
        tmp_path, budget, run_cell=_never_called, progress=False, command="t", report_only=True
    )
    assert not sweep.ran and len(sweep.skipped) == len(finished) and not sweep.failed
    text = report.read_text()
    assert f"of which {len(finished)} done and 0 failed: **a partial report**" in text
    assert f"the other {len(cells) - len(finished)} cells have not run yet" in text
    assert f"> **Partial report**: {len(finished)} of {len(cells)} cells are done" in text
    # two seeds per group are below the report's minimum of three: no claim can hold or fail yet
    claims_table = text.split("## Claims")[1].split("What each claim measures")[0]
    verdicts = [
        line.rsplit("|", 2)[-2].strip()
        for line in claims_table.splitlines()
        if line[:4] in {f"| {i} " for i in range(1, 8)}
    ]
    assert verdicts == ["**inconclusive at this budget**"] * 7
    assert len(read_rows(tmp_path / "eval_episodes.csv")) == len(finished) * 3
    assert (tmp_path / "figures" / "fig4a.png").is_file()


def test_every_invocation_is_logged_and_the_report_sums_their_wall_time(tmp_path):
    budget = Budget("t", episodes=4, seeds=1, eval_episodes=2, smooth_window=2, n_bs_values=(5, 15))
    calls = []

    def interrupted_after_two(cell, work_dir):
        if len(calls) == 2:
            raise KeyboardInterrupt("signal 15")
        calls.append(cell.label)
        return fake_run(cell, work_dir)

    kwargs = dict(executor=InlineExecutor(), progress=False, command="t")
    with pytest.raises(KeyboardInterrupt):
        reproduce(tmp_path, budget, run_cell=interrupted_after_two, **kwargs)
    sweep, report = reproduce(tmp_path, budget, run_cell=fake_run, **kwargs)  # the resumed run
    assert sweep.ok and len(sweep.skipped) == 2 and len(sweep.ran) == sweep.total - 2
    log = json.loads((tmp_path / "invocations.json").read_text())
    assert [i["interrupted"] for i in log] == [True, False]
    # the interrupted one counts its finished cells
    assert [i["cells_ran"] for i in log] == [2, len(sweep.ran)]
    meta = json.loads((tmp_path / "reproduce.json").read_text())
    assert all(i["machine"] == meta["machine"] and " cores" in i["machine"] for i in log)
    assert meta["invocations"] == 2 and meta["sweep_wall_total_s"] == pytest.approx(
        sum(i["wall_s"] for i in log)
    )
    assert "the sweeps of all 2 invocations that ran it took" in report.read_text()


def _app():
    app = typer.Typer()
    app.command("sweep")(sweep_command)
    app.command("reproduce")(reproduce_command)
    return app


def test_report_only_on_a_folder_without_a_run_is_a_clear_error(tmp_path):
    result = CliRunner().invoke(_app(), ["reproduce", "--report-only", "--out", str(tmp_path / "none")])
    assert result.exit_code == 2 and "holds no reproduction to report on" in result.output


def test_interrupted_commands_say_how_to_resume(tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt("signal 15")

    monkeypatch.setattr("skylane.experiments.sweep.run_sweep", interrupted)
    monkeypatch.setattr("skylane.paper.reproduce.reproduce", interrupted)
    for args in (
        ["sweep", "--out", str(tmp_path), "--algo", "sdb", "--eval-episodes", "1", "--workers", "0"],
        ["reproduce", "--quick", "--out", str(tmp_path), "--workers", "0"],
    ):
        result = CliRunner().invoke(_app(), args)
        assert result.exit_code == 130, (args, result.output)
        assert "run the same command again to resume" in result.output


def test_sweep_command_dry_run_and_bad_input(tmp_path):
    runner = CliRunner()
    res = runner.invoke(
        _app(),
        [
            "sweep",
            "--out",
            str(tmp_path),
            "--algo",
            "sdb",
            "--algo",
            "bddqn",
            "--seeds",
            "2",
            "--n-bs",
            "5",
            "--dry-run",
        ],
    )
    assert res.exit_code == 0, res.output
    assert res.output.count("pending") == 4 and "sdb-v10-bs5-s1" in res.output
    res = runner.invoke(_app(), ["sweep", "--out", str(tmp_path), "--algo", "ppo"])
    assert res.exit_code == 2 and "unknown" in res.output
    res = runner.invoke(_app(), ["reproduce", "--quick", "--full", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "one of" in res.output


TINY = with_overrides(
    SkylaneConfig(), {"episode.duration": 8, "agent.dqn.learning_starts": 40, "agent.dqn.buffer_size": 500}
)
# bddqn and sdb run the real train-then-evaluate cell; ddqn raises inside its worker (experiments_fakes)
TINY_GRID = GridSpec(algos=("bddqn", "sdb", "ddqn"), seeds=(0,), episodes=3, eval_episodes=2, base=TINY)


def _check_real_sweep(report, out):
    store = ResultStore(out)
    cells = {c.algo: c for c in TINY_GRID.cells()}
    assert report.failed == [cells["ddqn"].key], [
        store.read_failure(c)["error"] for c in cells.values() if store.is_failed(c)
    ]
    assert "ddqn exploded on purpose" in store.read_failure(cells["ddqn"])["error"]
    train, evals = read_rows(report.tables["train"]), read_rows(report.tables["eval"])
    assert len(train) == 3 and {r["algo"] for r in train} == {"bddqn"}  # 3 training episodes of bddqn
    assert len(evals) == 2 * 2 and all(0.0 <= r["ho_rate"] <= 1.0 and r["length"] == 8 for r in evals)
    assert {r["seed"] for r in evals} == {0}  # the cell's seed, not the evaluation root
    # the cells ran in other processes than this one
    hosts = {store.read_result(cells[a])["host"].rsplit(":", 1)[1] for a in ("bddqn", "sdb")}
    assert str(os.getpid()) not in hosts
    # a learned cell keeps its greedy policy beside result.json: small, and it re-evaluates to the same rows
    from skylane.agents import evaluate, load_policy

    policy_file = store.cell_dir(cells["bddqn"]) / "policy.safetensors"
    assert policy_file.is_file() and policy_file.stat().st_size < 1_000_000
    assert not (store.cell_dir(cells["sdb"]) / "policy.safetensors").exists()
    cell = cells["bddqn"]
    again = evaluate(cell.config(), load_policy(policy_file), cell.eval_episodes, seed=cell.eval_seed).rows
    kept = store.cell_rows(cell, "eval")
    for row, new in zip(kept, again, strict=True):
        assert row["comm_return"] == pytest.approx(new["comm_return"], rel=1e-12)
        assert row["comm_oracle"] == pytest.approx(new["comm_oracle"], rel=1e-12)


@pytest.mark.slow
def test_tiny_real_sweep_on_local_processes(tmp_path):
    executor = LocalExecutor(workers=2)
    try:
        report = run_sweep(
            TINY_GRID.cells(), tmp_path, run_cell=real_or_fail, executor=executor, progress=False
        )
    finally:
        executor.close()
    _check_real_sweep(report, tmp_path)


@pytest.mark.slow
@pytest.mark.ray
def test_tiny_real_sweep_on_ray(tmp_path):
    pytest.importorskip("ray")
    from skylane.experiments.executors import RayExecutor

    executor = RayExecutor(num_cpus=2)
    try:
        report = run_sweep(
            TINY_GRID.cells(), tmp_path, run_cell=real_or_fail, executor=executor, progress=False
        )
    finally:
        executor.close()
    _check_real_sweep(report, tmp_path)


def test_provenance_ignores_changes_to_the_results_it_writes(tmp_path, monkeypatch):
    import subprocess

    from skylane.paper import provenance as rep

    repo = tmp_path / "repo"
    (repo / "results").mkdir(parents=True)
    (repo / "code.py").write_text("x = 1\n")
    (repo / "results" / "table.csv").write_text("a\n")
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "init"], check=True)
    monkeypatch.setattr(rep.skylane, "__file__", str(repo / "code.py"))
    (repo / "results" / "table.csv").write_text("b\n")  # the run rewrote its own committed results
    assert "uncommitted" not in rep.provenance("t", repo / "results")["commit"]
    assert "uncommitted" in rep.provenance("t")["commit"]
    (repo / "code.py").write_text("x = 2\n")  # the code changed: that is dirty
    assert "uncommitted" in rep.provenance("t", repo / "results")["commit"]
    assert (
        "uncommitted" in rep.provenance("t", tmp_path / "elsewhere")["commit"]
    )  # outside: the whole repo counts


def test_sweep_and_reproduce_print_json(tmp_path):
    runner = CliRunner()
    args = [
        "sweep",
        "--out",
        str(tmp_path / "s"),
        "--algo",
        "sdb",
        "--algo",
        "a3@vmax",
        "--eval-episodes",
        "2",
    ]
    res = runner.invoke(_app(), [*args, "--n-bs", "5", "--workers", "0", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["ran"] == 2 and out["failed"] == [] and out["tables"]["eval"].endswith("eval_episodes.csv")
    budget = Budget("t", episodes=4, seeds=1, eval_episodes=2, smooth_window=2, n_bs_values=(5, 15))
    reproduce(
        tmp_path / "r", budget, executor=InlineExecutor(), run_cell=fake_run, progress=False, command="t"
    )
    res = runner.invoke(_app(), ["reproduce", "--report-only", "--out", str(tmp_path / "r"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert [c["number"] for c in out["claims"]] == list(range(1, 8)) and out["figures"].endswith("figures")
    res = runner.invoke(_app(), ["sweep", "--out", str(tmp_path / "s"), "--algo", "sdb", "--format", "xlsx"])
    assert res.exit_code == 2 and "xlsx" in res.output
    res = runner.invoke(
        _app(), ["sweep", "--out", str(tmp_path / "s"), "--algo", "sdb", "--backend", "slurm"]
    )
    assert res.exit_code == 2 and "slurm" in res.output


def test_one_budget_table_serves_the_reproduction_and_the_study(tmp_path):
    from skylane.paper.budget import N_BS, N_BS_ENDS, PAPER

    study = BUDGETS["study"]["full"]
    assert FULL is PAPER and FULL.n_bs_values == N_BS and QUICK.n_bs_values == N_BS_ENDS
    assert (study.episodes, study.seeds, study.eval_episodes) == (
        PAPER.episodes,
        PAPER.seeds,
        PAPER.eval_episodes,
    )
    assert study.n_bs_values == N_BS_ENDS
    # a study's record has no smooth_window (it draws no curves), a reproduction's has
    assert "smooth_window" not in study.record() and FULL.record()["smooth_window"] == 50
    assert QUICK.changed(seeds=None) is QUICK and QUICK.changed(seeds=4).name == "quick (modified)"
    with pytest.raises(ValueError, match="smooth_window"):
        reproduce(tmp_path / "r", BUDGETS["study"]["quick"], progress=False)
