"""Where a results folder came from: the command, skylane's version and commit, the machine (a resumed run's
invocations may run on several), and which commits and how much compute its finished cells took; the reproduction
(reproduce.json, REPORT.md) and the study (study.json, REPORT.md) record the same."""

from __future__ import annotations

import os
import platform
from collections.abc import Sequence
from pathlib import Path

import skylane
from skylane.experiments.grid import Cell
from skylane.experiments.store import ResultStore, code_commit

__all__ = ["cell_commits", "compute_seconds", "machine", "provenance"]


def provenance(command: str, out_dir: str | Path | None = None) -> dict[str, object]:
    """Where a result came from: the command, skylane's version and git commit, the machine.

    The commit counts as dirty for changes to tracked files outside ``out_dir`` only: a run whose results are
    committed (docs/results) changes its own tracked files, which says nothing about the code that made them.
    """
    return {
        "command": command,
        "skylane": skylane.__version__,
        "commit": code_commit(out_dir),
        "python": platform.python_version(),
        "machine": machine(),
    }


def machine() -> str:
    """The CPU's name (Linux: /proc/cpuinfo), architecture, core count and OS: a resumed run's invocations may
    run on different machines, whose speeds differ, and the log and the report say which ran what."""
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return ", ".join(x for x in (cpu, platform.machine(), f"{os.cpu_count()} cores", platform.system()) if x)


def cell_commits(out_dir: Path, cells: Sequence[Cell]) -> dict[str, int]:
    """The finished cells per commit of the code that ran them ("" where result.json records none)."""
    store = ResultStore(out_dir)
    counts: dict[str, int] = {}
    for cell in cells:
        if store.is_done(cell):
            commit = str(store.read_result(cell).get("commit") or "")
            counts[commit] = counts.get(commit, 0) + 1
    return counts


def compute_seconds(out_dir: Path, cells: Sequence[Cell]) -> float:
    """Sum of the cells' own wall times (over the runs that produced them, resumed sweeps included)."""
    store = ResultStore(out_dir)
    return sum(float(store.read_result(c).get("wall_s") or 0.0) for c in cells if store.is_done(c))
