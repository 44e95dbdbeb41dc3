"""Safe, atomic checkpoints of skylane's training runs.

A checkpoint holds only tensors and plain Python containers, so it loads with
``torch.load(weights_only=True)`` (no arbitrary code runs from a checkpoint file). NumPy arrays (the env
core's state, the replay) are stored as tensors tagged so they come back as arrays. Writes go to a temporary
file in the same folder, then ``os.replace``, so an interrupted write never leaves a truncated checkpoint
behind.

Each checkpoint records the network's architecture (algorithm, observation size, action dimensions, widths)
and a fingerprint of the whole config, so loading it into another architecture, or resuming it under another
config, fails with a message naming what differs.

A policy file (a greedy policy alone, skylane.agents.save_policy) is a safetensors file instead
(:func:`save_weights`): no pickle at all, and byte-stable, so that two saves of one policy give the same bytes and a
file can be content-hashed (a torch file embeds its temporary name and a serialization id). Its JSON metadata holds
the non-tensor leaves (format, architecture, config) and a sha256 of them and of the tensors, verified at load.
:func:`load_checkpoint` reads both kinds, so every ``policy.pt`` written before still loads.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from skylane.files import atomic_write

__all__ = [
    "CheckpointError",
    "check_like",
    "config_differences",
    "fingerprint",
    "from_safe",
    "load_checkpoint",
    "save_checkpoint",
    "save_weights",
    "to_safe",
]

FORMAT = "skylane-agent-checkpoint"
VERSION = 1
_ARRAY_TAG = "__ndarray__"
_TENSOR_TAG = (
    "__tensor__"  # a tensor's place in a safetensors file's record: its name among the file's tensors
)
_METADATA_KEY = (
    "skylane"  # the one metadata entry: one key, so the header's bytes do not depend on a map's order
)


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


def check_like(stored: Any, reference: Any, what: str) -> None:
    """Raise CheckpointError unless ``stored`` (a checkpoint's restored state) has the layout of ``reference`` (the
    same state of the run it resumes): every key and list entry of it, each array with its shape and a dtype of its
    kind (a float array stays a float array, an integer one an integer one). The numba kernels take a restored core's arrays as they are, so a
    checkpoint whose fingerprints match but whose arrays do not would fail at the first step, or index past an
    array's end; this names the array at load instead, and a sweep then moves the checkpoint aside."""
    if isinstance(reference, np.ndarray):
        if not isinstance(stored, np.ndarray):
            raise CheckpointError(f"{what} is {type(stored).__name__}, not an array")
        if stored.shape != reference.shape:
            raise CheckpointError(
                f"{what} has shape {list(stored.shape)}, this run's is {list(reference.shape)}"
            )
        if (
            stored.dtype.kind != reference.dtype.kind
        ):  # (a float's width is cast, as CoreState's restore does)
            raise CheckpointError(f"{what} has dtype {stored.dtype}, this run's is {reference.dtype}")
        # no state the simulator writes holds a NaN (a non-candidate's weighted rate is -inf, not NaN): one is damage
        if stored.dtype.kind == "f" and np.isnan(stored).any():
            raise CheckpointError(f"{what} holds NaN (at {np.argwhere(np.isnan(stored))[0].tolist()})")
    elif isinstance(reference, dict):
        if not isinstance(stored, dict):
            raise CheckpointError(f"{what} is {type(stored).__name__}, not a table")
        for key, value in reference.items():
            if key not in stored:
                raise CheckpointError(f"{what} has no entry {key!r}")
            check_like(stored[key], value, f"{what}.{key}")
    elif isinstance(reference, (list, tuple)):
        if not isinstance(stored, (list, tuple)) or len(stored) != len(reference):
            shown = len(stored) if isinstance(stored, (list, tuple)) else type(stored).__name__
            raise CheckpointError(f"{what} has {shown} entries, this run's has {len(reference)}")
        for i, (s, r) in enumerate(zip(stored, reference, strict=True)):
            check_like(s, r, f"{what}[{i}]")


def save_checkpoint(state: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write ``state`` (already weights_only-safe) atomically to ``path``."""
    return atomic_write(path, lambda tmp: torch.save({"format": FORMAT, "version": VERSION, **state}, tmp))


def _split_tensors(obj: Any, path: str, tensors: dict[str, torch.Tensor]) -> Any:
    """``obj`` with each tensor replaced by ``{_TENSOR_TAG: name}`` (its path, "/"-joined), the tensor put in
    ``tensors`` under that name."""
    if isinstance(obj, torch.Tensor):
        tensors[path] = obj.detach().cpu().contiguous().clone()  # clone: safetensors refuses shared storage
        return {_TENSOR_TAG: path}
    if isinstance(obj, dict):
        return {str(k): _split_tensors(v, f"{path}/{k}" if path else str(k), tensors) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_split_tensors(v, f"{path}/{i}", tensors) for i, v in enumerate(obj)]
    return obj


def _join_tensors(obj: Any, tensors: dict[str, torch.Tensor]) -> Any:
    """Inverse of :func:`_split_tensors`."""
    if isinstance(obj, dict):
        if set(obj) == {_TENSOR_TAG}:
            return tensors[obj[_TENSOR_TAG]]
        return {k: _join_tensors(v, tensors) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_join_tensors(v, tensors) for v in obj]
    return obj


def _canonical(tree: Any) -> str:
    """The one JSON text of a weights file's record (sorted keys; Python's float repr round-trips exactly)."""
    return json.dumps(tree, sort_keys=True, allow_nan=False)


def _content_sha256(record: str, tensors: dict[str, torch.Tensor]) -> str:
    """sha256 of a weights file's content: its record (the JSON of the non-tensor leaves) and, in name order, each
    tensor's name, dtype, shape and bytes."""
    digest = hashlib.sha256(record.encode())
    for name in sorted(tensors):
        t = tensors[name].contiguous()
        digest.update(f"\0{name}\0{t.dtype}\0{list(t.shape)}\0".encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def save_weights(state: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write ``state`` (tensors and JSON-able leaves) as a safetensors file, atomically: the tensors as
    safetensors' tensors, everything else as JSON in its metadata, with the sha256 that :func:`load_checkpoint`
    verifies. The same state gives the same bytes."""
    from safetensors.torch import save

    tensors: dict[str, torch.Tensor] = {}
    tree = _split_tensors({"format": FORMAT, "version": VERSION, **state}, "", tensors)
    record = _canonical(tree)
    meta = json.dumps({"record": tree, "sha256": _content_sha256(record, tensors)}, sort_keys=True)
    data = save(tensors, metadata={_METADATA_KEY: meta})
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def _is_safetensors(head: bytes, size: int) -> bool:
    """A safetensors file begins with its header's length (u64, little-endian), then the header's JSON."""
    return len(head) >= 9 and head[8:9] == b"{" and 8 + int.from_bytes(head[:8], "little") <= size


def _load_weights(path: Path) -> dict[str, Any]:
    """The state of a :func:`save_weights` file, its sha256 verified."""
    from safetensors import SafetensorError
    from safetensors.torch import load

    data = path.read_bytes()
    try:
        header = json.loads(data[8 : 8 + int.from_bytes(data[:8], "little")])
        meta = json.loads(header["__metadata__"][_METADATA_KEY])
        tree, recorded = meta["record"], meta["sha256"]
        tensors = load(data)
        actual = _content_sha256(_canonical(tree), tensors)
    except (SafetensorError, ValueError, KeyError, TypeError) as err:  # JSONDecodeError is a ValueError
        reason = str(err).strip() or type(err).__name__
        raise CheckpointError(f"{path} is not a loadable skylane weights file: {reason}") from err
    if actual != recorded:
        raise CheckpointError(
            f"{path}: its content does not match the sha256 it records (recorded {recorded[:16]}, now "
            f"{actual[:16]}): a damaged file"
        )
    return _join_tensors(tree, tensors)


def _torch_reason(err: Exception) -> str:
    """torch.load's refusal in one line. A pickle that would run code is named as such: torch's own text (several
    paragraphs) suggests loading it with ``weights_only=False``, which would run it."""
    text = str(err)
    code = re.search(r"unsupported GLOBAL (\S+)", text)
    if code:
        return (
            f"it holds Python code to run ({code.group(1)}), which skylane never loads: a skylane checkpoint holds "
            "tensors and plain data only"
        )
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[0] if lines else type(err).__name__


def load_checkpoint(path: str | os.PathLike[str], map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a skylane checkpoint (a torch file, with ``weights_only=True``) or weights file (safetensors, its
    sha256 verified); a foreign or damaged file raises CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    size = path.stat().st_size
    if size == 0:
        raise CheckpointError(
            f"{path} is empty (0 bytes): not a skylane checkpoint, or a write that never finished"
        )
    with open(path, "rb") as fh:
        head = fh.read(9)
    if _is_safetensors(head, size):
        state = _load_weights(path)
    else:
        try:
            state = torch.load(path, map_location=map_location, weights_only=True)
        except Exception as err:  # torch raises several types for foreign / unsafe / truncated files
            raise CheckpointError(
                f"{path} is not a loadable skylane checkpoint: {_torch_reason(err)}"
            ) from err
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
