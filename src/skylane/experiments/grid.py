"""Experiment grids: algorithm x target speed x number of BSs x seed, each cell one train-then-evaluate run.

A cell is identified by a hash of everything that determines its result: the resolved scenario + learner
config (``SkylaneConfig.to_dict()``), the algorithm, the training and evaluation budget and skylane's version.
Two sweeps that ask for the same cell share its result; changing any config value, the budget or skylane's
version makes a new cell.

Seeds: a cell with seed ``s`` trains with ``config.seed = s`` and is evaluated on episodes drawn from the root
seed ``EVAL_SEED_OFFSET + s``, a root no training run uses, so the greedy policy is scored on episodes it
never saw (docs/MODEL.md section 9). Every algorithm with seed ``s`` is evaluated on the same episodes (common
random numbers), which makes the comparison of two algorithms a paired one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import skylane
from skylane.config import ConfigError, SkylaneConfig, from_dict, read_toml
from skylane.folders import check_name
from skylane.registry import LEARNERS, POLICIES, TRANSPORTS

__all__ = [
    "ALGOS",
    "BASELINES",
    "EVAL_SEED_OFFSET",
    "LEARNERS",
    "TRANSPORTS",
    "Cell",
    "GridSpec",
    "is_baseline",
    "load_grid",
    "merge_tables",
]

BASELINES = POLICIES
ALGOS = (*LEARNERS, *BASELINES)  # a baseline may also name its transport rule: "a3@vmax"


def is_baseline(algo: str) -> bool:
    """A rule-based policy, ``NAME`` or ``NAME@TRANSPORT`` (skylane.baselines.make_policy's names)."""
    rule, at, transport = algo.partition("@")
    return rule in BASELINES and (not at or transport in TRANSPORTS)


def _check_algo(algo: str, what: str) -> None:
    if algo not in LEARNERS and not is_baseline(algo):
        raise ValueError(
            f"{what} {algo!r} is unknown: allowed {', '.join(ALGOS)}, or a baseline with a transport rule "
            f"(NAME@TRANSPORT, TRANSPORT one of {', '.join(TRANSPORTS)}; e.g. a3@vmax)"
        )


# Training roots are the cell seeds (small integers); evaluation roots sit far above them.
EVAL_SEED_OFFSET = 1_000_000
KEY_LENGTH = 16  # hex digits of the SHA-256 kept: 64 bits, no collision in any realistic sweep


def joint_learner_base(base: SkylaneConfig) -> SkylaneConfig:
    """``base`` for DDQN, whose one Q over the joint actions learns Eq. 16's summed reward: a base that splits
    the rewards between the branches (a study variant run by ``skylane reproduce --variant``) keeps every other
    choice, and DDQN learns the sum with the paper's scale, since ``reward.comm_scale`` is there to sharpen the
    comm branch's own targets and on the sum it would re-weight transport against communication instead. A base
    without split rewards is returned as it is, so every other cell keeps its key."""
    dqn = base.agent.dqn
    if dqn.branch_rewards != "split":
        return base
    dqn = dataclasses.replace(dqn, branch_rewards="sum", value_streams="shared", branch_gammas=())
    return dataclasses.replace(
        base,
        agent=dataclasses.replace(base.agent, dqn=dqn),
        reward=dataclasses.replace(base.reward, comm_scale=1.0),
    )


@dataclass(frozen=True)
class Cell:
    """One train-then-evaluate run. ``episodes`` = training episodes (0 for a rule-based baseline)."""

    algo: str
    target_speed: float
    n_bs: int
    seed: int
    episodes: int
    eval_episodes: int
    base: SkylaneConfig = field(default_factory=SkylaneConfig, compare=True, repr=False)
    variant: str = ""  # the name of the base config in a study (skylane.paper.study); "" elsewhere

    def __post_init__(self) -> None:
        _check_algo(self.algo, "algorithm")
        if self.variant:
            check_name(self.variant, "variant")  # part of the cell's folder name (skylane.experiments.store)
        if not self.learned and self.episodes != 0:
            object.__setattr__(self, "episodes", 0)  # a rule-based policy has nothing to train
        if self.algo in LEARNERS and self.episodes < 1:
            raise ValueError(f"{self.algo} needs at least 1 training episode, got {self.episodes}")
        if self.eval_episodes < 1:
            raise ValueError(f"eval_episodes = {self.eval_episodes} is invalid: allowed >= 1")
        if self.seed < 0 or self.seed >= EVAL_SEED_OFFSET:
            raise ValueError(f"seed = {self.seed} is invalid: allowed 0 <= seed < {EVAL_SEED_OFFSET}")

    @property
    def learned(self) -> bool:
        return self.algo in LEARNERS

    @property
    def eval_seed(self) -> int:
        return EVAL_SEED_OFFSET + self.seed

    @property
    def label(self) -> str:
        name = f"{self.algo}-v{self.target_speed:g}-bs{self.n_bs}-s{self.seed}"
        return f"{self.variant}-{name}" if self.variant else name

    def config(self) -> SkylaneConfig:
        """The resolved config of this cell: the base config with the grid's axes applied (validated)."""
        base = joint_learner_base(self.base) if self.algo == "ddqn" else self.base
        agent = dataclasses.replace(base.agent, algo=self.algo) if self.learned else base.agent
        try:
            return dataclasses.replace(
                base,
                seed=self.seed,
                uavs=dataclasses.replace(base.uavs, target_speed=float(self.target_speed)),
                bs=dataclasses.replace(base.bs, n_bs=int(self.n_bs)),
                agent=agent,
            )
        except ConfigError as err:
            raise ValueError(f"cell {self.label}: {err}") from None

    def identity(self) -> dict[str, Any]:
        """Everything the cell's result depends on, as plain JSON data (the input of :attr:`key`)."""
        return {
            "algo": self.algo,
            "config": self.config().identity_dict(),  # options at their defaults left out: old keys stay
            "episodes": self.episodes,
            "eval": {"episodes": self.eval_episodes, "seed": self.eval_seed, "greedy": True},
            "skylane": skylane.__version__,
            **({"variant": self.variant} if self.variant else {}),
        }

    @property
    def key(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:KEY_LENGTH]

    def columns(self) -> dict[str, Any]:
        """The cell's columns in the tidy tables (one row per cell x episode)."""
        columns = {
            "cell": self.key,
            "algo": self.algo,
            "target_speed": self.target_speed,
            "n_bs": self.n_bs,
            "seed": self.seed,
        }
        return {**columns, "variant": self.variant} if self.variant else columns


def _as_list(name: str, value: Any, kind: type) -> tuple[Any, ...]:
    values = value if isinstance(value, (list, tuple)) else [value]
    if not values:
        raise ValueError(f"grid axis '{name}' is empty")
    out = []
    for v in values:
        if kind is float and isinstance(v, (int, float)) and not isinstance(v, bool):
            out.append(float(v))
        elif (kind is int and isinstance(v, int) and not isinstance(v, bool)) or (
            kind is str and isinstance(v, str)
        ):
            out.append(v)
        else:
            raise ValueError(f"grid axis '{name}' has {v!r}: expected {kind.__name__} values")
    return tuple(out)


@dataclass(frozen=True)
class GridSpec:
    """A full-factorial grid; ``seeds`` is the list of seeds (an integer n in a TOML file means 0..n-1)."""

    algos: tuple[str, ...] = ("bddqn",)
    target_speeds: tuple[float, ...] = (10.0,)
    n_bs: tuple[int, ...] = (15,)
    seeds: tuple[int, ...] = (0,)
    episodes: int = 100
    eval_episodes: int = 20
    base: SkylaneConfig = field(default_factory=SkylaneConfig, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "algos", _as_list("algos", self.algos, str))
        object.__setattr__(self, "target_speeds", _as_list("target_speeds", self.target_speeds, float))
        object.__setattr__(self, "n_bs", _as_list("n_bs", self.n_bs, int))
        object.__setattr__(self, "seeds", _as_list("seeds", self.seeds, int))
        for name, lo in (("episodes", 1), ("eval_episodes", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < lo:
                raise ValueError(f"grid '{name}' = {value!r} is invalid: allowed an integer >= {lo}")
        for algo in self.algos:
            _check_algo(algo, "grid algorithm")

    def cells(self) -> list[Cell]:
        """Every combination, in a stable order (algorithm, speed, BSs, seed); duplicates removed."""
        combos = itertools.product(self.algos, self.target_speeds, self.n_bs, self.seeds)
        return unique_cells(
            Cell(a, v, n, s, self.episodes, self.eval_episodes, self.base) for a, v, n, s in combos
        )

    def replace(self, **changes: Any) -> GridSpec:
        """A copy with the given fields changed; ``None`` values are ignored (unset CLI flags)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


def unique_cells(cells: Iterable[Cell]) -> list[Cell]:
    """``cells`` without repeats (by key), first occurrence kept."""
    seen: dict[str, Cell] = {}
    for cell in cells:
        seen.setdefault(cell.key, cell)
    return list(seen.values())


_GRID_KEYS = {"algos", "target_speeds", "n_bs", "seeds", "episodes", "eval_episodes", "config"}


def load_grid(path: str | Path) -> GridSpec:
    """A grid from TOML: a ``[grid]`` table (the GridSpec fields; ``config`` = a base config file, relative to
    the grid file) and an optional ``[config]`` table, a partial skylane config applied on top of the base.

    Example::

        [grid]
        algos = ["bddqn", "sdb"]
        target_speeds = [10, 20]
        n_bs = [15]
        seeds = 3            # 0, 1, 2
        episodes = 200
        eval_episodes = 20

        [config.agent.dqn]
        lr = 1e-3
    """
    path = Path(path)
    data = read_toml(path)
    unknown = set(data) - {"grid", "config"}
    if unknown:
        raise ValueError(f"{path}: unknown table(s) {sorted(unknown)}: allowed [grid] and [config]")
    for table in ("grid", "config"):
        if not isinstance(data.get(table, {}), Mapping):
            raise ValueError(
                f"{path}: '{table}' must be a table ([{table}]), not {type(data[table]).__name__}"
            )
    grid = dict(data.get("grid", {}))
    bad = set(grid) - _GRID_KEYS
    if bad:
        raise ValueError(f"{path}: unknown [grid] key(s) {sorted(bad)}: allowed {sorted(_GRID_KEYS)}")
    base_dict: dict[str, Any] = {}
    if "config" in grid:
        if not isinstance(grid["config"], str):
            raise ValueError(f"{path}: [grid] config = {grid['config']!r} must be the path of a config file")
        base_path = (path.parent / grid.pop("config")).resolve()
        base_dict = read_toml(base_path)
    base_dict = merge_tables(base_dict, data.get("config", {}))
    if isinstance(grid.get("seeds"), int):
        grid["seeds"] = list(range(grid["seeds"]))
    return GridSpec(base=from_dict(SkylaneConfig, base_dict), **grid)


def merge_tables(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """Nested dict ``a`` updated by ``b`` (tables merged key by key)."""
    out = dict(a)
    for k, v in b.items():
        out[k] = merge_tables(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def seeds_from(value: int | Sequence[int] | None) -> tuple[int, ...] | None:
    """CLI helper: ``--seeds 5`` means 0..4; a sequence is taken as is."""
    if value is None:
        return None
    if isinstance(value, int):
        return tuple(range(value))
    return tuple(value)
