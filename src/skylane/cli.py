"""The ``skylane`` command line."""

import typer

app = typer.Typer(no_args_is_help=True, add_completion=False, help="skylane: UAVs on an aerial highway.")


def main() -> None:
    app()
