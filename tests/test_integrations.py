"""skylane.integrations: TorchRL's env passes its own spec check and respects the mask; BenchMARL's IPPO, MAPPO and
QMIX train on skylane for a few hundred frames and evaluate with skylane's metrics; ``skylane study marl`` writes
its report. Marked ``marl``: skipped where the [marl] extra (torchrl, benchmarl) is absent; CI installs it."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

pytest.importorskip("torchrl")
pytest.importorskip("benchmarl")

from typer.testing import CliRunner

from skylane.cli import app
from skylane.config import ConfigError, SkylaneConfig, with_overrides
from skylane.integrations.torchrl import GROUP, make_torchrl_env

pytestmark = [pytest.mark.marl, pytest.mark.filterwarnings("ignore")]

SHORT = with_overrides(SkylaneConfig(), {"episode.duration": 10})
# the smallest BenchMARL runs: one collection of 100 frames (2 env copies), a few gradient steps
TINY = {
    "frames": 100,
    "frames_per_batch": 100,
    "n_envs": 2,
    "on_policy_n_minibatch_iters": 1,
    "on_policy_minibatch_size": 50,
    "off_policy_n_optimizer_steps": 2,
    "off_policy_train_batch_size": 16,
    "off_policy_memory_size": 1000,
}


def test_torchrl_env_passes_check_env_specs():
    from torchrl.envs.utils import check_env_specs

    env = make_torchrl_env(SHORT, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env_specs(env)
    n_rf = env._env.core.n_rf
    assert env.group_map == {GROUP: [f"uav_{k}" for k in range(5)]}
    assert env.full_action_spec[GROUP, "action"].space.n == 5 * n_rf
    assert env.observation_spec[GROUP, "action_mask"].shape == (5, 5 * n_rf)  # TorchRL's layout
    assert env.observation_spec["state"].shape == env._env.state_space.shape  # the group's centralised state
    assert set(env.observation_spec[GROUP, "info"].keys()) == {"r_tran", "r_comm", "serving_bs", "handover"}


def test_torchrl_random_rollout_keeps_the_mask_and_whole_episodes():
    env = make_torchrl_env(SHORT, seed=3)
    td = env.rollout(60, break_when_any_done=False)  # 6 episodes of 10 slots
    flying = td[GROUP, "mask"]  # the UAVs flying when the action was chosen
    actions, masks = td[GROUP, "action"], td[GROUP, "action_mask"]
    picked = masks.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    assert flying.sum() > 100 and bool(picked[flying].all())  # no masked action, ever
    assert not bool(masks[flying].all())  # ... and the mask did forbid some
    # done_on_any=False: an episode ends when every UAV is done, after 10 slots, not at the first collision
    done = td["next", "done"].squeeze(-1)
    assert done.nonzero().squeeze(-1).tolist() == [9, 19, 29, 39, 49, 59]
    assert len(env.episode_metrics) == 6 and all(m["length"] >= 1 for m in env.episode_metrics)
    collided = td["next", GROUP, "terminated"].squeeze(-1)
    assert bool(collided.any())  # random driving collides: the episode still runs on for the others
    # a collided UAV stays done (its entries zero) until the episode's end
    for t in range(len(td) - 1):
        if not bool(done[t]):
            assert bool((collided[t + 1] | ~collided[t]).all())


def test_torchrl_env_takes_configs_and_overrides():
    env = make_torchrl_env(SHORT, uavs__n_uavs=3, association__n_rf=3)
    assert env.group_map[GROUP] == ["uav_0", "uav_1", "uav_2"]
    assert env.full_action_spec[GROUP, "action"].space.n == 15
    with pytest.raises(ConfigError, match=r"bs\.n_bs"):
        make_torchrl_env(bs__n_bs=0)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ippo", "mappo", "qmix"])
def test_benchmarl_trains_and_skylane_evaluates(algo, tmp_path):
    from skylane.agents.evaluation import evaluate
    from skylane.integrations.benchmarl import BenchmarlPolicy, make_experiment, skylane_task

    task = skylane_task(SHORT)
    settings = dict(TINY)
    experiment = make_experiment(
        algo, task, seed=0, frames=settings.pop("frames"), out_dir=tmp_path, **settings
    )
    if algo == "mappo":  # the critic takes the centralised state
        assert experiment.state_spec is not None and "state" in list(experiment.state_spec.keys())
    experiment.run()
    assert experiment.total_frames == 100
    policy = BenchmarlPolicy.of(experiment)
    result = evaluate(task.scenario(), policy, 3, seed=1_000_000)
    assert len(result.rows) == 3
    assert 0 < result.summary["comm_optimality"] <= 1 + 1e-9
    assert 0 <= result.summary["ho_rate"] <= 1


def test_benchmarl_refuses_bad_settings():
    from skylane.integrations.benchmarl import experiment_config, make_experiment

    with pytest.raises(ValueError, match="'maddpg' is invalid"):
        make_experiment("maddpg")
    with pytest.raises(ValueError, match="multiple of n_envs"):
        experiment_config(1000, frames_per_batch=105, n_envs=10)
    with pytest.raises(ValueError, match="at most frames"):
        experiment_config(100, frames_per_batch=6000)
    with pytest.raises(ValueError, match="'nosuch' is unknown"):
        experiment_config(6000, nosuch=1)


def test_benchmarl_env_copies_fly_different_episodes():
    from skylane.integrations.benchmarl import skylane_task

    make = skylane_task(SHORT).get_env_fun(2, False, 7, "cpu")
    a, b = make(), make()
    assert not np.array_equal(a.reset()["state"].numpy(), b.reset()["state"].numpy())


@pytest.mark.slow
def test_study_marl_cli_writes_its_report(tmp_path):
    out = tmp_path / "marl"
    args = ["study", "marl", "--out", str(out), "--algos", "ippo", "--n-bs", "5", "--seeds", "1"]
    args += ["--frames", "100", "--frames-per-batch", "100", "--n-envs", "2", "--eval-episodes", "2"]
    result = CliRunner().invoke(app, [*args, "--baseline", ""])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cells"] == 1 and summary["rows"][0]["algo"] == "ippo"
    report = (out / "REPORT.md").read_text()
    assert "| ippo | 5 | 1 |" in report
    record = json.loads((out / "ippo-v10-bs5-s0-f100" / "result.json").read_text())
    assert record["frames_trained"] == 100
    # done cells are not trained again; the report is re-made from them
    again = CliRunner().invoke(app, [*args, "--baseline", "", "--report-only"])
    assert again.exit_code == 0 and (out / "REPORT.md").read_text().split("\n")[4:] == report.split("\n")[4:]


def test_study_marl_cli_bad_options_exit_2(tmp_path):
    for bad, message in (
        (["--n-bs", "5,x"], "comma-separated integers"),
        (["--algos", "maddpg"], "'maddpg'"),
        (["--frames", "100", "--frames-per-batch", "6000"], "at most frames"),
    ):
        result = CliRunner().invoke(app, ["study", "marl", "--out", str(tmp_path / "o"), *bad])
        assert result.exit_code == 2 and message in result.output, result.output
    result = CliRunner().invoke(app, ["study", "marl", "--out", str(tmp_path / "none"), "--report-only"])
    assert result.exit_code == 2 and "no finished cell" in result.output
