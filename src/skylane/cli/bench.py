"""The ``skylane bench`` command (the measurements are skylane.bench's)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

__all__ = ["bench_command"]


def bench_command(
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    quick: Annotated[bool, typer.Option(help="smaller batches (a smoke run, not a measurement)")] = False,
):
    """Measure the simulator and learner speed, single-threaded (radio, traffic, env, learner)."""
    from skylane.bench import run_all

    results = run_all(quick=quick, progress=not as_json)
    if as_json:
        typer.echo(json.dumps(results, indent=2))
    else:
        width = max(map(len, results))
        for key, value in results.items():
            typer.echo(
                f"{key:<{width}}  {value:,.1f}" if isinstance(value, float) else f"{key:<{width}}  {value}"
            )
