"""The ``skylane`` command line (typer). Heavy modules are imported inside each command, so ``--help`` is instant."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(no_args_is_help=True, add_completion=False, help="skylane: UAVs on an aerial highway.")
config_app = typer.Typer(no_args_is_help=True, help="Show or validate a skylane config (TOML).")
plot_app = typer.Typer(no_args_is_help=True, help="Figures of the models.")
study_app = typer.Typer(
    no_args_is_help=True, help="Studies beyond the paper (the design choices it leaves open)."
)
app.add_typer(config_app, name="config")
app.add_typer(plot_app, name="plot")
app.add_typer(study_app, name="study")


def _fail(message: str) -> None:
    typer.secho(message, fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


@config_app.command("show")
def config_show(
    file: Annotated[
        Path | None, typer.Argument(help="a TOML file; default: skylane's defaults (docs/MODEL.md)")
    ] = None,
):
    """Print the resolved config as TOML (defaults filled in)."""
    import tomli_w

    from skylane.config import ConfigError, SkylaneConfig, load_config

    try:
        cfg = load_config(file) if file else SkylaneConfig()
    except (ConfigError, OSError) as err:
        _fail(str(err))
    typer.echo(tomli_w.dumps(cfg.to_dict()))


@config_app.command("validate")
def config_validate(file: Annotated[Path, typer.Argument(help="the TOML file to check")]):
    """Exit 0 if FILE is a valid skylane config, else print the offending field, value and allowed range."""
    from skylane.config import ConfigError, load_config

    try:
        load_config(file)
    except (ConfigError, OSError) as err:
        _fail(f"{file}: {err}")
    typer.echo(f"{file}: valid")


@plot_app.command("radio")
def plot_radio(
    out: Annotated[Path, typer.Option(help="output folder")] = Path("figures"),
    seed: Annotated[int, typer.Option(help="seed of the SIR map's BS layout")] = 0,
):
    """Path loss, LoS probability, antenna pattern and an SIR map (3GPP TR 36.777 / TR 38.901)."""
    from skylane.radio.plots import write_radio_figures

    if out.exists() and not out.is_dir():
        _fail(f"--out {out} is a file: give a folder for the figures")
    try:
        paths = write_radio_figures(out, seed=seed)
    except OSError as err:
        _fail(f"cannot write the figures under {out}: {err}")
    for path in paths:
        typer.echo(str(path))


@app.command("bench")
def bench(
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


def _register_layer_commands() -> None:
    """The agents', renderer's and experiments' commands (their modules import the heavy libraries lazily)."""
    from skylane.agents.commands import evaluate_command, train_command
    from skylane.env.render import render_command
    from skylane.experiments.commands import reproduce_command, study_ablations_command, sweep_command

    app.command("train")(train_command)
    app.command("evaluate")(evaluate_command)
    app.command("render")(render_command)
    app.command("sweep")(sweep_command)
    app.command("reproduce")(reproduce_command)
    study_app.command("ablations")(study_ablations_command)


_register_layer_commands()


def main() -> None:
    app(prog_name="skylane")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
