"""Results that stay restorable without weighing the clone: a study's cells in git history, a manifest in the tree.

A study folder (``skylane reproduce`` or ``skylane study`` output, e.g. ``docs/results/ablations/full_fc30``) keeps
what a reader needs in the working tree: ``REPORT.md``, ``summary.json``, ``figures/`` and its small provenance
files (``study.json``, ``reproduce.json``, ``invocations.json``). Its cells (``cells/``: tables, records, weights)
and its tidy tables are :data:`PRUNED` by :func:`prune`, which first writes ``manifest.json``: the commit that holds
them and the sha256 of each file. :func:`restore` takes them out of that commit again (the blobs themselves, through
``git cat-file``: no checkout, no filters), checks every sha256 and writes them back, so that ``--report-only`` on
the restored folder re-makes its REPORT.md and a resume goes on where it stopped. Git history is never rewritten:
what was committed stays in it, and the manifest says where.

Weights are a cache: training is deterministic, so a learned cell without its ``policy.safetensors`` is trained to
the same bits again by the study's own command once its ``result.json`` is deleted (docs/results/README.md).
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from skylane.files import atomic_write, atomic_write_text

__all__ = [
    "MANIFEST_FILE",
    "ArchiveError",
    "Restored",
    "find_studies",
    "prune",
    "read_manifest",
    "restore",
    "write_manifest",
]

MANIFEST_FILE = "manifest.json"
FORMAT = "skylane-results-manifest"
VERSION = 1
# what a prune takes out of the working tree: the cells and the tidy tables (re-made by --report-only from the cells)
PRUNED_DIRS = ("cells",)
PRUNED_SUFFIXES = (".csv", ".csv.gz", ".parquet")


class ArchiveError(RuntimeError):
    """A study that cannot be pruned or restored: no git clone, a commit missing from it, a file that differs."""


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _git(cwd: Path, *args: str, stdin: bytes | None = None) -> bytes:
    """``git args`` in ``cwd``; its stdout. A failure raises ArchiveError with git's own message."""
    try:
        out = subprocess.run(
            ["git", *args], cwd=cwd, input=stdin, capture_output=True, check=False, timeout=600
        )
    except (OSError, subprocess.SubprocessError) as err:
        raise ArchiveError(f"git {args[0]} could not run in {cwd}: {err}") from None
    if out.returncode:
        raise ArchiveError(out.stderr.decode(errors="replace").strip() or f"git {args[0]} failed in {cwd}")
    return out.stdout


def _repo(folder: Path) -> Path:
    """The top level of the git clone that holds ``folder``."""
    try:
        return Path(_git(folder, "rev-parse", "--show-toplevel").decode().strip())
    except ArchiveError:
        raise ArchiveError(
            f"{folder} is not inside a git clone: a study's cells are restored from git history, so this needs a "
            "clone of the repository that committed them (git clone, not a copy or a source archive)"
        ) from None


def _commit(repo: Path, commit: str) -> str:
    """The full hash of ``commit``; ArchiveError naming a shallow clone where the commit is not in this one."""
    try:
        return _git(repo, "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}").decode().strip()
    except ArchiveError:
        shallow = _git(repo, "rev-parse", "--is-shallow-repository").decode().strip() == "true"
        hint = (
            "this is a shallow clone: `git fetch --unshallow` fetches the history"
            if shallow
            else "fetch the branch that holds it (`git fetch origin`)"
        )
        raise ArchiveError(f"commit {commit} is not in the clone at {repo}: {hint}") from None


def is_pruned(rel: str, also: Sequence[str] = ()) -> bool:
    """Whether a study's file (path relative to the study folder) is one a prune takes out of the working tree: a
    cell's, a tidy table, or one matching a pattern of ``also`` (fnmatch: ``*`` matches across folders)."""
    parts = PurePosixPath(rel).parts
    if parts[0] in PRUNED_DIRS or (len(parts) == 1 and rel.endswith(PRUNED_SUFFIXES)):
        return True
    return rel != MANIFEST_FILE and any(fnmatch.fnmatchcase(rel, pattern) for pattern in also)


def _blobs(repo: Path, commit: str, folder: str) -> dict[str, bytes]:
    """Every file under ``folder`` (repository-relative) in ``commit``: path relative to ``folder`` -> its bytes."""
    listing = _git(repo, "ls-tree", "-r", "-z", "--full-tree", commit, "--", folder).split(b"\0")
    entries = []
    for line in filter(None, listing):
        meta, path = line.split(b"\t", 1)
        _mode, kind, oid = meta.split()
        if kind == b"blob":
            entries.append((PurePosixPath(path.decode()).relative_to(folder).as_posix(), oid))
    if not entries:
        return {}
    data = _git(repo, "cat-file", "--batch", stdin=b"".join(oid + b"\n" for _, oid in entries))
    out, pos = {}, 0
    for rel, oid in entries:
        end = data.index(b"\n", pos)
        got, kind, size = data[pos:end].split()
        if got != oid or kind != b"blob":
            raise ArchiveError(f"git cat-file returned {got.decode()} {kind.decode()} for {rel}")
        start = end + 1
        out[rel] = data[start : start + int(size)]
        pos = start + int(size) + 1
    return out


def _folder_in_repo(study_dir: Path, repo: Path) -> str:
    try:
        return study_dir.resolve().relative_to(repo.resolve()).as_posix()
    except ValueError:
        raise ArchiveError(f"{study_dir} is not inside the git clone at {repo}") from None


def write_manifest(study_dir: str | Path, commit: str = "HEAD", also: Sequence[str] = ()) -> dict[str, Any]:
    """Write ``study_dir/manifest.json``: ``commit`` (resolved to its full hash) and the sha256 of each of the
    study's files in that commit that a prune takes out (:func:`is_pruned`, with ``also``). Returns the
    manifest."""
    study_dir = Path(study_dir)
    repo = _repo(study_dir)
    full = _commit(repo, commit)
    folder = _folder_in_repo(study_dir, repo)
    files = {rel: _sha256(data) for rel, data in _blobs(repo, full, folder).items() if is_pruned(rel, also)}
    if not files:
        raise ArchiveError(
            f"commit {full[:12]} holds no cells of {folder}: commit the study before pruning it"
        )
    manifest = {"format": FORMAT, "version": VERSION, "study": folder, "commit": full, "files": files}
    atomic_write_text(study_dir / MANIFEST_FILE, json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return manifest


def read_manifest(study_dir: str | Path) -> dict[str, Any]:
    """A study's manifest, checked for its fields."""
    path = Path(study_dir) / MANIFEST_FILE
    if not path.is_file():
        raise ArchiveError(
            f"{study_dir} has no {MANIFEST_FILE}: its cells are in the working tree or were never kept"
        )
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ArchiveError(f"{path} is not a readable manifest: {err}") from None
    ok = (
        isinstance(manifest, dict)
        and manifest.get("format") == FORMAT
        and isinstance(manifest.get("commit"), str)
        and isinstance(manifest.get("study"), str)
        and isinstance(manifest.get("files"), dict)
    )
    if not ok:
        raise ArchiveError(f"{path} is not a skylane results manifest (format, study, commit, files)")
    if manifest.get("version") != VERSION:
        raise ArchiveError(
            f"{path} has manifest version {manifest.get('version')}, this skylane reads {VERSION}"
        )
    for rel in manifest["files"]:
        parts = PurePosixPath(rel).parts
        if not parts or PurePosixPath(rel).is_absolute() or ".." in parts:
            raise ArchiveError(f"{path}: file {rel!r} is not a path inside the study")
    return manifest


def prune(
    study_dir: str | Path, commit: str = "HEAD", also: Sequence[str] = ()
) -> tuple[dict[str, Any], list[str]]:
    """Write the study's manifest at ``commit`` (its cells and tables, and the files matching ``also``), then delete
    from the working tree each file it lists whose bytes are the committed ones (a file changed since, or not
    committed, stays: nothing is lost). Returns the manifest and the files kept because they differ."""
    study_dir = Path(study_dir)
    manifest = write_manifest(study_dir, commit, also)
    kept = []
    for rel, sha in sorted(manifest["files"].items()):
        path = study_dir / rel
        if not path.is_file():
            continue
        if _sha256(path.read_bytes()) != sha:
            kept.append(rel)
            continue
        path.unlink()
    for folder in sorted({p for p in study_dir.rglob("*") if p.is_dir()}, key=lambda p: -len(p.parts)):
        if not any(folder.iterdir()):
            folder.rmdir()
    return manifest, kept


@dataclass(frozen=True)
class Restored:
    """What :func:`restore` did: the folder, the commit, files written, files already there with the right bytes."""

    out: Path
    commit: str
    written: int
    present: int


def restore(study_dir: str | Path, out: str | Path | None = None) -> Restored:
    """Take the cells of a pruned study out of git history into ``out`` (default: the study folder itself).

    Every file's sha256 is checked against the manifest before anything is written; a file already in ``out`` with
    the manifest's bytes is left alone, one with other bytes is refused (nothing is overwritten). Into another
    folder, the study's working-tree files (REPORT.md, figures, provenance) are copied first, so that ``out`` is a
    whole study folder: ``--report-only`` and a resume work there as in the original.
    """
    study_dir = Path(study_dir)
    manifest = read_manifest(study_dir)
    repo = _repo(study_dir)
    commit = _commit(repo, manifest["commit"])
    blobs = _blobs(repo, commit, manifest["study"])
    wanted: dict[str, bytes] = {}
    for rel, sha in sorted(manifest["files"].items()):
        if rel not in blobs:
            raise ArchiveError(
                f"commit {commit[:12]} has no {manifest['study']}/{rel}, which the manifest lists"
            )
        if _sha256(blobs[rel]) != sha:
            raise ArchiveError(
                f"{manifest['study']}/{rel} at commit {commit[:12]} does not match the manifest's sha256"
            )
        wanted[rel] = blobs[rel]
    out = Path(out) if out is not None else study_dir
    if out.resolve() != study_dir.resolve():
        if out.resolve().is_relative_to(study_dir.resolve()):
            raise ArchiveError(f"--out {out} is inside the study {study_dir}: choose a folder outside it")
        _copy_tree(study_dir, out)
    written = present = 0
    clashes = [
        rel
        for rel, data in wanted.items()
        if (out / rel).is_file() and _sha256((out / rel).read_bytes()) != _sha256(data)
    ]
    if clashes:
        raise ArchiveError(
            f"{out} already holds {len(clashes)} file(s) with other bytes than the manifest's, e.g. {clashes[0]}: "
            "restore into an empty folder (--out) or move them away first"
        )
    for rel, data in wanted.items():
        if (out / rel).is_file():
            present += 1
            continue
        atomic_write(out / rel, lambda tmp, data=data: Path(tmp).write_bytes(data))
        written += 1
    return Restored(out, commit, written, present)


def _copy_tree(study_dir: Path, out: Path) -> None:
    """Copy the study's working-tree files into ``out``, refusing to replace a different file there."""
    for path in sorted(p for p in study_dir.rglob("*") if p.is_file()):
        rel = path.relative_to(study_dir)
        target = out / rel
        if target.is_file():
            if target.read_bytes() != path.read_bytes():
                raise ArchiveError(f"{target} exists with other content: restore into an empty folder")
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)


def find_studies(root: str | Path) -> list[dict[str, Any]]:
    """The study folders under ``root`` (a folder holding a REPORT.md or a manifest): name (relative to ``root``),
    whether its cells are here, its manifest's commit and file count, and how many of those files are present."""
    root = Path(root)
    folders = sorted({p.parent for pattern in ("REPORT.md", MANIFEST_FILE) for p in root.rglob(pattern)})
    studies = []
    for folder in folders:
        if "cells" in folder.relative_to(root).parts:
            continue
        entry: dict[str, Any] = {"name": folder.relative_to(root).as_posix(), "cells": 0, "weights": 0}
        cells = folder / "cells"
        if cells.is_dir():
            entry["cells"] = sum((c / "result.json").is_file() for c in cells.iterdir())
            entry["weights"] = sum(1 for _ in cells.glob("*/policy.*"))
        if (folder / MANIFEST_FILE).is_file():
            manifest = read_manifest(folder)
            files = manifest["files"]
            entry |= {
                "commit": manifest["commit"],
                "files": len(files),
                "present": sum((folder / rel).is_file() for rel in files),
            }
        studies.append(entry)
    return studies
