"""The ``skylane`` command line (typer): every command of skylane, above the packages it drives.

Each command lives in the module of its subject (``config``, ``plot``, ``bench``, ``agents``: train and evaluate,
``render``, ``experiments``: sweep, reproduce and study ablations, ``diagnose``: the study's diagnostics, ``marl``: study marl,
``results``: list, restore, prune); they share :mod:`.common` (one way to fail, one way to load a scenario). Heavy modules are imported inside each command, so ``--help`` is instant.
"""

from __future__ import annotations

import typer

from skylane.cli.agents import evaluate_command, train_command
from skylane.cli.bench import bench_command
from skylane.cli.config import config_show, config_validate
from skylane.cli.diagnose import diagnose_app
from skylane.cli.experiments import reproduce_command, study_ablations_command, sweep_command
from skylane.cli.marl import study_marl_command
from skylane.cli.plot import plot_radio
from skylane.cli.render import render_command
from skylane.cli.results import results_list_command, results_prune_command, results_restore_command

__all__ = ["app", "main"]

app = typer.Typer(no_args_is_help=True, add_completion=False, help="skylane: UAVs on an aerial highway.")
config_app = typer.Typer(no_args_is_help=True, help="Show or validate a skylane config (TOML).")
plot_app = typer.Typer(no_args_is_help=True, help="Figures of the models.")
study_app = typer.Typer(
    no_args_is_help=True, help="Studies beyond the paper (the design choices it leaves open)."
)
app.add_typer(config_app, name="config")
app.add_typer(plot_app, name="plot")
results_app = typer.Typer(
    no_args_is_help=True,
    help="Committed studies: list them, restore their cells from git history, prune them.",
)
app.add_typer(study_app, name="study")
app.add_typer(results_app, name="results")
app.add_typer(diagnose_app, name="diagnose")

config_app.command("show")(config_show)
config_app.command("validate")(config_validate)
plot_app.command("radio")(plot_radio)
app.command("bench")(bench_command)
app.command("train")(train_command)
app.command("evaluate")(evaluate_command)
app.command("render")(render_command)
app.command("sweep")(sweep_command)
app.command("reproduce")(reproduce_command)
study_app.command("ablations")(study_ablations_command)
study_app.command("marl")(study_marl_command)
results_app.command("list")(results_list_command)
results_app.command("restore")(results_restore_command)
results_app.command("prune")(results_prune_command)


def main() -> None:
    app(prog_name="skylane")
