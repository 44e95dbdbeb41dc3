"""The results folder of a sweep: one folder per cell, written so that a crash never leaves a half result.

Layout of ``DIR``::

    DIR/cells/<label>-<key>/cell.json     the cell: its identity (resolved config, budget, version) and label
    DIR/cells/<label>-<key>/train.csv.gz  one row per training episode (docs/MODEL.md section 8 metrics), gzipped
    DIR/cells/<label>-<key>/eval.csv.gz   one row per evaluation episode (older cells: plain .csv, read alike)
    DIR/cells/<label>-<key>/policy.safetensors  a learned cell's greedy policy (skylane.agents.save_policy; a
                                          cache: older and restored cells may hold policy.pt or none)
    DIR/cells/<label>-<key>/result.json   written last: the cell is done (status, wall time, summary)
    DIR/cells/<label>-<key>/failed.json   instead of result.json: the error and its traceback
    DIR/cells/<label>-<key>/work/         the learner's own files (checkpoints, its metrics CSV)
    DIR/train_episodes.csv                tidy: one row per (cell, training episode), all cells (derived: the
    DIR/eval_episodes.csv                 cells' tables concatenated; rebuilt by every sweep and --report-only)

Every file is written to a temporary name in the same folder and moved into place with ``os.replace`` (atomic
on POSIX), and ``result.json`` comes after the CSVs, so "result.json exists" means "the cell is complete".
"""

from __future__ import annotations

import csv
import gzip
import hashlib
import io
import math
import os
import socket
import subprocess
import zlib
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import skylane
from skylane.experiments.grid import Cell
from skylane.files import DamagedFile, atomic_write, atomic_write_text, read_json, write_json
from skylane.folders import check_owned, claim, inside, is_results_folder

__all__ = [
    "LEGACY_POLICY_FILE",
    "POLICY_FILE",
    "WEIGHT_FILES",
    "CellOutcome",
    "FolderLocked",
    "ResultStore",
    "code_commit",
    "read_rows",
    "rows_to_csv",
]

TABLES = {"train": "train_episodes", "eval": "eval_episodes"}
# a learned cell's greedy policy: safetensors, or the torch file that cells before it kept (read alike)
POLICY_FILE = "policy.safetensors"
LEGACY_POLICY_FILE = "policy.pt"
WEIGHT_FILES = frozenset({POLICY_FILE, LEGACY_POLICY_FILE})
LOCK_FILE = ".lock"
_HELD: dict[Path, list] = {}  # folders this process holds the lock of: [open file, depth]
_CHECKED: dict[Path, tuple[tuple, str | None]] = {}  # cell folder -> (its files' stat, ResultStore.damage)


class FolderLocked(RuntimeError):
    """Another live process is writing the results folder (a second sweep would run every cell twice)."""


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _git(*args: str) -> str:
    try:
        out = subprocess.run(
            ["git", *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
            cwd=Path(skylane.__file__).resolve().parent,
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip()


def code_commit(out_dir: str | Path | None = None) -> str:
    """skylane's git commit ("unknown" outside a checkout), "(with uncommitted changes)" added where tracked files
    outside ``out_dir`` differ from it: a run whose results are committed (docs/results) changes its own tracked
    files, which says nothing about the code that made them."""
    commit = _git("rev-parse", "HEAD")
    if not commit:
        return "unknown"
    where = []
    root = _git("rev-parse", "--show-toplevel")
    if out_dir is not None and root and Path(out_dir).resolve().is_relative_to(Path(root).resolve()):
        where = ["--", ":/", f":(exclude){Path(out_dir).resolve()}"]
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no", *where))
    return commit + (" (with uncommitted changes)" if dirty else "")


@dataclass
class CellOutcome:
    """What a worker sends back for one cell. ``error`` holds the traceback of a failed cell."""

    key: str
    ok: bool
    wall_s: float
    train_rows: list[dict[str, Any]] = field(default_factory=list)
    eval_rows: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    host: str = ""
    files: dict[str, bytes] = field(default_factory=dict)  # name -> content, written beside result.json


def _columns(rows: Iterable[dict[str, Any]]) -> list[str]:
    cols: dict[str, None] = {}
    for row in rows:
        cols.update(dict.fromkeys(row))
    return list(cols)


def rows_to_csv(rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """CSV text of ``rows`` (columns: the union in order of first appearance; a missing value is empty)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns or _columns(rows)), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _parse(value: str) -> Any:
    if value == "":
        return math.nan
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            pass
    return {"True": True, "False": False}.get(value, value)


def _column(path: Path, name: str) -> list[str]:
    """One column of a CSV file (gzipped if its name ends in .gz) as text; a file that does not read raises
    DamagedFile (see :func:`read_rows`)."""
    opener = gzip.open if str(path).endswith(".gz") else open
    try:
        with opener(path, "rt", newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, [])
            i = header.index(name) if name in header else None
            return [row[i] if i is not None and i < len(row) else "" for row in reader]
    except (EOFError, gzip.BadGzipFile, zlib.error, UnicodeDecodeError, csv.Error) as err:
        raise DamagedFile(f"{path} is damaged ({type(err).__name__}: {err or 'truncated'})") from None


def read_rows(path: Path) -> list[dict[str, Any]]:
    """Rows of a CSV file (gzipped if its name ends in .gz), numbers parsed (empty cells are NaN); a file that does
    not read (a truncated .gz, bytes that are not text) raises DamagedFile naming it."""
    opener = gzip.open if str(path).endswith(".gz") else open
    try:
        with opener(path, "rt", newline="") as fh:
            return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(fh)]
    except (EOFError, gzip.BadGzipFile, zlib.error, UnicodeDecodeError, csv.Error) as err:
        raise DamagedFile(f"{path} is damaged ({type(err).__name__}: {err or 'truncated'})") from None


def _without(row: dict[str, Any], keys: Iterable[str]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if k not in keys}


class ResultStore:
    """The results folder ``root`` (see the module docstring)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._commit: str | None = None

    @contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the folder's lock (``DIR/.lock``, an advisory ``flock``, released by the OS when the process dies,
        however it dies) for the duration; re-entrant within a process. A folder locked by another process raises
        FolderLocked at once, naming the holder (pid, host, since when)."""
        key = self.root.resolve()
        if key not in _HELD:
            self.claim()
        if key in _HELD:
            _HELD[key][1] += 1
            try:
                yield
            finally:
                _HELD[key][1] -= 1
            return
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows: no advisory locks, no protection
            yield
            return
        self.root.mkdir(parents=True, exist_ok=True)
        fh = open(self.root / LOCK_FILE, "a+")  # noqa: SIM115 - held open for the lock's lifetime
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            raise FolderLocked(
                f"{self.root} is in use by {holder}: wait for it to finish (or stop it) before running another "
                "sweep on this folder"
            ) from None
        fh.seek(0)
        fh.truncate()
        started = datetime.now(timezone.utc).isoformat(timespec="seconds")
        fh.write(f"pid {os.getpid()} on host {socket.gethostname()} (since {started})\n")
        fh.flush()
        _HELD[key] = [fh, 1]
        try:
            yield
        finally:
            del _HELD[key]
            fh.close()  # closing the descriptor releases the flock

    @contextmanager
    def writing(self, report_only: bool = False) -> Iterator[None]:
        """The folder's lock while cells run (:meth:`locked`); a report on the cells finished so far takes none,
        so that it can look at a run in progress (every file is written atomically), and only checks that the
        folder is skylane's (:meth:`check`)."""
        if not report_only:
            with self.locked():
                yield
            return
        self.check()
        yield

    def claim(self) -> None:
        """Make the folder skylane's results folder, or raise FolderNotOwned (skylane.folders.claim)."""
        claim(self.root, is_results_folder, "results")

    def check(self) -> None:
        """Raise FolderNotOwned unless skylane may write the folder's report (skylane.folders.check_owned)."""
        check_owned(self.root, is_results_folder)

    def cell_dir(self, cell: Cell) -> Path:
        return inside(self.root / "cells", self.root / "cells" / f"{cell.label}-{cell.key}")

    def work_dir(self, cell: Cell) -> Path:
        return self.cell_dir(cell) / "work"

    def is_done(self, cell: Cell) -> bool:
        """The cell's result.json exists and its files are those it records (:meth:`damage`)."""
        return (self.cell_dir(cell) / "result.json").is_file() and self.damage(cell) is None

    def damage(self, cell: Cell) -> str | None:
        """Why a cell with a result.json does not read as done (None where it does): result.json not the JSON
        skylane wrote, a file it lists missing (but for its weights, :data:`WEIGHT_FILES`: a cache that git does not
        keep) or not matching its sha256; a cell written before the checksums,
        a table missing, not reading or holding another cell's rows. Checked once per state of the folder."""
        folder = self.cell_dir(cell)
        stamp = tuple(
            (p.name, st.st_mtime_ns, st.st_size)
            for p in sorted(folder.iterdir())
            if p.is_file() and not p.name.startswith(".")
            for st in (p.stat(),)
        )
        seen = _CHECKED.get(folder)
        if seen is not None and seen[0] == stamp:
            return seen[1]
        reason = self._damage(cell, folder)
        _CHECKED[folder] = (stamp, reason)
        return reason

    def _damage(self, cell: Cell, folder: Path) -> str | None:
        try:
            result = read_json(folder / "result.json")
        except (DamagedFile, OSError):
            return "result.json does not read as JSON"
        if not isinstance(result, dict) or result.get("key") != cell.key:
            return "result.json is not this cell's"
        files = result.get("files")
        if isinstance(files, dict):
            for name, digest in files.items():
                path = folder / name
                if name in WEIGHT_FILES and not path.exists():
                    continue  # weights are a cache (skylane.experiments.archive): absent is not damaged
                if "/" in name or not path.is_file():
                    return f"{name} is missing"
                if _sha256(path) != digest:
                    return f"{name} does not match its sha256 in result.json"
            return None
        for kind in TABLES:  # a cell written before the checksums: its tables read and are its own
            path = next(
                (folder / n for n in (f"{kind}.csv.gz", f"{kind}.csv") if (folder / n).is_file()), None
            )
            if path is None:
                return f"{kind}.csv.gz is missing"
            try:
                keys = set(_column(path, "cell"))
            except (DamagedFile, OSError) as err:
                return str(err).replace(str(folder) + "/", "")
            if keys - {cell.key}:
                return f"{path.name} holds another cell's rows"
        return None

    def damaged(self, cells: Iterable[Cell]) -> list[tuple[Cell, str]]:
        """The cells with a result.json that do not read as done, each with why (:meth:`damage`)."""
        found = []
        for cell in cells:
            if (self.cell_dir(cell) / "result.json").is_file():
                reason = self.damage(cell)
                if reason is not None:
                    found.append((cell, reason))
        return found

    def is_failed(self, cell: Cell) -> bool:
        return not self.is_done(cell) and (self.cell_dir(cell) / "failed.json").is_file()

    def pending(self, cells: Iterable[Cell], retry_failed: bool = False) -> list[Cell]:
        """The cells still to run: neither done nor (unless ``retry_failed``) recorded as failed."""
        return [c for c in cells if not self.is_done(c) and (retry_failed or not self.is_failed(c))]

    def write_spec(self, cell: Cell) -> None:
        write_json(
            self.cell_dir(cell) / "cell.json", {"key": cell.key, "label": cell.label, **cell.identity()}
        )

    def write_outcome(self, cell: Cell, outcome: CellOutcome) -> None:
        """Record a finished cell: its tables then result.json, or failed.json with the traceback."""
        folder = self.cell_dir(cell)
        meta = {"key": cell.key, "label": cell.label, "wall_s": outcome.wall_s, "host": outcome.host}
        if not outcome.ok:
            write_json(folder / "failed.json", {**meta, "status": "failed", "error": outcome.error})
            return
        files = {}
        for kind, rows in (("train", outcome.train_rows), ("eval", outcome.eval_rows)):
            files.update(self._write_rows(cell, kind, rows))
        for name, content in outcome.files.items():
            atomic_write(folder / name, lambda tmp, content=content: Path(tmp).write_bytes(content))
            files[name] = hashlib.sha256(content).hexdigest()
        # the sha256 of each file, checked when the cell is read (damage); the commit of the code that ran it
        result = {**meta, "status": "ok", "summary": outcome.summary, "files": files, "commit": self.commit}
        write_json(folder / "result.json", result)
        (folder / "failed.json").unlink(missing_ok=True)  # a successful retry clears the old failure

    @property
    def commit(self) -> str:
        """The code's commit (:func:`code_commit`), asked of git once per store."""
        if self._commit is None:
            self._commit = code_commit(self.root)
        return self._commit

    def _write_rows(self, cell: Cell, kind: str, rows: Sequence[dict[str, Any]]) -> dict[str, str]:
        """Write a cell's table; returns its file's name -> sha256."""
        # the cell's own columns win over a row's key of the same name (an evaluation row's "seed" is the evaluation
        # seed, which the cell's key already determines)
        columns = cell.columns()
        tidy = [{**columns, "episode": i, **_without(row, columns)} for i, row in enumerate(rows)]
        text = rows_to_csv(tidy, _columns([columns, {"episode": 0}, *tidy]))
        # gzip with no name and no time in its header: the same rows give the same bytes, so a committed cell
        # only changes in git when its numbers do
        data = gzip.compress(text.encode(), compresslevel=9, mtime=0)
        folder = self.cell_dir(cell)
        atomic_write(folder / f"{kind}.csv.gz", lambda tmp: Path(tmp).write_bytes(data))
        (folder / f"{kind}.csv").unlink(missing_ok=True)  # a cell written before the tables were compressed
        return {f"{kind}.csv.gz": hashlib.sha256(data).hexdigest()}

    def rewrite_evaluation(
        self, cell: Cell, rows: Sequence[dict[str, Any]], summary: dict[str, Any], note: dict
    ) -> None:
        """Replace a finished cell's evaluation (eval.csv, then result.json's summary) with a re-evaluation's rows,
        keeping its training and its record; ``note`` (when, where, how close) goes under ``reevaluated``."""
        folder = self.cell_dir(cell)
        result = self.read_result(cell)
        written = self._write_rows(cell, "eval", rows)
        if isinstance(result.get("files"), dict):
            result["files"] = {**result["files"], **written}
        kept = {k: v for k, v in result["summary"].items() if k not in summary}  # e.g. train_wall_s
        write_json(folder / "result.json", {**result, "summary": {**kept, **summary}, "reevaluated": note})

    def read_result(self, cell: Cell) -> dict[str, Any]:
        return read_json(self.cell_dir(cell) / "result.json")

    def read_failure(self, cell: Cell) -> dict[str, Any]:
        return read_json(self.cell_dir(cell) / "failed.json")

    def cell_rows(self, cell: Cell, kind: str) -> list[dict[str, Any]]:
        """A cell's training or evaluation rows (``kind`` "train" or "eval"); [] if it has none."""
        for name in (
            f"{kind}.csv.gz",
            f"{kind}.csv",
        ):  # cells written before the tables were compressed: .csv
            path = self.cell_dir(cell) / name
            if path.is_file():
                return read_rows(path)
        return []

    def consolidate(self, cells: Iterable[Cell], fmt: str = "csv") -> dict[str, Path]:
        """Write the tidy tables over the finished ``cells`` (``fmt`` "csv" or "parquet"); returns their
        paths."""
        if fmt not in ("csv", "parquet"):
            raise ValueError(f"table format {fmt!r} is unknown: allowed csv, parquet")
        done = [c for c in cells if self.is_done(c)]
        paths = {}
        for kind, name in TABLES.items():
            rows = [row for c in done for row in self.cell_rows(c, kind)]
            if fmt == "csv":
                paths[kind] = atomic_write_text(self.root / f"{name}.csv", rows_to_csv(rows))
            else:
                paths[kind] = _write_parquet(self.root / f"{name}.parquet", rows)
        return paths

    def table(self, kind: str) -> list[dict[str, Any]]:
        """A tidy table written by :meth:`consolidate` (CSV)."""
        return read_rows(self.root / f"{TABLES[kind]}.csv")


def _write_parquet(path: Path, rows: list[dict[str, Any]]) -> Path:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise RuntimeError(
            "Parquet tables need pyarrow (pip install pyarrow); use the csv format instead"
        ) from None
    return atomic_write(path, lambda tmp: pq.write_table(pa.Table.from_pylist(rows), tmp))
