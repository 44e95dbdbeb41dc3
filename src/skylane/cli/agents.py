"""The ``skylane train`` and ``skylane evaluate`` commands (typer; registered by skylane.cli).

Options left out keep the value of ``--config`` (or skylane's defaults, docs/MODEL.md); options given override it.
"""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from skylane.cli.common import (
    MAX_EPISODES,
    OverrideObservation,
    _fail,
    load_scenario,
    policy_of_checkpoint,
    scenario_for_policy,
)
from skylane.registry import LEARNERS, POLICIES, TRANSPORTS

__all__ = ["evaluate_command", "train_command"]


# choices from skylane.registry (import-light, so `skylane --help` stays fast)
Algo = Enum("Algo", [(name, name) for name in LEARNERS], type=str)
Baseline = Enum("Baseline", [(name, name) for name in POLICIES], type=str)
Transport = Enum("Transport", [(name, name) for name in TRANSPORTS], type=str)


class Device(str, Enum):
    auto = "auto"
    cpu = "cpu"
    cuda = "cuda"


def train_command(
    out: Annotated[Path, typer.Option(help="output folder (metrics.csv, config.toml, tb/, checkpoint.pt)")],
    algo: Annotated[Algo | None, typer.Option(help="learner (default: bddqn, or the config's)")] = None,
    episodes: Annotated[
        int, typer.Option(min=1, max=MAX_EPISODES, help="training episodes (in total, when resuming)")
    ] = 2000,
    seed: Annotated[int | None, typer.Option(min=0, help="master seed (default: 0, or the config's)")] = None,
    target_speed: Annotated[float | None, typer.Option(help="target speed v, m/s (default: 10)")] = None,
    n_bs: Annotated[int | None, typer.Option(help="number of base stations (default: 15)")] = None,
    config: Annotated[Path | None, typer.Option(help="a skylane TOML config")] = None,
    resume: Annotated[bool, typer.Option(help="continue the run in --out from its checkpoint")] = False,
    device: Annotated[Device | None, typer.Option(help="torch device (default: auto)")] = None,
    checkpoint_every: Annotated[int, typer.Option(min=1, help="episodes between checkpoints")] = 100,
    as_json: Annotated[
        bool, typer.Option("--json", help="print one JSON object at the end (no progress bar)")
    ] = False,
) -> None:
    """Train BDQN, BDDQN or DDQN on the aerial highway (the paper's Algorithm 1)."""
    from skylane.agents.checkpoint import CheckpointError
    from skylane.agents.training import DeviceError, train

    cfg = load_scenario(
        config,
        {
            "agent.algo": algo.value if algo else None,
            "seed": seed,
            "uavs.target_speed": target_speed,
            "bs.n_bs": n_bs,
            "agent.device": device.value if device else None,
        },
    )
    if resume and not (out / "checkpoint.pt").is_file():
        _fail(f"--resume: {out} holds no checkpoint.pt to resume (leave --resume out to start a run there)")
    try:
        result = train(
            cfg, episodes, out, resume=resume, progress=not as_json, checkpoint_every=checkpoint_every
        )
    except FileExistsError as err:  # an OSError, but the user's choice of --out: usage
        _fail(str(err))
    except (
        CheckpointError
    ) as err:  # (before ValueError: it is one) a damaged or foreign file, as evaluate says
        _fail(str(err))
    except (DeviceError, OSError) as err:  # the machine, not the command
        _fail(str(err), code=1)
    except ValueError as err:
        _fail(str(err))
    if as_json:
        fields = ("episodes", "global_step", "updates", "wall_s", "steps_per_s")
        paths = ("metrics_csv", "checkpoint", "config_path", "tensorboard_dir")
        typer.echo(
            json.dumps(
                {**{k: getattr(result, k) for k in fields}, **{k: str(getattr(result, k)) for k in paths}}
            )
        )
        return
    typer.echo(
        f"{result.episodes} episodes, {result.updates} updates in {result.wall_s:.1f} s "
        f"({result.steps_per_s:.0f} env steps/s): {result.metrics_csv}, {result.checkpoint}"
    )


def evaluate_command(
    checkpoint: Annotated[Path | None, typer.Option(help="a training checkpoint (its greedy policy)")] = None,
    policy: Annotated[Baseline | None, typer.Option(help="a rule-based baseline instead")] = None,
    transport: Annotated[
        Transport | None,
        typer.Option(
            help="the baseline's transport rule: autopilot (IDM + MOBIL at the target speed; the default), vmax "
            "(the autopilot at v_max, the learned agents' speed), idle, random"
        ),
    ] = None,
    episodes: Annotated[int, typer.Option(min=1, max=MAX_EPISODES, help="evaluation episodes")] = 100,
    seed: Annotated[int, typer.Option(min=0, help="evaluation seed (episodes never used in training)")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    config: Annotated[
        Path | None,
        typer.Option(help="scenario TOML (default: the checkpoint's config, or skylane's defaults)"),
    ] = None,
    target_speed: Annotated[float | None, typer.Option(help="override the target speed v, m/s")] = None,
    n_bs: Annotated[int | None, typer.Option(help="override the number of base stations")] = None,
    override_observation: OverrideObservation = False,
    csv: Annotated[
        Path | None,
        typer.Option(help="also write one row per evaluation episode (its metrics) to this CSV file"),
    ] = None,
) -> None:
    """Evaluate a checkpoint's greedy policy or a baseline and print docs/MODEL.md section 8's metrics, with the bounds of
    skylane.oracle on the same trajectories (comm_oracle, comm_optimality, min_ho_rate)."""
    if (checkpoint is None) == (policy is None):
        _fail("give exactly one of --checkpoint PATH or --policy NAME")
    if transport is not None and policy is None:
        _fail("--transport is a rule baseline's option: give it with --policy NAME")
    from skylane.agents.evaluation import evaluate

    overrides = {"uavs.target_speed": target_speed, "bs.n_bs": n_bs}
    if checkpoint is not None:
        agent = policy_of_checkpoint(checkpoint)
        if config is None:
            from skylane.config import ConfigError, with_overrides

            try:
                cfg = with_overrides(agent.config, {k: v for k, v in overrides.items() if v is not None})
            except ConfigError as err:
                _fail(str(err))
        else:
            cfg = scenario_for_policy(agent, config, load_scenario(config, overrides), override_observation)
        name = f"{agent.config.agent.algo} ({checkpoint})"
    else:
        from skylane.baselines import make_policy

        cfg = load_scenario(config, overrides)
        agent = make_policy(policy.value, cfg, seed=seed, transport=transport.value if transport else None)
        name = policy.value if transport is None else f"{policy.value}@{transport.value}"
    try:
        result = evaluate(cfg, agent, episodes, seed)
    except ValueError as err:
        _fail(str(err))
    if csv is not None:
        from skylane.experiments.store import rows_to_csv
        from skylane.files import atomic_write_text

        try:
            atomic_write_text(csv, rows_to_csv(result.rows))
        except OSError as err:
            _fail(f"--csv {csv}: {err}", code=1)
    if as_json:
        typer.echo(json.dumps(result.summary))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{name}: {episodes} evaluation episodes, seed {seed}")
    table.add_column("metric")
    table.add_column("mean", justify="right")
    for key, value in result.summary.items():
        table.add_row(key, f"{value:.4g}" if isinstance(value, float) else str(value))
    Console().print(table)
