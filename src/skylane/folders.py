"""The names that become paths, and the output folders skylane may write into.

*Names* (of study variants, and through them of cells and of ``reproduce --variant``'s default folder) go into
file names, CSV columns and REPORT.md tables, so one charset holds for all of them (:func:`check_name`), and every
path built from one is checked to stay inside its folder (:func:`inside`).

*Output folders*: a folder is skylane's only if skylane made it. :func:`claim` writes a marker file (``.skylane``)
into a folder it creates, into an empty one, or into one that earlier skylane versions wrote (recognised by its
files, ``recognise``); any other folder with something in it is refused, so a user's own ``config.toml``,
``REPORT.md`` or figures are never overwritten. :func:`check_owned` does the same without writing (a read-only
report).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

from skylane.registry import LEARNERS, POLICIES, TRANSPORTS

__all__ = [
    "MARKER",
    "NAME_MAX",
    "BadName",
    "FolderNotOwned",
    "check_name",
    "check_owned",
    "claim",
    "inside",
    "is_results_folder",
    "is_training_folder",
    "mark",
]

NAME_MAX = 64
_NAME = re.compile(rf"[A-Za-z0-9_][A-Za-z0-9_.@-]{{0,{NAME_MAX - 1}}}")
# what a CSV reader (skylane.experiments.store's, pandas') reads back as something other than the name
_NOT_STRINGS = {"true", "false", "nan", "na", "n/a", "null", "none", "inf", "infinity"}
MARKER = ".skylane"
# skylane's own leftovers, which do not make a folder someone else's: the sweep lock, an atomic write's temporary
_TRANSIENT = re.compile(r"\.lock|\..+\.tmp")


class BadName(ValueError):
    """A name that cannot become a path, a CSV value and a REPORT.md cell unchanged."""


class FolderNotOwned(ValueError):
    """An output folder with files in it that skylane did not make."""


def _reserved() -> set[str]:
    """The policies' names (a variant's rows and a rule's share the ``algo`` column of the study's tables)."""
    rules = {f"{p}@{t}" for p in POLICIES for t in TRANSPORTS}
    return {*LEARNERS, *POLICIES, *rules}


def _reads_as_other_type(name: str) -> bool:
    if name.lower() in _NOT_STRINGS:
        return True
    try:
        float(name)  # also "1", "1e5", "1_000", "-3"
    except ValueError:
        return False
    return True


def check_name(name: object, what: str = "name") -> str:
    """``name`` if it is a valid name of a variant, cell or study: 1 to 64 characters of ``A-Z a-z 0-9 _ . @ -``,
    not starting with ``.``, ``-`` or ``@``, no policy's name (``sdb``, ``a3@vmax``, ``bddqn``), nothing a CSV
    reads back as a number, a boolean or a missing value; else BadName with a one-line message."""
    if not isinstance(name, str):
        raise BadName(f"{what} {name!r} is not a string")
    shown = name if len(name) <= 80 else name[:80] + "..."
    if not _NAME.fullmatch(name):
        raise BadName(
            f"{what} {shown!r} is invalid: allowed 1 to {NAME_MAX} characters of A-Z a-z 0-9 _ . @ -, "
            "starting with a letter, a digit or _"
        )
    if name in _reserved():
        raise BadName(f"{what} {name!r} is a policy's name (skylane.registry): choose another")
    if _reads_as_other_type(name):
        raise BadName(f"{what} {name!r} reads back from a CSV table as a number or a boolean: choose another")
    return name


def inside(root: str | Path, path: str | Path) -> Path:
    """``path`` if it lies under ``root`` once both are resolved (links followed), else BadName."""
    resolved, top = Path(path).resolve(), Path(root).resolve()
    if resolved != top and top not in resolved.parents:
        raise BadName(
            f"{path} lies outside {root} (a name, or a link put there, leads out of it): skylane writes only inside "
            "its output folder"
        )
    return Path(path)


def is_results_folder(folder: Path) -> bool:
    """A results folder of a sweep, ``reproduce`` or a study written before the marker: ``cells/`` with a cell
    (``cell.json``, ``result.json`` or ``failed.json``) in it, or beside the run's record."""
    cells = folder / "cells"
    if not cells.is_dir():
        return False
    if any((folder / name).is_file() for name in ("invocations.json", "reproduce.json", "study.json")):
        return True
    return any(
        (cell / name).is_file()
        for cell in cells.iterdir()
        for name in ("cell.json", "result.json", "failed.json")
    )


def is_training_folder(folder: Path) -> bool:
    """A ``skylane train`` run written before the marker: its checkpoint or its metrics."""
    return (folder / "checkpoint.pt").is_file() or (folder / "metrics.csv").is_file()


def _foreign(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name != MARKER and not _TRANSIENT.fullmatch(p.name))


def check_owned(folder: str | Path, recognise: Callable[[Path], bool], option: str = "--out") -> bool:
    """Whether skylane may write into ``folder`` (it need not exist): absent, empty, marked, or ``recognise``-d;
    False where it is to be created or adopted (:func:`claim` then writes the marker). A folder with other files
    raises FolderNotOwned naming it and what it holds."""
    folder = Path(folder)
    if not folder.exists():
        return False
    if not folder.is_dir():
        raise FolderNotOwned(f"{option} {folder} is a file: give a folder")
    if (folder / MARKER).is_file():
        return True
    entries = _foreign(folder)
    if not entries or recognise(folder):
        return False
    listed = ", ".join(entries[:8]) + (f" and {len(entries) - 8} more" if len(entries) > 8 else "")
    raise FolderNotOwned(
        f"{option} {folder} is not empty and skylane did not make it (it holds {listed}): choose a new or empty "
        f"folder (if skylane did write it, create {folder / MARKER} to say so)"
    )


def claim(folder: str | Path, recognise: Callable[[Path], bool], kind: str, option: str = "--out") -> Path:
    """Make ``folder`` skylane's (created if absent; the marker written into a new, empty or recognised one), or
    raise FolderNotOwned (:func:`check_owned`); returns the folder."""
    folder = Path(folder)
    if not check_owned(folder, recognise, option):
        mark(folder, kind)
    return folder


def mark(folder: str | Path, kind: str) -> Path:
    """Write the marker into ``folder`` (created if absent): a folder skylane makes inside one of its own (a
    sweep cell's learner files), where no foreign file can be."""
    from skylane.files import atomic_write_text

    folder = Path(folder)
    if not (folder / MARKER).is_file():
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(folder / MARKER, json.dumps({"skylane": kind}) + "\n")
    return folder
