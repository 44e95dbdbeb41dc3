"""What every ``skylane`` command shares: one way to fail, one way to load a scenario config.

Import-light (typer only; skylane.config is imported when a config is loaded), so that ``skylane --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NoReturn

import typer

__all__ = ["_fail", "load_scenario"]


def _fail(message: str, code: int = 2) -> NoReturn:
    """Print ``message`` and exit: 2 for a usage error (a bad option or config), 1 for a runtime one."""
    typer.secho(message, fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


def load_scenario(config_file: Path | None, overrides: dict[str, Any]) -> Any:
    """The config of ``config_file`` (or skylane's defaults) with the options the user gave (dotted paths; a None
    value is an option left out); a bad file or value fails with the ConfigError's message (exit code 2)."""
    from skylane.config import ConfigError, SkylaneConfig, load_config, with_overrides

    try:
        base = load_config(config_file) if config_file else SkylaneConfig()
        return with_overrides(base, {k: v for k, v in overrides.items() if v is not None})
    except (ConfigError, OSError) as err:
        _fail(str(err))
