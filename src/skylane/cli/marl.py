"""The ``skylane study marl`` command (typer; registered by skylane.cli): BenchMARL's IPPO and MAPPO on skylane beside
the committed study's learners and rules (skylane.integrations.marl_study; the ``[marl]`` extra)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from skylane.cli.common import MAX_EPISODES, _fail, load_scenario

__all__ = ["study_marl_command"]

MAX_FRAMES = 10**9  # more frames than a flag takes is a typo (the paper's budget is 80 000)


def _ints(text: str, name: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        _fail(f"--{name} {text!r} is invalid: allowed comma-separated integers, e.g. 5,15,25")
    if not values or any(v < 1 or v > 1000 for v in values):
        _fail(f"--{name} {text!r} is invalid: allowed integers in [1, 1000]")
    return values


def study_marl_command(
    out: Annotated[Path, typer.Option(help="output folder (REPORT.md, summary.json, one folder per cell)")],
    algos: Annotated[str, typer.Option(help="BenchMARL algorithms, comma-separated")] = "ippo,mappo",
    n_bs: Annotated[str, typer.Option(help="BS counts, comma-separated")] = "5,15,25",
    seeds: Annotated[int, typer.Option(min=1, max=1000, help="training seeds per (algorithm, BS count)")] = 3,
    frames: Annotated[
        int | None,
        typer.Option(
            min=1,
            max=MAX_FRAMES,
            help="training frames per cell (one frame: one slot of all UAVs; default: the paper's budget, "
            "BDDQN's 2000 episodes x 40 slots = 80000)",
        ),
    ] = None,
    eval_episodes: Annotated[
        int, typer.Option(min=1, max=MAX_EPISODES, help="evaluation episodes per cell")
    ] = 64,
    workers: Annotated[int, typer.Option(min=1, max=256, help="cells trained at once (processes)")] = 1,
    n_envs: Annotated[int, typer.Option(min=1, max=1000, help="env copies per BenchMARL collector")] = 10,
    frames_per_batch: Annotated[
        int, typer.Option(min=1, max=MAX_FRAMES, help="frames per BenchMARL collection")
    ] = 6000,
    config: Annotated[
        Path | None, typer.Option(help="a skylane TOML config (the scenario's other fields)")
    ] = None,
    baseline: Annotated[
        str,
        typer.Option(
            help="committed study whose BDDQN, DDQN, A3@vmax and oracle rows are compared ('' for none)"
        ),
    ] = "docs/results/full",
    report_only: Annotated[bool, typer.Option(help="only write the report from the cells in --out")] = False,
) -> None:
    """Train BenchMARL's IPPO and MAPPO on skylane (5 / 15 / 25 BSs, 3 seeds, the paper's budget in frames), evaluate
    each with skylane's evaluation (comm optimality against skylane.oracle, HO rate, transport, collisions) and write
    REPORT.md beside BDDQN, DDQN, A3@vmax and the oracle of a committed study."""
    try:
        from skylane.integrations import marl_study
    except ImportError as err:
        _fail(f"skylane study marl needs the [marl] extra: pip install 'skylane[marl]' ({err})", code=1)
    base = load_scenario(config, {})
    try:
        report = marl_study.run_study(
            out,
            algos=[a.strip() for a in algos.split(",") if a.strip()],
            n_bs=_ints(n_bs, "n-bs"),
            seeds=seeds,
            frames=frames if frames is not None else marl_study.PAPER_FRAMES,
            eval_episodes=eval_episodes,
            workers=workers,
            base=base,
            baseline=baseline or None,
            report_only=report_only,
            command=shlex.join(["skylane", *sys.argv[1:]]),
            n_envs=n_envs,
            frames_per_batch=frames_per_batch,
        )
    except ValueError as err:
        _fail(str(err))
    typer.echo(f"report: {report}")
