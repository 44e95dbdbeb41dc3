"""Training of skylane's learners on the batched env core (docs/MODEL.md section 7; the paper's Algorithm 1).

The loop is the algorithm seam's (skylane.agents.algorithm): per environment step (one slot of all
``agent.n_envs`` copies) the algorithm acts for every UAV of every copy, the core steps, the algorithm observes
the result and makes the gradient steps it pays for (the DQN family, skylane.agents.dqn: epsilon-greedy actions
of one shared network, one shared replay of the flying UAVs' transitions, ``n_envs * updates_per_step`` gradient
steps once ``learning_starts`` transitions are stored).

Outputs in ``out_dir``: ``metrics.csv`` (one row per training episode: its index, the global step, the
algorithm's own columns (DQN: epsilon) and docs/MODEL.md section 8's metrics), ``config.toml`` (the resolved
config), ``tb/`` (TensorBoard, CleanRL-style tags) and ``checkpoint.pt``, rewritten atomically every
``checkpoint_every`` episodes and at the end. Resuming restores the algorithm's state (weights, optimizer, replay,
its generators), each env copy's generator, the env core's state and the counters, so on CPU a run interrupted at N episodes and resumed to 2N matches a
straight 2N run bit for bit.

Seeds: the env copies draw from ``SeedSequence(config.seed).spawn(n_envs)`` (the core's rule); the algorithm
seeds itself from ``config.seed`` on streams independent of the env's (skylane.agents.dqn.DQN says how), and
torch's global generator is left alone.
"""

from __future__ import annotations

import contextlib
import csv
import io
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from skylane.agents.algorithm import Progress, make_algorithm
from skylane.agents.checkpoint import (
    CheckpointError,
    check_like,
    config_differences,
    fingerprint,
    from_safe,
    load_checkpoint,
    save_checkpoint,
    to_safe,
)
from skylane.config import ConfigError, SkylaneConfig, from_dict, save_config
from skylane.files import atomic_write_text
from skylane.folders import claim, is_training_folder

__all__ = ["DeviceError", "TrainResult", "TrainingRun", "resolve_device", "train"]

CHECKPOINT_FILE, METRICS_FILE, CONFIG_FILE, TENSORBOARD_DIR = (
    "checkpoint.pt",
    "metrics.csv",
    "config.toml",
    "tb",
)
RECENT_EPISODES = 20  # the progress bar shows means over this many latest episodes
LOSS_LOG_EVERY = 100  # gradient steps per losses/td_loss point

CoreFactory = Callable[[SkylaneConfig, int], Any]


class DeviceError(RuntimeError):
    """A torch device that this machine does not have."""


def resolve_device(device: str) -> torch.device:
    """``auto``: CUDA where a GPU is visible, else CPU; ``cuda`` without a GPU is an error."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise DeviceError("device 'cuda' was requested but torch sees no CUDA GPU (use --device auto or cpu)")
    return torch.device(device)


def _default_core(config: SkylaneConfig, n_envs: int) -> Any:
    from skylane.env.core import AerialHighwayCore

    return AerialHighwayCore(config, n_envs)


def _resume_fingerprint(config: SkylaneConfig) -> dict[str, Any]:
    """The config a resumed run must share with its checkpoint: everything but the device it runs on (options at
    their defaults left out, as in cell keys, so that runs checkpointed before an option existed resume)."""
    data = config.identity_dict()
    data["agent"] = {k: v for k, v in data["agent"].items() if k != "device"}
    return data


def _comparable(config: dict[str, Any]) -> dict[str, Any]:
    """A stored config in today's layout (whatever layout it was saved in), without the device, for messages."""
    with contextlib.suppress(ConfigError):  # a config this skylane no longer accepts is compared as stored
        config = from_dict(SkylaneConfig, config).to_dict()
    return {**config, "agent": {k: v for k, v in config.get("agent", {}).items() if k != "device"}}


class TrainingRun:
    """Everything that determines a training run's future: the env core, the algorithm (skylane.agents.algorithm:
    its parameters, replay, generators), the current observations and the counters.

    ``planned_episodes`` sets the schedules' horizon (e.g. epsilon decays linearly over the first
    ``eps_fraction`` of the run's nominal ``planned_episodes * duration`` env-copy slots, docs/MODEL.md section 7).
    """

    def __init__(
        self,
        config: SkylaneConfig,
        planned_episodes: int,
        device: str | torch.device = "cpu",
        core_factory: CoreFactory | None = None,
    ):
        self.config = config
        self.device = torch.device(device)
        self.core = (core_factory or _default_core)(config, config.agent.n_envs)
        self.algorithm = make_algorithm(config, self.core.obs_dim, self.core.action_dims, self.device)
        self.obs, self.mask = self.core.reset(config.seed)
        self.planned_episodes = int(planned_episodes)
        self.episodes = 0  # finished training episodes (over all env copies)
        self.global_step = 0  # env-copy slots stepped

    @property
    def architecture(self) -> dict[str, Any]:
        return self.algorithm.architecture

    def progress(self) -> Progress:
        return Progress(self.global_step, self.planned_episodes * self.config.episode.duration)

    def step(self) -> tuple[list[dict[str, Any]], list[torch.Tensor]]:
        """One env step plus the gradient steps it pays for -> (rows of the episodes that ended, TD
        losses)."""
        ended = self.env_step(self.algorithm.act(self.obs, self.mask, self.progress()))
        losses = self.algorithm.update()
        return self.episode_rows(ended), losses

    def env_step(self, actions: np.ndarray) -> list[dict[str, Any]]:
        """Step the core with ``actions`` and let the algorithm observe it -> the metrics of the episodes that
        ended (a population, skylane.agents.population, makes the gradient steps itself)."""
        res = self.core.step(actions)
        self.algorithm.observe(self.obs, self.mask, actions, res)
        self.obs, self.mask = res.obs, res.mask
        self.global_step += self.obs.shape[0]
        return res.episodes

    def episode_rows(self, ended: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """metrics.csv's rows of the episodes that ended (counted here)."""
        rows = []
        fields = self.algorithm.log_fields()
        for metrics in ended:
            self.episodes += 1
            rows.append({"episode": self.episodes, "global_step": self.global_step, **fields, **metrics})
        return rows

    def state_dict(self) -> dict[str, Any]:
        """The whole run as weights_only-safe data (see skylane.agents.checkpoint)."""
        arch = self.architecture
        return {
            "architecture": arch,
            "architecture_fingerprint": fingerprint(arch),
            "config": self.config.to_dict(),
            "config_fingerprint": fingerprint(_resume_fingerprint(self.config)),
            **self.algorithm.state_dict(),
            "core": to_safe(self.core.get_state()),
            "obs": torch.from_numpy(self.obs.copy()),
            "mask": torch.from_numpy(self.mask.copy()),
            "counters": {
                "episodes": self.episodes,
                "global_step": self.global_step,
                "planned_episodes": self.planned_episodes,
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a checkpoint of the same architecture and config (else CheckpointError); one whose
        fingerprints match but whose replay, core or optimiser does not restore is a CheckpointError too, so that
        a sweep moves it aside (skylane.experiments.runner) instead of failing on every retry."""
        try:
            self._load_state_dict(state)
        except CheckpointError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, AttributeError, RuntimeError) as err:
            reason = " ".join(
                str(err).split()
            )  # one line: torch lists a state dict's mismatches line by line
            raise CheckpointError(
                f"the checkpoint does not restore ({type(err).__name__}: {reason})"
            ) from None

    def _load_state_dict(self, state: dict[str, Any]) -> None:
        if state["architecture_fingerprint"] != fingerprint(self.architecture):
            raise CheckpointError(
                f"the checkpoint's network ({state['architecture']}) is not this run's ({self.architecture})"
            )
        if state["config_fingerprint"] != fingerprint(_resume_fingerprint(self.config)):
            diffs = config_differences(_comparable(state["config"]), _comparable(self.config.to_dict()))
            raise CheckpointError("the checkpoint was trained under another config: " + "; ".join(diffs))
        self.algorithm.load_state_dict(state)
        core, obs, mask = from_safe(state["core"]), state["obs"].numpy(), state["mask"].numpy()
        check_like({"core": core, "obs": obs, "mask": mask}, {"core": self.core.get_state(), "obs": self.obs,
                   "mask": self.mask}, "checkpoint")  # fmt: skip
        self.core.set_state(core)
        self.obs, self.mask = obs.astype(self.obs.dtype), mask.astype(self.mask.dtype)  # (astype copies)
        counters = state["counters"]
        self.episodes, self.global_step = int(counters["episodes"]), int(counters["global_step"])
        self.planned_episodes = int(counters["planned_episodes"])


@dataclass(frozen=True)
class TrainResult:
    """Where a training run's outputs are and how far it got."""

    out_dir: Path
    metrics_csv: Path
    checkpoint: Path
    config_path: Path
    tensorboard_dir: Path
    episodes: int  # finished training episodes in total (over every call that resumed this run)
    global_step: int  # env-copy slots stepped in total
    updates: int  # gradient steps in total
    wall_s: float  # wall time of this call
    steps_per_s: float  # env-copy slots per second in this call
    stacked: bool = False  # trained in a population's stacked update (skylane.agents.population)


class _MetricsCsv:
    """The per-episode metrics table. On resume it keeps exactly the rows the checkpoint has seen (later rows
    were written after the last checkpoint, and the resumed run writes them again)."""

    def __init__(self, path: Path, keep_rows: int):
        self.path = path
        self.fieldnames: list[str] | None = None
        if keep_rows > 0:
            if not path.is_file():
                raise CheckpointError(
                    f"{path} is missing but the checkpoint has seen {keep_rows} episodes: their history would be "
                    "lost; restore the file, or start the run afresh in another folder"
                )
            with path.open(newline="") as fh:  # newline="": the lines as written, "\n" (no translation)
                lines = fh.read().splitlines(keepends=True)
            if len(lines) < keep_rows + 1:
                raise CheckpointError(
                    f"{path} has {len(lines) - 1} rows but the checkpoint has seen {keep_rows}"
                )
            atomic_write_text(path, "".join(lines[: keep_rows + 1]))
            self.fieldnames = next(csv.reader(io.StringIO(lines[0])))
            self.file = path.open("a", newline="")
        else:
            self.file = path.open("w", newline="")
        self.writer = None if self.fieldnames is None else self._writer(self.fieldnames)

    def _writer(self, fieldnames: list[str]) -> csv.DictWriter:
        return csv.DictWriter(self.file, fieldnames, lineterminator="\n")  # as every other skylane CSV

    def write(self, row: dict[str, Any]) -> None:
        if self.writer is None:
            self.fieldnames = list(row)
            self.writer = self._writer(self.fieldnames)
            self.writer.writeheader()
        self.writer.writerow(row)

    def flush(self) -> None:
        self.file.flush()

    def close(self) -> None:
        self.file.close()


@contextmanager
def _cpu_settings() -> Iterator[None]:
    """One intra-op thread and denormals flushed to zero while training, restored afterwards.

    At the paper's sizes (batch 32) extra threads cost more in hand-offs than they save, and on a busy machine
    they oversubscribe the cores (measured: 17x slower with 2 threads on 2 loaded cores). Adam's moment
    estimates of weights whose gradient has gone to zero (dead ReLUs) decay into the denormal range, where x86
    arithmetic is many times slower. torch has no getter for the denormal mode: it is restored to the default
    (off).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)
        torch.set_num_threads(threads)


def train(
    config: SkylaneConfig,
    episodes: int,
    out_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    checkpoint_every: int = 100,
    *,
    stop_after: int | None = None,
    core_factory: CoreFactory | None = None,
    tensorboard: bool = True,
) -> TrainResult:
    """Train ``config.agent.algo`` for ``episodes`` training episodes (in total), writing to ``out_dir``.

    ``resume``: continue the run in ``out_dir`` from its checkpoint (a fresh start if there is none, so a
    sweep can always pass it); the config must match the checkpoint's (the device may differ), and the epsilon
    schedule stays the one the run started with. Without ``resume`` an existing run in ``out_dir`` is an
    error. ``stop_after``: end this call once that many episodes are done in total, leaving a checkpoint (a
    time-sliced run); the schedule still follows ``episodes``. ``core_factory(config, n_envs)`` replaces the
    env core (tests).
    """
    _check_schedule(episodes, checkpoint_every)
    start = time.perf_counter()
    paths = _run_paths(out_dir, resume)
    device = resolve_device(config.agent.device)

    with _cpu_settings():
        run = _start_run(config, episodes, device, core_factory, paths, resume)
        first_step, first_episode = run.global_step, run.episodes
        target = episodes if stop_after is None else min(episodes, stop_after)
        if run.episodes < target:
            _loop(run, target, episodes, paths, checkpoint_every, progress, tensorboard)
    return _result(run, paths, time.perf_counter() - start, first_step, first_episode)


def _check_schedule(episodes: int, checkpoint_every: int) -> None:
    if episodes < 1:
        raise ValueError(f"episodes = {episodes} is invalid: allowed >= 1")
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every = {checkpoint_every} is invalid: allowed >= 1")


def _run_paths(out_dir: str | Path, resume: bool) -> dict[str, Path]:
    """A run's output files in ``out_dir`` (created); without ``resume`` a run already there is an error. Leftovers
    of a write killed part-way are removed."""
    out_dir = Path(out_dir)
    paths = {name: out_dir / name for name in (CHECKPOINT_FILE, METRICS_FILE, CONFIG_FILE, TENSORBOARD_DIR)}
    claim(
        out_dir, is_training_folder, "training run"
    )  # a folder of the user's own: nothing of it is overwritten
    if not resume and (paths[CHECKPOINT_FILE].exists() or paths[METRICS_FILE].exists()):
        raise FileExistsError(
            f"{out_dir} already holds a training run: resume it (--resume) or choose another --out"
        )
    for name in (CHECKPOINT_FILE, METRICS_FILE, CONFIG_FILE):
        # a write killed part-way (SIGKILL, power loss) leaves its temporary file (skylane.files.atomic_write)
        for stale in out_dir.glob(f".{name}.*.tmp"):
            stale.unlink(missing_ok=True)
    return paths


def _start_run(
    config: SkylaneConfig,
    episodes: int,
    device: torch.device,
    core_factory: CoreFactory | None,
    paths: dict[str, Path],
    resume: bool,
) -> TrainingRun:
    """The run, restored from its checkpoint where ``resume`` finds one; its resolved config written."""
    run = TrainingRun(config, episodes, device, core_factory)
    if resume and paths[CHECKPOINT_FILE].exists():
        run.load_state_dict(load_checkpoint(paths[CHECKPOINT_FILE], map_location=device))
        # more episodes than asked for would be taken as finished; a finished run ends up to n_envs - 1 past its
        # target (the env copies' episodes that ended in its last step)
        if run.episodes >= episodes + config.agent.n_envs:
            raise ValueError(
                f"{paths[CHECKPOINT_FILE]} holds {run.episodes} training episodes, more than the {episodes} asked "
                f"for: resume with episodes >= {run.episodes}, or train the {episodes} elsewhere"
            )
    save_config(config, paths[CONFIG_FILE])
    return run


def _result(
    run: TrainingRun, paths: dict[str, Path], wall: float, first_step: int, first_episode: int
) -> TrainResult:
    return TrainResult(
        out_dir=paths[CHECKPOINT_FILE].parent,
        metrics_csv=paths[METRICS_FILE],
        checkpoint=paths[CHECKPOINT_FILE],
        config_path=paths[CONFIG_FILE],
        tensorboard_dir=paths[TENSORBOARD_DIR],
        episodes=run.episodes,
        global_step=run.global_step,
        updates=run.algorithm.updates,
        wall_s=wall,
        steps_per_s=(run.global_step - first_step) / wall if run.episodes > first_episode else 0.0,
    )


class _ProgressBar:
    """The training run's progress bar (rich, like the sweeps'), with the recent returns beside it."""

    def __init__(self, name: str, total: int, done: int, enabled: bool):
        self.progress = None
        if not enabled:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            TextColumn("{task.fields[stats]}"),
        )
        self.progress.start()
        self.task = self.progress.add_task(name, total=total, completed=done, stats="")

    def update(self, episodes: int, stats: str) -> None:
        if self.progress is not None:
            self.progress.update(self.task, advance=episodes, stats=stats)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()


class _RunLog:
    """One run's outputs while it trains: metrics.csv, TensorBoard (CleanRL's tags), the losses' points and a
    checkpoint every ``checkpoint_every`` episodes. ``state`` gives what a checkpoint holds (default
    ``run.state_dict``)."""

    def __init__(
        self,
        run: TrainingRun,
        paths: dict[str, Path],
        checkpoint_every: int,
        tensorboard: bool,
        state: Callable[[], dict[str, Any]] | None = None,
    ):
        self.run = run
        self.paths = paths
        self.checkpoint_every = checkpoint_every
        self.state = state or run.state_dict
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            # purge_step drops the TensorBoard points an interrupted earlier call logged after its checkpoint,
            # which this call logs again; TensorBoard drops steps >= purge_step, and the checkpoint's own step was
            # logged before it was saved, so the purge starts one step later
            self.writer = SummaryWriter(
                str(paths[TENSORBOARD_DIR]), purge_step=run.global_step + 1 if run.global_step else None
            )
            if not run.global_step:  # the resolved config, once per run, as TOML (the run's own config.toml)
                self.writer.add_text("config", "```toml\n" + paths[CONFIG_FILE].read_text() + "```", 0)
        self.table = _MetricsCsv(paths[METRICS_FILE], run.episodes)
        self.recent: deque[dict[str, Any]] = deque(maxlen=RECENT_EPISODES)
        self.pending: list[torch.Tensor] = []
        self.saved_at = run.episodes
        self.start, self.first_step = time.perf_counter(), run.global_step
        self.fields = list(run.algorithm.log_fields())  # the algorithm's own metrics.csv columns

    def log_losses(self) -> None:
        if self.writer is not None and self.pending:
            self.writer.add_scalar(
                "losses/td_loss", torch.stack(self.pending).mean().item(), self.run.global_step
            )
        self.pending.clear()

    def checkpoint(self) -> None:
        self.log_losses()
        self.table.flush()
        if self.writer is not None:
            self.writer.flush()
        save_checkpoint(self.state(), self.paths[CHECKPOINT_FILE])
        self.saved_at = self.run.episodes

    def record(self, rows: list[dict[str, Any]], losses: list[torch.Tensor]) -> None:
        """One step's ended episodes and TD losses; a checkpoint when the episode count crosses a multiple of
        ``checkpoint_every``."""
        self.pending += losses
        if len(self.pending) >= LOSS_LOG_EVERY:
            self.log_losses()
        if not rows:
            return
        writer = self.writer
        sps = self.steps_per_s()
        for row in rows:
            self.table.write(row)
            self.recent.append(row)
            if writer is not None:
                step = row["global_step"]
                # CleanRL's tags, so its dashboards and scripts read a skylane run as they read their own
                writer.add_scalar(
                    "charts/episodic_return", row["transport_return"] + row["comm_return"], step
                )
                writer.add_scalar("charts/episodic_length", row["length"], step)
                writer.add_scalar("charts/transport_return", row["transport_return"], step)
                writer.add_scalar("charts/comm_return", row["comm_return"], step)
                writer.add_scalar("charts/ho_rate", row["ho_rate"], step)
                writer.add_scalar("charts/collision_rate", row["collision_rate"], step)
                for name in self.fields:  # the algorithm's own columns (DQN: charts/epsilon)
                    writer.add_scalar(f"charts/{name}", row[name], step)
                writer.add_scalar("charts/SPS", sps, step)
        if self.run.episodes // self.checkpoint_every > self.saved_at // self.checkpoint_every:
            self.checkpoint()

    def steps_per_s(self) -> float:
        return (self.run.global_step - self.first_step) / max(time.perf_counter() - self.start, 1e-9)

    def stats(self) -> str:
        """The progress bar's text: means over the latest episodes."""
        recent = self.recent
        return (
            f"tran {np.mean([r['transport_return'] for r in recent]):.2f}  "
            f"comm {np.mean([r['comm_return'] for r in recent]):.2f}  "
            f"ho {np.mean([r['ho_rate'] for r in recent]):.3f}  "
            + "".join(f"{name} {recent[-1][name]:.2f}  " for name in self.fields)
            + f"{self.steps_per_s():.0f} sps"
        )

    def finish(self) -> None:
        """The last checkpoint, unless the latest episode is already in one."""
        if self.saved_at != self.run.episodes:
            self.checkpoint()

    def close(self) -> None:
        self.table.close()
        if self.writer is not None:
            self.writer.close()


def _loop(
    run: TrainingRun,
    target: int,
    episodes: int,
    paths: dict[str, Path],
    checkpoint_every: int,
    progress: bool,
    tensorboard: bool,
) -> None:
    """Step ``run`` until ``target`` episodes, logging every episode and checkpointing every
    ``checkpoint_every``."""
    log = _RunLog(run, paths, checkpoint_every, tensorboard)
    bar = _ProgressBar(run.config.agent.algo, episodes, run.episodes, enabled=progress)
    try:
        while run.episodes < target:
            rows, losses = run.step()
            log.record(rows, losses)
            if rows:
                bar.update(len(rows), log.stats())
        log.finish()
    finally:
        bar.close()
        log.close()
