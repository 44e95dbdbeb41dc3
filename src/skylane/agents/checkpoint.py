"""Safe, atomic checkpoints of skylane's training runs.

A checkpoint holds only tensors and plain Python containers, so it loads with
``torch.load(weights_only=True)`` (no arbitrary code runs from a checkpoint file). NumPy arrays (the env
core's state, the replay) are stored as tensors tagged so they come back as arrays. Writes go to a temporary
file in the same folder, then ``os.replace``, so an interrupted write never leaves a truncated checkpoint
behind.

Each checkpoint records the network's architecture (algorithm, observation size, action dimensions, widths)
and a fingerprint of the whole config, so loading it into another architecture, or resuming it under another
config, fails with a message naming what differs.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from skylane.config import atomic_write

__all__ = [
    "CheckpointError",
    "config_differences",
    "fingerprint",
    "from_safe",
    "load_checkpoint",
    "save_checkpoint",
    "to_safe",
]

FORMAT = "skylane-agent-checkpoint"
VERSION = 1
_ARRAY_TAG = "__ndarray__"


class CheckpointError(ValueError):
    """A checkpoint that is not skylane's, is damaged, or does not fit the requested architecture / config."""


def to_safe(obj: Any) -> Any:
    """``obj`` with every NumPy array (and NumPy scalar) turned into weights_only-loadable data."""
    if isinstance(obj, np.ndarray):
        return {_ARRAY_TAG: torch.from_numpy(np.ascontiguousarray(obj).copy())}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: to_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_safe(v) for v in obj)
    return obj


def from_safe(obj: Any) -> Any:
    """Inverse of :func:`to_safe`."""
    if isinstance(obj, dict):
        if set(obj) == {_ARRAY_TAG}:
            return obj[_ARRAY_TAG].numpy().copy()
        return {k: from_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(from_safe(v) for v in obj)
    return obj


def fingerprint(data: Any) -> str:
    """A short stable hash of JSON-able ``data`` (sorted keys)."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def config_differences(stored: dict[str, Any], current: dict[str, Any], prefix: str = "") -> list[str]:
    """Dotted paths where two nested config dicts differ, with both values (for error messages)."""
    out: list[str] = []
    for key in sorted(set(stored) | set(current)):
        path = f"{prefix}{key}"
        a, b = stored.get(key), current.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_differences(a, b, f"{path}.")
        elif a != b:
            out.append(f"{path}: checkpoint {a!r}, now {b!r}")
    return out


def save_checkpoint(state: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write ``state`` (already weights_only-safe) atomically to ``path``."""
    return atomic_write(path, lambda tmp: torch.save({"format": FORMAT, "version": VERSION, **state}, tmp))


def load_checkpoint(path: str | os.PathLike[str], map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a skylane checkpoint with ``weights_only=True``; a foreign or damaged file raises
    CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    if path.stat().st_size == 0:
        raise CheckpointError(
            f"{path} is empty (0 bytes): not a skylane checkpoint, or a write that never finished"
        )
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises several types for foreign / unsafe / truncated files
        reason = str(err).strip() or type(err).__name__
        raise CheckpointError(f"{path} is not a loadable skylane checkpoint: {reason}") from err
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a skylane agent checkpoint")
    if state.get("version") != VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format version {state.get('version')}, this skylane reads {VERSION}"
        )
    if fingerprint(state["architecture"]) != state.get("architecture_fingerprint"):
        raise CheckpointError(
            f"{path}: the architecture record does not match its fingerprint (damaged file)"
        )
    return state
