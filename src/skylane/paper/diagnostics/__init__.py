"""The study's diagnostics, each a ``skylane diagnose NAME`` command (docs/STUDY.md cites their outputs):

- :mod:`.handovers`: why a learned agent hands over so often (voluntary or forced, SIR gain, Q margin);
- :mod:`.comm_q`: how precise a myopic comm branch is (its Q-values against the rewards they estimate);
- :mod:`.foresight`: how much foresight a given share of the comm optimum takes (the receding-horizon planner);
- :mod:`.rule_ceiling`: how close event A3, tuned over offset, time-to-trigger and L3 filter, gets to the oracle.

Each module has a ``main(argv)`` that parses the command's flags (argparse: bad input exits 2 with the reason) and
prints a Markdown table; its measuring functions are importable on their own.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from skylane.config import ConfigError, SkylaneConfig, load_config
from skylane.files import atomic_write_text

__all__ = ["load_agent", "load_scenario", "parser", "write_rows"]


def parser(name: str, doc: str | None) -> argparse.ArgumentParser:
    """The command's parser: ``skylane diagnose NAME``, its description the module docstring's first line. No
    abbreviations, so that a former flag (rule_ceiling's --ttt, in slots) never passes as a new one (--ttt-s)."""
    return argparse.ArgumentParser(
        prog=f"skylane diagnose {name}", description=(doc or "").splitlines()[0], allow_abbrev=False
    )


def load_scenario(parser: argparse.ArgumentParser, path: str | None) -> SkylaneConfig:
    """The scenario of ``--config FILE`` (default: the paper's); a bad file exits 2 naming the field, the value and
    the allowed range."""
    try:
        return load_config(path) if path else SkylaneConfig()
    except (ConfigError, OSError) as err:
        parser.error(str(err))


def load_agent(parser: argparse.ArgumentParser, path: str) -> Any:
    """The greedy policy of a policy file or checkpoint (skylane.agents.load_policy); one that does not load exits 2
    with the reason."""
    from skylane.agents import CheckpointError, load_policy

    try:
        return load_policy(path)
    except (CheckpointError, OSError) as err:
        parser.error(f"{path}: {err}")


def write_rows(path: str | Path, rows: Sequence[dict[str, Any]]) -> Path:
    """``--json OUT``: the rows, written atomically (the form of the committed foresight.json and rules.json)."""
    return atomic_write_text(path, json.dumps(list(rows), indent=1))
