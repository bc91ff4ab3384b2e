"""One-file checkpoints: every module and optimizer state, schedule counters, run metadata and
the RNG states, written atomically (a temp file in the same folder, then ``os.replace``).

The file is a ``torch.save`` dict (loadable with ``weights_only=True``) followed by a trailer,
``MAGIC`` + the SHA-256 of the bytes before it, which :func:`load_checkpoint` verifies::

    {"modules": {name: state_dict}, "optimizers": {name: state_dict},
     "counters": {name: int}, "meta": {...}, "rng": {"torch", "numpy", "python"[, "cuda"]}}

Each save keeps the checkpoint it replaces as ``<name>.prev`` (a hard link, no copy), the way
back when the newest file is damaged.
"""

from __future__ import annotations

import glob
import hashlib
import io
import os
import random
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.optim import Optimizer

MAGIC = b"physdreamer-checkpoint-sha256:"
_TRAILER = len(MAGIC) + 64  # hex digest


def previous_path(path: str | Path) -> Path:
    """Where :func:`save_checkpoint` keeps the checkpoint that ``path`` replaced."""
    path = Path(path)
    return path.with_name(path.name + ".prev")


def _rng_state() -> dict[str, Any]:
    kind, key, pos, has_gauss, cached = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": (kind, torch.from_numpy(key.copy()), pos, has_gauss, cached),
        "python": random.getstate(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    kind, key, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((kind, key.numpy(), pos, has_gauss, cached))
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(
    path: str | Path,
    *,
    modules: Mapping[str, nn.Module],
    optimizers: Mapping[str, Optimizer] | None,
    counters: Mapping[str, int],
    meta: Mapping[str, Any],
) -> None:
    """Write everything needed to resume to ``path`` atomically: either the old file stays or
    the complete new one replaces it; a failed save leaves no temp file behind, and a
    successful one removes the ``.<name>.*.tmp`` files that killed saves left."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "modules": {name: module.state_dict() for name, module in modules.items()},
        "optimizers": {name: opt.state_dict() for name, opt in (optimizers or {}).items()},
        "counters": {name: int(value) for name, value in counters.items()},
        "meta": dict(meta),
        "rng": _rng_state(),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    data = buffer.getvalue()
    trailer = MAGIC + hashlib.sha256(data).hexdigest().encode()
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as file:
            file.write(data + trailer)
            file.flush()
            os.fsync(file.fileno())
        if path.exists():  # keep the replaced file: link, then rename over the old .prev
            os.link(path, tmp_name + ".prev")
            os.replace(tmp_name + ".prev", previous_path(path))
        os.replace(tmp_name, path)
    except BaseException:
        for name in (tmp_name, tmp_name + ".prev"):
            if os.path.exists(name):
                os.unlink(name)
        raise
    # a save killed mid-write (SIGKILL, power loss) could not remove its temp file
    for pattern in (".{}.*.tmp", ".{}.*.tmp.prev"):
        for stale in path.parent.glob(pattern.format(glob.escape(path.name))):
            stale.unlink(missing_ok=True)


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The payload dict of ``path`` after checking its trailer; ValueError naming the file, what
    is wrong and the way out (the ``.prev`` checkpoint, or a fresh start)."""
    path = Path(path)
    data = path.read_bytes()
    body, trailer = data[:-_TRAILER], data[-_TRAILER:]
    if not trailer.startswith(MAGIC):
        try:  # written before checkpoints carried a checksum: loadable, but unverifiable
            return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
        except Exception:  # noqa: BLE001 - any failure to parse means a damaged file
            problem = "is truncated or damaged (no checksum trailer, and it does not load)"
    elif hashlib.sha256(body).hexdigest().encode() != trailer[len(MAGIC) :]:
        problem = "is corrupted (its SHA-256 does not match the one stored in it)"
    else:
        return torch.load(io.BytesIO(body), map_location="cpu", weights_only=True)
    previous = previous_path(path)
    way_out = (
        f"the previous checkpoint is {previous}: move it to {path} to resume from there"
        if previous.is_file()
        else "no previous checkpoint is kept"
    )
    raise ValueError(
        f"checkpoint {path} {problem}; {way_out}, or start afresh with resume_fresh=true"
    )


def _check_meta(saved: Mapping[str, Any], expected: Mapping[str, Any], path: Path) -> None:
    for key, value in expected.items():
        if key not in saved:
            raise ValueError(f"checkpoint {path} has no {key!r} (run {key}={value!r})")
        if saved[key] != value:
            raise ValueError(
                f"checkpoint {key}={saved[key]!r} but run {key}={value!r} (checkpoint {path})"
            )


def _check_names(kind: str, saved: Mapping[str, Any], given: Mapping[str, Any]) -> None:
    missing, extra = sorted(set(given) - set(saved)), sorted(set(saved) - set(given))
    if missing or extra:
        raise ValueError(
            f"checkpoint {kind} do not match: missing in checkpoint {missing}, "
            f"not in run {extra}"
        )


def _check_module(name: str, module: nn.Module, state: Mapping[str, torch.Tensor]) -> None:
    own = module.state_dict()
    _check_names(f"entries of module {name!r}", state, own)
    for key, tensor in state.items():
        if own[key].shape != tensor.shape:
            raise ValueError(
                f"shape mismatch in {name}.{key}: checkpoint {tuple(tensor.shape)}, "
                f"run {tuple(own[key].shape)}"
            )


def load_checkpoint(
    path: str | Path,
    *,
    modules: Mapping[str, nn.Module],
    optimizers: Mapping[str, Optimizer] | None = None,
    expected_meta: Mapping[str, Any] | None = None,
    restore_rng: bool = True,
) -> dict[str, Any]:
    """Load a :func:`save_checkpoint` file into ``modules`` (and ``optimizers``) in place.

    Every module named here must be in the checkpoint with the same parameter names and shapes
    (and vice versa); optimizers likewise by name. Checks run before anything is modified.
    Returns ``{"counters": {...}, "meta": {...}}``.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: the file is truncated or corrupted (checksum), a meta entry differs from
            ``expected_meta``, or a name or shape differs.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    payload = read_checkpoint(path)
    _check_meta(payload["meta"], expected_meta or {}, path)
    _check_names("modules", payload["modules"], modules)
    own_optimizers = optimizers or {}
    if own_optimizers:
        _check_names("optimizers", payload["optimizers"], own_optimizers)
    for name, module in modules.items():
        _check_module(name, module, payload["modules"][name])
    for name, module in modules.items():
        module.load_state_dict(payload["modules"][name])
    for name, optimizer in own_optimizers.items():
        optimizer.load_state_dict(payload["optimizers"][name])
    if restore_rng:
        _set_rng_state(payload["rng"])
    return {"counters": payload["counters"], "meta": payload["meta"]}
