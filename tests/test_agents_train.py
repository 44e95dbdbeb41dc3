"""Training runs on the real env core: determinism, resume equivalence, checkpoint safety, outputs."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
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
        "agent.dqn.updates_per_step": 0.55,
        "agent.dqn.learning_starts": 10,
        "agent.dqn.buffer_size": 300,
        "agent.dqn.hidden": [32, 32],
        "agent.dqn.value_hidden": 16,
        "agent.dqn.advantage_hidden": 16,
        "agent.dqn.target_update": 7,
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
    with pytest.raises(CheckpointError, match=r"agent\.dqn\.lr: checkpoint 0\.0005, now 0\.001"):
        train(small_config(**{"agent.dqn.lr": 1e-3}), EPISODES + 2, out, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="network"):
        train(small_config(**{"agent.dqn.hidden": [16, 16]}), EPISODES + 2, out, resume=True, progress=False)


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


def test_a_checkpoint_from_before_the_algorithm_seam_resumes(straight, tmp_path):
    """Checkpoints written before skylane.agents.algorithm kept DQN's update credit among the run's counters, and
    the replay's comm reward under the paper's name r_tele."""
    from skylane.agents.checkpoint import save_checkpoint

    out = tmp_path / "legacy"
    train(small_config(), EPISODES, out, progress=False, checkpoint_every=3, stop_after=5)
    state = load_checkpoint(out / "checkpoint.pt")
    assert state["update_credit"] % 1.0 != 0.0  # 0.55 updates per step: a fractional credit is carried over
    state["counters"]["update_credit"] = state.pop("update_credit")
    state["replay"]["r_tele"] = state["replay"].pop("r_comm")  # the replay's name of r_comm then
    save_checkpoint(state, out / "checkpoint.pt")
    resumed = train(small_config(), EPISODES, out, resume=True, progress=False, checkpoint_every=3)
    assert resumed.metrics_csv.read_text() == straight.metrics_csv.read_text()
    assert resumed.updates == straight.updates


class _Coin:
    """The smallest algorithm the seam admits: uniformly random valid actions, no parameters, one counter."""

    def __init__(self, config, obs_dim, action_dims, device="cpu"):
        self.rng = np.random.default_rng(config.seed)
        self.n_tran = action_dims[0]
        self.updates = 0
        self.seen = 0

    architecture = property(lambda self: {"algo": "coin"})

    def act(self, obs, mask, progress):
        def pick(m):  # a random valid index along the last axis (the first one where none is valid)
            scores = self.rng.random(m.shape) * m
            return scores.argmax(axis=-1)

        return np.stack([pick(mask[..., : self.n_tran]), pick(mask[..., self.n_tran :])], axis=-1)

    def observe(self, obs, mask, actions, result):
        self.seen += int(result.acted.sum())

    def update(self):
        self.updates += 1
        return []

    def log_fields(self):
        return {"seen": float(self.seen)}

    def policy(self):
        raise NotImplementedError

    def state_dict(self):
        return {"coin": {"seen": self.seen, "updates": self.updates, "rng": self.rng.bit_generator.state}}

    def load_state_dict(self, state):
        self.seen, self.updates = state["coin"]["seen"], state["coin"]["updates"]
        self.rng.bit_generator.state = state["coin"]["rng"]


def test_the_training_loop_drives_any_algorithm_of_the_seam(tmp_path, monkeypatch):
    from skylane.agents import training

    monkeypatch.setattr(training, "make_algorithm", lambda config, *args: _Coin(config, *args))
    straight = train(small_config(), 6, tmp_path / "a", progress=False, checkpoint_every=2)
    header = straight.metrics_csv.read_text().splitlines()[0].split(",")
    assert header[:3] == ["episode", "global_step", "seen"]  # the algorithm's own column, no epsilon
    assert straight.updates == 6 * small_config().episode.duration // 2  # once per env step, 2 copies
    assert load_checkpoint(straight.checkpoint)["coin"]["seen"] > 0
    # the loop's resume contract holds for it too
    train(small_config(), 6, tmp_path / "b", progress=False, checkpoint_every=2, stop_after=3)
    resumed = train(small_config(), 6, tmp_path / "b", resume=True, progress=False, checkpoint_every=2)
    assert resumed.metrics_csv.read_text() == straight.metrics_csv.read_text()
