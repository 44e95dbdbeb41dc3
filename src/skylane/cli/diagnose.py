"""The ``skylane diagnose NAME`` commands: the study's diagnostics (skylane.paper.diagnostics), each with its own
flags (argparse: ``skylane diagnose NAME --help`` prints them), passed through as given."""

from __future__ import annotations

import importlib

import typer

__all__ = ["DIAGNOSTICS", "diagnose_app"]

# command name -> (module of skylane.paper.diagnostics, what it measures)
DIAGNOSTICS = {
    "handovers": (
        "handovers",
        "why a learned agent hands over so often: voluntary or forced, SIR gain, Q margin",
    ),
    "comm-q": (
        "comm_q",
        "how precise a myopic comm branch is: its Q-values against the rewards they estimate",
    ),
    "foresight": (
        "foresight",
        "how much foresight a share of the comm optimum takes: the receding-horizon planner",
    ),
    "rule-ceiling": (
        "rule_ceiling",
        "event A3 tuned over offset, time-to-trigger and L3 filter, against the oracle",
    ),
}

diagnose_app = typer.Typer(
    no_args_is_help=True, help="The study's diagnostics (docs/STUDY.md cites their outputs)."
)


def _command(module: str, doc: str):
    def command(ctx: typer.Context) -> None:
        # imported here: torch and the simulator load only when a diagnostic runs
        importlib.import_module(f"skylane.paper.diagnostics.{module}").main(list(ctx.args))

    command.__doc__ = f"{doc[0].upper()}{doc[1:]} (--help: its flags)."
    return command


for _name, (_module, _doc) in DIAGNOSTICS.items():
    diagnose_app.command(
        _name,
        context_settings={"allow_extra_args": True, "ignore_unknown_options": True, "help_option_names": []},
        add_help_option=False,
    )(_command(_module, _doc))
