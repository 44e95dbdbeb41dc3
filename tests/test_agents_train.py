"""Training runs on the real env core: determinism, resume equivalence, checkpoint safety, outputs."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from skylane.agents import CheckpointError, train
from skylane.agents.checkpoint import load_checkpoint
from skylane.config import SkylaneConfig, load_config, with_overrides

EPISODES = 8


def small_config(**overrides) -> SkylaneConfig:
    """5-slot episodes, 2 env copies, a small net and 0.55 updates per env step (a fractional ratio)."""
    base = {
        "episode.duration": 5,
        "bs.n_bs": 8,
        "agent.n_envs": 2,
        "agent.updates_per_step": 0.55,
        "agent.learning_starts": 10,
        "agent.buffer_size": 300,
        "agent.hidden": [32, 32],
        "agent.value_hidden": 16,
        "agent.advantage_hidden": 16,
        "agent.target_update": 7,
        "agent.device": "cpu",
    }
    base.update(overrides)
    return with_overrides(SkylaneConfig(), base)


def weights(checkpoint: Path) -> dict[str, torch.Tensor]:
    state = load_checkpoint(checkpoint)["learner"]
    return {f"online.{k}": v for k, v in state["online"].items()} | {
        f"target.{k}": v for k, v in state["target"].items()
    }


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    out = tmp_path_factory.mktemp("straight")
    return train(small_config(), EPISODES, out, progress=False, checkpoint_every=3)


def test_outputs_of_a_run(straight):
    assert straight.episodes == EPISODES and straight.updates > 0
    lines = straight.metrics_csv.read_text().splitlines()
    header = lines[0].split(",")
    assert header[:3] == ["episode", "global_step", "epsilon"]
    for key in (
        "transport_return",
        "comm_return",
        "ho_rate",
        "collision_rate",
        "outage",
        "mean_speed",
        "length",
    ):
        assert key in header
    assert len(lines) == 1 + EPISODES
    assert [int(line.split(",")[0]) for line in lines[1:]] == list(range(1, EPISODES + 1))
    epsilons = [float(line.split(",")[2]) for line in lines[1:]]
    assert epsilons[0] > epsilons[-1] and epsilons == sorted(epsilons, reverse=True)
    assert load_config(straight.config_path) == small_config()
    assert torch.load(straight.checkpoint, weights_only=True)["counters"]["episodes"] == EPISODES


def test_tensorboard_tags(straight):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(straight.tensorboard_dir)).Reload()
    tags = set(events.Tags()["scalars"])
    expected = {"charts/transport_return", "charts/comm_return", "charts/ho_rate", "losses/td_loss"}
    assert expected | {"charts/SPS", "charts/epsilon"} <= tags


def test_same_seed_same_run_other_seed_other_run(straight, tmp_path):
    again = train(small_config(), EPISODES, tmp_path / "again", progress=False, checkpoint_every=3)
    assert again.metrics_csv.read_text() == straight.metrics_csv.read_text()
    for name, value in weights(straight.checkpoint).items():
        assert torch.equal(value, weights(again.checkpoint)[name]), name
    other = train(small_config(seed=1), EPISODES, tmp_path / "other", progress=False, checkpoint_every=3)
    assert other.metrics_csv.read_text() != straight.metrics_csv.read_text()


def test_interrupted_and_resumed_equals_straight(straight, tmp_path):
    out = tmp_path / "resumed"
    first = train(small_config(), EPISODES, out, progress=False, checkpoint_every=3, stop_after=5)
    assert first.episodes == 6  # 2 env copies finish together: 2, 4, 6
    # rows written after the last checkpoint by a crashed process must not survive the resume
    with first.metrics_csv.open("a") as fh:
        fh.write("7,999,0.5,stale row\n")
    resumed = train(small_config(), EPISODES, out, resume=True, progress=False, checkpoint_every=3)
    assert resumed.episodes == EPISODES and resumed.updates == straight.updates
    assert resumed.metrics_csv.read_text() == straight.metrics_csv.read_text()
    straight_state, resumed_state = load_checkpoint(straight.checkpoint), load_checkpoint(resumed.checkpoint)
    for name, value in weights(straight.checkpoint).items():
        assert torch.equal(value, weights(resumed.checkpoint)[name]), name
    for key, value in straight_state["learner"]["optimizer"]["state"][0].items():
        assert torch.equal(value, resumed_state["learner"]["optimizer"]["state"][0][key])
    assert straight_state["replay"]["rng"] == resumed_state["replay"]["rng"]
    assert torch.equal(straight_state["replay"]["obs"], resumed_state["replay"]["obs"])


def test_resume_of_a_finished_run_does_nothing(straight, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(straight.out_dir, out)
    result = train(small_config(), EPISODES, out, resume=True, progress=False)
    assert result.episodes == EPISODES and result.metrics_csv.read_text() == straight.metrics_csv.read_text()


def test_resume_under_another_config_is_a_clear_error(straight, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(straight.out_dir, out)
    with pytest.raises(CheckpointError, match=r"agent\.lr: checkpoint 0\.0005, now 0\.001"):
        train(small_config(**{"agent.lr": 1e-3}), EPISODES + 2, out, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="network"):
        train(small_config(**{"agent.hidden": [16, 16]}), EPISODES + 2, out, resume=True, progress=False)


def test_an_existing_run_needs_resume(straight):
    with pytest.raises(FileExistsError, match="resume"):
        train(small_config(), EPISODES, straight.out_dir, progress=False)


def test_resume_without_a_checkpoint_starts_fresh(tmp_path):
    result = train(small_config(), 2, tmp_path / "fresh", resume=True, progress=False, tensorboard=False)
    assert result.episodes == 2 and result.checkpoint.is_file()


class _Payload:
    def __reduce__(self):
        return (print, ("code ran from a checkpoint",))


def test_checkpoints_load_weights_only_and_refuse_code(straight, tmp_path):
    state = torch.load(straight.checkpoint, weights_only=True)  # only tensors and plain containers inside
    assert state["format"] == "skylane-agent-checkpoint"
    evil = tmp_path / "evil.pt"
    torch.save({"format": "skylane-agent-checkpoint", "payload": _Payload()}, evil)
    with pytest.raises(CheckpointError, match="not a loadable skylane checkpoint"):
        load_checkpoint(evil)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not a skylane agent checkpoint"):
        load_checkpoint(foreign)
