"""Populations (skylane.agents.population, ``skylane sweep --population``): each member is the run it would be alone,
bit for bit on the CPU; the stacked (GPU) path equals it to float rounding; sweeps group cells into populations."""

from __future__ import annotations

import dataclasses
import filecmp
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from experiments_fakes import fake_run
from skylane.agents import train
from skylane.agents.checkpoint import load_checkpoint
from skylane.agents.population import (
    PopulationError,
    StackedLearners,
    population_key,
    train_population,
)
from skylane.agents.training import TrainingRun
from skylane.cli import app
from skylane.config import SkylaneConfig, with_overrides
from skylane.experiments.executors import InlineExecutor
from skylane.experiments.grid import GridSpec
from skylane.experiments.runner import PopulationJob, execute_job
from skylane.experiments.store import ResultStore, read_rows
from skylane.experiments.sweep import _jobs, run_sweep

# short episodes, an early start of learning and frequent target copies, at the paper's network sizes
SHORT = {
    "episode.duration": 20,
    "bs.n_bs": 10,
    "agent.device": "cpu",
    "agent.dqn.learning_starts": 40,
    "agent.dqn.target_update": 7,
    "agent.dqn.buffer_size": 2000,
}
EPISODES = 4


def _config(**changes) -> SkylaneConfig:
    return with_overrides(SkylaneConfig(), {**SHORT, **changes})


# members that differ in seed, scenario (BS count, target speed) and when they start learning
MEMBERS = [
    _config(seed=1),
    _config(**{"seed": 2, "bs.n_bs": 15, "uavs.target_speed": 15.0}),
    _config(**{"seed": 3, "agent.dqn.learning_starts": 90}),
]


def _assert_same_state(a, b, where="state") -> None:
    """Two checkpoints hold the same data: equal tensors (values and dtypes), equal everything else."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _assert_same_state(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_state(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def test_members_are_bit_identical_to_the_runs_trained_alone(tmp_path):
    for i, config in enumerate(MEMBERS):
        train(config, EPISODES, tmp_path / f"alone{i}", progress=False, tensorboard=False, checkpoint_every=2)
    dirs = [tmp_path / f"pop{i}" for i in range(len(MEMBERS))]
    results = train_population(MEMBERS, EPISODES, dirs, progress=False, tensorboard=False, checkpoint_every=2)
    assert [r.episodes for r in results] == [EPISODES] * 3
    assert (
        results[0].updates > results[2].updates > 0
    )  # member 3 started learning later: rounds member by member
    for i, d in enumerate(dirs):
        assert filecmp.cmp(tmp_path / f"alone{i}" / "metrics.csv", d / "metrics.csv", shallow=False)
        _assert_same_state(
            load_checkpoint(tmp_path / f"alone{i}" / "checkpoint.pt"), load_checkpoint(d / "checkpoint.pt")
        )


def test_a_population_resumes_its_members_and_runs_started_alone(tmp_path):
    """Member 0 was time-sliced alone (2 of 4 episodes), member 1 starts fresh: both end as straight runs."""
    straight = [tmp_path / "straight0", tmp_path / "straight1"]
    for config, d in zip(MEMBERS[:2], straight, strict=True):
        train(config, EPISODES, d, progress=False, tensorboard=False, checkpoint_every=2)
    dirs = [tmp_path / "m0", tmp_path / "m1"]
    train(MEMBERS[0], EPISODES, dirs[0], progress=False, tensorboard=False, checkpoint_every=2, stop_after=2)
    with pytest.raises(FileExistsError):  # without resume a run already there is an error, as for train()
        train_population(MEMBERS[:2], EPISODES, dirs, progress=False, tensorboard=False)
    train_population(
        MEMBERS[:2], EPISODES, dirs, resume=True, progress=False, tensorboard=False, checkpoint_every=2
    )
    for a, b in zip(straight, dirs, strict=True):
        assert filecmp.cmp(a / "metrics.csv", b / "metrics.csv", shallow=False)
        _assert_same_state(load_checkpoint(a / "checkpoint.pt"), load_checkpoint(b / "checkpoint.pt"))


def _random_acting(config: SkylaneConfig) -> SkylaneConfig:
    """Epsilon held at 1: the episodes do not depend on the network, so two update paths see the same data."""
    return with_overrides(config, {"agent.dqn.eps_start": 1.0, "agent.dqn.eps_end": 1.0})


@pytest.mark.parametrize("algo", ["bddqn", "bdqn"])
def test_the_stacked_update_equals_member_by_member_to_float_rounding(tmp_path, algo):
    configs = [_random_acting(with_overrides(c, {"agent.algo": algo})) for c in MEMBERS]
    loop = [tmp_path / f"loop{i}" for i in range(3)]
    stacked = [tmp_path / f"stacked{i}" for i in range(3)]
    train_population(configs, EPISODES, loop, progress=False, tensorboard=False, stacked=False)
    train_population(configs, EPISODES, stacked, progress=False, tensorboard=False, stacked=True)
    for a, b in zip(loop, stacked, strict=True):
        assert read_rows(a / "metrics.csv") == read_rows(b / "metrics.csv")  # the same episodes
        one, two = load_checkpoint(a / "checkpoint.pt"), load_checkpoint(b / "checkpoint.pt")
        assert one["learner"]["updates"] == two["learner"]["updates"] > 40
        for name in ("online", "target"):
            if one["learner"][name] is None:
                assert algo == "bdqn" and two["learner"][name] is None
                continue
            for key, value in one["learner"][name].items():
                torch.testing.assert_close(two["learner"][name][key], value, rtol=1e-4, atol=1e-5)
        # a member's checkpoint holds its own parameters only, not the whole stacked buffer
        for value in two["learner"]["online"].values():
            assert value.untyped_storage().nbytes() == value.numel() * value.element_size()


def test_stacked_greedy_actions_are_each_learners_own():
    runs = [TrainingRun(_config(seed=s), 10) for s in (4, 5, 6)]
    learners = [run.algorithm.learner for run in runs]
    stacked = StackedLearners(learners)
    rng = np.random.default_rng(0)
    obs = torch.from_numpy(rng.normal(size=(3, 40, runs[0].core.obs_dim)).astype(np.float32))
    env_mask = torch.from_numpy(rng.random((3, 40, 5 + runs[0].core.n_rf)) < 0.7)
    masks = torch.stack([learners[0].layout.branch_masks(m) for m in env_mask])
    together = stacked.greedy(obs, masks)
    for i, learner in enumerate(learners):
        assert torch.equal(together[i], learner.greedy(obs[i], masks[i]))
    # the learners' parameters became rows of the stacked buffer, with their values
    assert learners[1].flat.data_ptr() == stacked.params[1].data_ptr()
    assert learners[1].online.trunk[0].weight.data_ptr() == stacked.params[1].data_ptr()


def test_members_that_cannot_train_together_are_refused(tmp_path):
    wide = _config(**{"seed": 1, "agent.dqn.hidden": [128, 128]})
    with pytest.raises(PopulationError, match="network and its update rule"):
        train_population(
            [MEMBERS[0], wide], EPISODES, [tmp_path / "a", tmp_path / "b"], stacked=True, progress=False
        )
    with pytest.raises(PopulationError, match="share an output folder"):
        train_population(MEMBERS[:2], EPISODES, [tmp_path / "c", tmp_path / "c"], progress=False)
    with pytest.raises(PopulationError, match="2 configs for 1"):
        train_population(MEMBERS[:2], EPISODES, [tmp_path / "d"], progress=False)
    # a sweep never groups them: the population key tells them apart, but not seeds or scenarios
    assert population_key(wide) != population_key(MEMBERS[0])
    assert population_key(MEMBERS[0]) == population_key(MEMBERS[1])
    # another learning_starts is another agent config: a sweep's cells differ only in seed and scenario
    assert population_key(MEMBERS[0]) != population_key(MEMBERS[2])


SPEC = GridSpec(
    algos=("bddqn", "sdb"),
    target_speeds=(10.0,),
    n_bs=(10, 15),
    seeds=(0, 1),
    episodes=3,
    eval_episodes=2,
    base=with_overrides(SkylaneConfig(), {k: v for k, v in SHORT.items() if k != "bs.n_bs"}),
)


def test_a_population_sweep_records_what_the_cells_give_alone(tmp_path):
    cells = SPEC.cells()
    alone = run_sweep(cells, tmp_path / "alone", executor=InlineExecutor(), progress=False)
    together = run_sweep(cells, tmp_path / "pop", executor=InlineExecutor(), progress=False, population=True)
    assert alone.ok and together.ok and len(together.ran) == len(cells) == 8
    for name in ("train", "eval"):
        assert read_rows(alone.tables[name]) == read_rows(together.tables[name])


def test_sweep_jobs_group_learned_cells_one_population_per_worker(tmp_path):
    cells = SPEC.cells()
    jobs = _jobs(cells, ResultStore(tmp_path), fake_run, lambda cells, dirs: [], workers=2)
    populations = [job for job in jobs if isinstance(job, PopulationJob)]
    assert len(populations) == 2 and sorted(len(job.cells) for job in populations) == [2, 2]
    assert all(c.algo == "bddqn" for job in populations for c in job.cells)
    assert sorted(job[0].algo for job in jobs if not isinstance(job, PopulationJob)) == ["sdb"] * 4
    one = _jobs(cells, ResultStore(tmp_path), fake_run, lambda cells, dirs: [], workers=8)
    assert not any(isinstance(job, PopulationJob) for job in one)  # more workers than cells: each cell alone
    longer = [dataclasses.replace(c, episodes=5) if c.seed else c for c in cells]
    jobs = _jobs(longer, ResultStore(tmp_path), fake_run, lambda cells, dirs: [], workers=1)
    assert sorted(len(job.cells) for job in jobs if isinstance(job, PopulationJob)) == [2, 2]  # by episodes


def test_a_failing_population_runs_its_cells_alone(tmp_path):
    def broken(cells, dirs):
        raise RuntimeError("out of GPU memory")

    cells = tuple(c for c in SPEC.cells() if c.learned)[:2]
    job = PopulationJob(cells, tuple(str(tmp_path / c.key) for c in cells), broken, fake_run)
    outcomes = execute_job(job)
    assert [o.key for o in outcomes] == [c.key for c in cells] and all(o.ok for o in outcomes)
    assert [o.eval_rows for o in outcomes] == [list(fake_run(c, Path(tmp_path)).eval_rows) for c in cells]
    # what went wrong with the population is kept with each cell, though the cells then succeeded
    for outcome in outcomes:
        assert outcome.summary["population_error"] == "RuntimeError: out of GPU memory"
        assert b"Traceback" in outcome.files["population_error.txt"]


def test_skylane_sweep_population_on_the_command_line(tmp_path):
    base = tmp_path / "short.toml"
    base.write_text(
        "[episode]\nduration = 20\n[agent]\ndevice = 'cpu'\n[agent.dqn]\nlearning_starts = 40\nbuffer_size = 2000\n"
    )
    args = ["sweep", "--config", str(base), "--algo", "bddqn", "--n-bs", "10", "--n-bs", "15", "--seeds", "1"]
    args += ["--episodes", "2", "--eval-episodes", "1", "--workers", "0", "--json"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "out"), "--population", "--stacked"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output.strip().splitlines()[-1])["ran"] == 2
    summaries = [
        json.loads(p.read_text())["summary"] for p in (tmp_path / "out" / "cells").glob("*/result.json")
    ]
    assert [(s["population"], s["population_stacked"]) for s in summaries] == [(2, True)] * 2
