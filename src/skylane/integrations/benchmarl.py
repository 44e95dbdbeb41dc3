"""BenchMARL on skylane with no glue (needs the ``[marl]`` extra): a task of any SkylaneConfig, BenchMARL experiments
of its algorithms (IPPO, MAPPO, QMIX, ... by name) and the adapter that evaluates a trained BenchMARL policy with
skylane's own evaluation (skylane.agents.evaluate: comm optimality against skylane.oracle, HO rate, ...).

    from skylane.integrations.benchmarl import make_experiment, skylane_task
    experiment = make_experiment("mappo", skylane_task(bs__n_bs=15), seed=0, frames=80_000, out_dir="runs/mappo")
    experiment.run()

The task is the TorchRL env of skylane.integrations.torchrl (flat Discrete(5 * n_rf) actions with the joint mask,
the episode ending when every UAV is done, ``state`` the stacked observations): MAPPO's critic and QMIX's mixer
take that state, IPPO's critic each UAV's own observation. BenchMARL runs non-vectorised tasks as a SerialEnv of
copies; each copy of one env function gets its own seed (``_copy_seed``), so they never fly the same episodes.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

try:
    import torch
    from benchmarl.algorithms import algorithm_config_registry
    from benchmarl.environments.common import Task
    from benchmarl.environments.pettingzoo.common import PettingZooClass
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from tensordict import TensorDict
    from torchrl.envs import EnvBase
    from torchrl.envs.utils import ExplorationType, set_exploration_type
except ImportError as err:  # pragma: no cover - the extra is absent
    raise ImportError(
        f"skylane.integrations.benchmarl needs BenchMARL ({err}): pip install 'skylane[marl]'"
    ) from err

from skylane.config import SkylaneConfig, from_dict
from skylane.env.core import N_TRANSPORT_ACTIONS
from skylane.env.parallel import ConfigLike, resolve_config
from skylane.integrations.torchrl import GROUP, make_torchrl_env

__all__ = [
    "ALGORITHMS",
    "EXPERIMENT_DEFAULTS",
    "BenchmarlPolicy",
    "SkylaneTask",
    "SkylaneTaskClass",
    "experiment_config",
    "make_experiment",
    "skylane_task",
]

ALGORITHMS = tuple(algorithm_config_registry)  # BenchMARL's names: ippo, mappo, qmix, vdn, iql, ...
DISCRETE = ("ippo", "mappo", "qmix", "vdn", "iql", "masac", "isac")  # those that take discrete actions


def _copy_seed(seed: int, copy: int) -> int:
    """The first-reset seed of env copy ``copy`` of a task seeded ``seed`` (< 2**32, so never an evaluation
    stream of skylane.agents.evaluation, which sets the top bit of 64)."""
    return int(np.random.SeedSequence([int(seed), int(copy)]).generate_state(1, np.uint32)[0])


class SkylaneTaskClass(PettingZooClass):
    """The BenchMARL task of one skylane scenario: ``config`` is the SkylaneConfig as a nested dict
    (``SkylaneConfig.to_dict()``), what BenchMARL logs as the task's hyperparameters. The spec methods are those of
    BenchMARL's PettingZoo tasks (the env is TorchRL's PettingZoo wrapper); build it with :func:`skylane_task`."""

    def scenario(self) -> SkylaneConfig:
        return from_dict(SkylaneConfig, self.config)

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        if continuous_actions:
            raise ValueError(
                "skylane's actions are discrete: choose an algorithm that takes discrete actions"
            )
        config, copies = self.scenario(), itertools.count()
        base = config.seed if seed is None else seed
        return lambda: make_torchrl_env(config, seed=_copy_seed(base, next(copies)), device=device)

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_state(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False  # the Fig. 1 renderer costs more than a slot: `skylane render` draws episodes

    def max_steps(self, env: EnvBase) -> int:
        return self.scenario().episode.duration

    @staticmethod
    def env_name() -> str:
        return "skylane"

    @staticmethod
    def log_info(batch: Any) -> dict[str, float]:
        """Per collected batch: the mean per-UAV r_tran, r_comm and handovers per slot of the UAVs flying."""
        info, flying = batch.get(("next", GROUP, "info")), batch.get((GROUP, "mask"), None)
        keep = flying if flying is not None else torch.ones(info.batch_size, dtype=torch.bool)
        return {f"skylane/{k}": float(info[k][keep].float().mean()) for k in ("r_tran", "r_comm", "handover")}


class SkylaneTask(Task):
    """BenchMARL's enum of skylane tasks: ``AERIAL_HIGHWAY``, the paper's scenario (docs/MODEL.md's defaults);
    ``get_task(config=SkylaneConfig(...).to_dict())`` or :func:`skylane_task` for any other."""

    AERIAL_HIGHWAY = None

    @staticmethod
    def associated_class() -> type[SkylaneTaskClass]:
        return SkylaneTaskClass

    def get_from_yaml(self, path: str | None = None) -> SkylaneTaskClass:
        """The paper's scenario, or the skylane TOML at ``path`` (skylane's configs are TOML, not BenchMARL's
        yaml)."""
        return self.get_task(resolve_config(path).to_dict())


def skylane_task(config: ConfigLike = None, **overrides: Any) -> SkylaneTaskClass:
    """The BenchMARL task of scenario ``config`` (a SkylaneConfig, a dict, a TOML path or None for the paper's, with
    ``section__field`` overrides as skylane.parallel_env takes them); bad values raise skylane.config.ConfigError."""
    return SkylaneTask.AERIAL_HIGHWAY.get_task(resolve_config(config, **overrides).to_dict())


# the settings skylane chooses (BenchMARL's defaults otherwise): the paper's discount, BenchMARL's collection sizes
EXPERIMENT_DEFAULTS = {"gamma": 0.8, "n_envs": 10, "frames_per_batch": 6000}


def experiment_config(
    frames: int,
    out_dir: str | Path | None = None,
    *,
    gamma: float = EXPERIMENT_DEFAULTS["gamma"],
    n_envs: int = EXPERIMENT_DEFAULTS["n_envs"],
    frames_per_batch: int = EXPERIMENT_DEFAULTS["frames_per_batch"],
    **fields: Any,
) -> ExperimentConfig:
    """BenchMARL's default experiment (``base_experiment.yaml``) for ``frames`` env frames (one frame: one slot of
    all UAVs of one env copy), with ``gamma`` (default the paper's 0.8, as BDDQN's), ``n_envs`` env copies and
    ``frames_per_batch`` frames per collection, on- and off-policy alike; CSV logs and a checkpoint at the end in
    ``out_dir``, no BenchMARL evaluation and no rendering (skylane's evaluation runs after). ``fields``: any other
    ExperimentConfig field."""
    if frames < 1 or frames_per_batch < 1 or n_envs < 1:
        raise ValueError(
            f"frames = {frames}, frames_per_batch = {frames_per_batch}, n_envs = {n_envs}: each must be >= 1"
        )
    if frames_per_batch > frames:
        raise ValueError(
            f"frames_per_batch = {frames_per_batch} is invalid: allowed at most frames = {frames}"
        )
    if frames_per_batch % n_envs:
        raise ValueError(
            f"frames_per_batch = {frames_per_batch} is invalid: allowed a multiple of n_envs = {n_envs}"
        )
    cfg = ExperimentConfig.get_from_yaml()
    settings = {
        "max_n_frames": frames,
        "gamma": gamma,
        "on_policy_collected_frames_per_batch": frames_per_batch,
        "on_policy_n_envs_per_worker": n_envs,
        "on_policy_minibatch_size": min(cfg.on_policy_minibatch_size, frames_per_batch),
        "off_policy_collected_frames_per_batch": frames_per_batch,
        "off_policy_n_envs_per_worker": n_envs,
        "evaluation": False,
        "render": False,
        "loggers": ["csv"] if out_dir is not None else [],
        "create_json": False,
        "save_folder": str(out_dir) if out_dir is not None else None,
        "checkpoint_at_end": out_dir is not None,
        **fields,
    }
    for name, value in settings.items():
        if not hasattr(cfg, name):
            raise ValueError(f"experiment field {name!r} is unknown to BenchMARL's ExperimentConfig")
        setattr(cfg, name, value)
    return cfg


def make_experiment(
    algo: str,
    task: SkylaneTaskClass | None = None,
    *,
    seed: int = 0,
    frames: int = 6000,
    out_dir: str | Path | None = None,
    **fields: Any,
) -> Experiment:
    """A BenchMARL experiment of algorithm ``algo`` (a name of ``ALGORITHMS`` that takes discrete actions; its
    BenchMARL defaults) on ``task`` (default: the paper's scenario), actor and critic BenchMARL's default MLP;
    ``fields`` go to :func:`experiment_config`. ``out_dir`` must exist (BenchMARL writes its run folder in it)."""
    if algo not in DISCRETE:
        raise ValueError(
            f"algo = {algo!r} is invalid: allowed {', '.join(DISCRETE)} (skylane's actions are discrete)"
        )
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    return Experiment(
        task=task if task is not None else skylane_task(),
        algorithm_config=algorithm_config_registry[algo].get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=seed,
        config=experiment_config(frames, out_dir, **fields),
    )


class BenchmarlPolicy:
    """A trained BenchMARL policy as a skylane policy (``act(core, obs, mask)``, what skylane.agents.evaluate runs):
    greedy (TorchRL's deterministic exploration: the masked argmax), over the joint mask of the flat actions;
    the pair a -> (a // n_rf, a % n_rf) goes to the core. UAVs that are done get an all-allowed mask (the core
    ignores their actions)."""

    def __init__(self, policy: Any, n_rf: int):
        self.policy, self.n_rf = policy, n_rf

    @classmethod
    def of(cls, experiment: Experiment) -> BenchmarlPolicy:
        return cls(experiment.policy, experiment.task.scenario().association.n_rf)

    def act(self, core: Any, obs: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, None]:
        E, U = obs.shape[:2]
        meta, cand = mask[..., :N_TRANSPORT_ACTIONS], mask[..., N_TRANSPORT_ACTIONS:]
        joint = (meta[..., :, None] & cand[..., None, :]).reshape(E, U, -1)
        joint[~core.flying] = True
        td = TensorDict(
            {
                GROUP: TensorDict(
                    {
                        "observation": torch.as_tensor(obs, dtype=torch.float32),
                        "action_mask": torch.as_tensor(joint, dtype=torch.bool),
                    },
                    batch_size=[E, U],
                )
            },
            batch_size=[E],
        )
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            a = self.policy(td).get((GROUP, "action")).numpy().astype(np.int64)
        return np.stack(np.divmod(a, self.n_rf), axis=-1), None
