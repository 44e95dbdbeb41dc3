"""Files written atomically, so that a crash never leaves half a file: every file skylane writes (configs,
checkpoints, policies, results, reports, renders) goes through :func:`atomic_write`; JSON records through
:func:`write_json` and back through :func:`read_json`, which names a damaged file instead of raising a bare
JSONDecodeError. Imports nothing of skylane's (a leaf, like skylane.validation)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["DamagedFile", "atomic_write", "atomic_write_text", "read_json", "write_json"]


def atomic_write(path: str | os.PathLike[str], write: Callable[[str], object]) -> Path:
    """Write ``path`` atomically: ``write(tmp)`` fills a temporary file in the same folder, then ``os.replace``.

    A crash never leaves half a file; the result gets the umask's usual permissions (mkstemp's are 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        # the data on disk before the rename, and the rename on disk after it: a power loss then leaves the old
        # file or the new one, never an empty one
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # a platform without directory file descriptors (Windows)
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


class DamagedFile(ValueError):
    """A file of a results folder that does not read (truncated, edited by hand): named, with what is wrong."""


def read_json(path: str | os.PathLike[str]) -> Any:
    """A JSON file skylane wrote; one that does not parse raises DamagedFile naming it."""
    try:
        return json.loads(Path(path).read_text())
    except (UnicodeDecodeError, ValueError) as err:
        raise DamagedFile(
            f"{path} is damaged (not the JSON skylane wrote: {err}); move it aside to go on"
        ) from None


def json_safe(value: Any) -> Any:
    """Plain JSON data: numpy scalars to Python numbers, NaN/inf to None (JSON has neither)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and callable(value.item):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """``data`` as JSON (:func:`json_safe`, sorted keys, indented), written atomically."""
    return atomic_write_text(path, json.dumps(json_safe(data), indent=2, sort_keys=True) + "\n")
