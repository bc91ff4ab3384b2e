"""Replay on TorchRL: a memmap buffer in the run folder that samples episode-respecting slices.

Layout of a replay folder (all written by TorchRL's own ``dumps``)::

    folder/storage/   memory-mapped tensors (the storage's scratch dir) + storage_metadata.json
    folder/writer/    the write cursor and write count
    folder/buffer_metadata.json, folder/prefetch.pkl   (the slice sampler itself is stateless)

Data are extended as the ``torchrl.collectors.Collector`` yields them: a 1-D, time-ordered
TensorDict with the keys of docs/design.md §5 (root ``laser [256]``, ``proprio [3]``, ``action
[2]``, ``is_init``, ``done``, ``terminated``, ``truncated``; ``("next", ...)`` with the next
observations, ``reward``, ``reward_distance``, ``reward_velocity`` and the done flags). Extend
with ``rb.extend(batch)``; no reshaping is needed.

Episode boundaries come from the end flags ``("next", "done" | "terminated" | "truncated")``,
not from ``("collector", "traj_ids")``: a collector rebuilt after a restart counts its
trajectories from zero again, so ids can repeat across a restart, whereas an end flag is a
property of the stored step. The sampler also treats the write cursor of a full (circular)
storage as an end. A restart cuts the episode that was running: :func:`reopen_replay` marks the
last stored step as truncated so that no slice joins it to the first episode after the restart.

The memmap files are written in place as data arrive, but the number of valid rows and the
write cursor are only persisted by :func:`save_replay`; call it together with the checkpoint so
that replay and counters describe the same moment. Rows written after the last save are
overwritten after a restart. TorchRL rewrites the small metadata files in place, so a kill
during a save can leave them torn; each save first copies the previous save's metadata to
``folder/previous/``, and :func:`reopen_replay` falls back to it when the current one is torn
or ahead of the checkpoint (``writes``).
"""

from __future__ import annotations

import json
import math
import os
import pickle
import shutil
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyMemmapStorage, SliceSampler, TensorDictReplayBuffer, TensorStorage

from envs.robots import ROBOT_CLASSES

#: flags whose ``True`` at ``("next", key)`` marks the last step of an episode
END_KEYS: tuple[tuple[str, str], ...] = (
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)
STORAGE_DIR = "storage"
PREVIOUS_DIR = "previous"
#: what a torn metadata file raises inside ``rb.loads``
TORN = (ValueError, KeyError, OSError, EOFError, pickle.UnpicklingError)


def _build_replay(
    folder: Path, capacity: int, slice_len: int, batch_size: int, prefetch: int | None
) -> TensorDictReplayBuffer:
    if capacity < slice_len:
        raise ValueError(f"capacity ({capacity}) must be >= slice_len ({slice_len})")
    return TensorDictReplayBuffer(
        storage=LazyMemmapStorage(capacity, scratch_dir=folder / STORAGE_DIR),
        sampler=SliceSampler(slice_len=slice_len, end_keys=END_KEYS, strict_length=True),
        batch_size=batch_size * slice_len,
        prefetch=prefetch,
    )


def make_replay(
    folder: str | Path,
    capacity: int,
    slice_len: int = 50,
    batch_size: int = 16,
    *,
    prefetch: int | None = None,
) -> TensorDictReplayBuffer:
    """A new, empty replay stored in ``folder`` (created; must not hold a replay already).

    ``rb.sample()`` returns ``batch_size`` slices of ``slice_len`` consecutive steps of one
    episode each, flat: shape ``[batch_size * slice_len]``, slice after slice (use
    :func:`sample_slices` for ``[batch_size, slice_len]``). When the stored data carry
    ``is_init`` (the env has TorchRL's ``InitTracker``), the sample has it ``True`` at the first
    step of every slice. The sampler also sets ``("next", "truncated")`` and ``("next",
    "done")`` at the last step of every slice (in the sample only; ``("next", "terminated")`` is
    the stored flag). Episodes shorter than ``slice_len`` are never sampled.
    """
    folder = Path(folder)
    if (folder / STORAGE_DIR).exists():
        raise FileExistsError(
            f"{folder} already holds a replay; open it with reopen_replay({str(folder)!r})"
        )
    folder.mkdir(parents=True, exist_ok=True)
    return _build_replay(folder, capacity, slice_len, batch_size, prefetch)


def save_replay(rb: TensorDictReplayBuffer) -> Path:
    """Persist the valid length and write cursor of a replay made here; returns its folder.
    The metadata it replaces is kept in ``folder/previous/`` first."""
    folder = Path(rb.storage.scratch_dir).parent
    if (folder / STORAGE_DIR / "storage_metadata.json").exists():
        _copy_metadata(folder, folder / PREVIOUS_DIR)
    rb.dumps(folder)
    return folder


def reopen_replay(
    folder: str | Path,
    capacity: int,
    slice_len: int = 50,
    batch_size: int = 16,
    *,
    prefetch: int | None = None,
    writes: int | None = None,
) -> TensorDictReplayBuffer:
    """The replay saved in ``folder`` by :func:`save_replay`, ready to sample and extend.

    The data stay in place (no copy); extending continues at the saved cursor. The last stored
    step is marked truncated (the restart ended its episode). ``capacity`` must be the one the
    replay was made with. ``writes``: the write count the caller's checkpoint saw; a save that
    is torn (killed mid-write) or ahead of it gives way to the previous save, which is then
    restored in place.
    """
    folder = Path(folder)
    if not (folder / STORAGE_DIR / "storage_metadata.json").exists():
        raise FileNotFoundError(f"no saved replay in {folder} (save_replay was never called)")
    try:
        rb = _load_replay(folder, capacity, slice_len, batch_size, prefetch, writes)
    except DamagedReplay:
        raise
    except TORN as error:
        previous = folder / PREVIOUS_DIR
        if not (previous / STORAGE_DIR / "storage_metadata.json").exists():
            raise ValueError(
                f"the replay metadata in {folder} is unusable ({error}) and no previous save is "
                "kept; start over with resume_fresh=true"
            ) from error
        _copy_metadata(previous, folder)
        try:
            rb = _load_replay(folder, capacity, slice_len, batch_size, prefetch, writes)
        except TORN as before:
            raise ValueError(
                f"the replay in {folder}: neither its last save ({error}) nor the one before "
                f"({before}) is usable; start over with resume_fresh=true"
            ) from before
        print(
            f"[physdreamer] replay {folder}: the last save was unusable ({error}); "
            f"reopened the one before, {len(rb)} steps"
        )
    if len(rb):
        _truncate_last_step(rb)
    return rb


def _load_replay(
    folder: Path,
    capacity: int,
    slice_len: int,
    batch_size: int,
    prefetch: int | None,
    writes: int | None,
) -> TensorDictReplayBuffer:
    """The replay saved in ``folder``; raises one of :data:`TORN` if its metadata is torn or
    does not match ``writes``, :class:`DamagedReplay` if its data are damaged."""
    _check_memmap_sizes(folder / STORAGE_DIR)
    rb = _build_replay(folder, capacity, slice_len, batch_size, prefetch)
    rb.loads(folder)
    stored_capacity = rb.storage._storage.shape[0]
    if stored_capacity != capacity:
        raise DamagedReplay(f"replay in {folder} has capacity {stored_capacity}, not {capacity}")
    if len(rb) != min(rb.write_count, capacity):
        raise ValueError(f"its length {len(rb)} and write count {rb.write_count} disagree")
    if writes is not None and rb.write_count != writes:
        raise ValueError(f"it holds {rb.write_count} writes, the checkpoint {writes}")
    return rb


def _copy_metadata(source: Path, target: Path) -> None:
    """Copy the metadata files of the replay in ``source`` (all but the memmap data) to
    ``target``, each by an atomic rename, so a kill leaves every file old or new, never torn."""
    for file in source.rglob("*"):
        relative = file.relative_to(source)
        skip = file.suffix in (".memmap", ".tmp") or relative.parts[0] == PREVIOUS_DIR
        if skip or file.is_dir():
            continue
        destination = target / relative
        destination.parent.mkdir(parents=True, exist_ok=True)
        temporary = destination.with_name(f".{destination.name}.tmp")
        shutil.copyfile(file, temporary)
        os.replace(temporary, destination)


class DamagedReplay(ValueError):
    """Replay data that no earlier save can mend (truncated data, another capacity)."""


def _check_memmap_sizes(storage: Path) -> None:
    """Every memmap file of a saved storage must be as large as its recorded shape and dtype
    say (``meta.json`` of each TensorDict folder); a shorter one (truncated copy, full disk)
    would be silently grown back with zeros."""

    def walk(entries: dict, folder: Path) -> None:
        for name, entry in entries.items():
            if not isinstance(entry, dict):
                continue
            if entry.get("type") == "TensorDict":
                walk(meta_of(folder / name), folder / name)
            elif "shape" in entry and "dtype" in entry:
                file = folder / f"{name}.memmap"
                itemsize = getattr(torch, entry["dtype"].removeprefix("torch.")).itemsize
                expected = math.prod(entry["shape"]) * itemsize
                size = file.stat().st_size if file.exists() else -1
                if size != expected:
                    found = "missing" if size < 0 else f"{size} bytes"
                    raise DamagedReplay(
                        f"replay file {file} is {found}, its metadata says {expected} bytes: "
                        "the replay is truncated or damaged. Restore it, or discard it and "
                        "start afresh with resume_fresh=true"
                    )

    def meta_of(folder: Path) -> dict:
        path = folder / "meta.json"
        return json.loads(path.read_text()) if path.exists() else {}

    walk(meta_of(storage), storage)


def _truncate_last_step(rb: TensorDictReplayBuffer) -> None:
    """Mark the most recently written step as the (truncated) end of its episode."""
    last = (rb.write_count - 1) % rb.storage.max_size
    data = rb.storage._storage
    for key in (("next", "truncated"), ("next", "done")):
        if key in data.keys(include_nested=True):
            data[key][last] = True


def recent_replay(
    rb: TensorDictReplayBuffer, steps: int, slices: int
) -> TensorDictReplayBuffer:
    """``slices`` slices per sample from the ``steps`` most recently written rows of ``rb`` (a
    view of its storage while those rows are contiguous, a copy where they wrap around a full
    circular storage), cut as ``rb`` cuts them. Rebuild it after each extend of ``rb``."""
    stored = len(rb)
    if not 0 < steps <= stored:
        raise ValueError(f"recent steps ({steps}) must be in [1, {stored}], the stored steps")
    cursor = rb.write_count % rb.storage.max_size if stored == rb.storage.max_size else stored
    data = rb.storage._storage
    if cursor >= steps:
        rows = data[cursor - steps : cursor]
    else:
        rows = data[(torch.arange(steps) + cursor - steps) % rb.storage.max_size]
    length = rb.sampler.slice_len
    return TensorDictReplayBuffer(
        storage=TensorStorage(rows),
        sampler=SliceSampler(slice_len=length, end_keys=END_KEYS, strict_length=True),
        batch_size=slices * length,
    )


#: what a left-right mirror image changes besides the action: the beams' order (the scan's
#: angles are symmetric about forward) and the signs of the lateral and turning components
MIRRORED_KEYS = ("laser", "proprio", "pose")
_MIRROR_SIGNS = {"proprio": (1.0, -1.0, -1.0), "pose": (1.0, -1.0, -1.0)}  # (u, v, r), (x, y, yaw)


def mirror_slices(batch: TensorDictBase, robot: str, share: float) -> TensorDictBase:
    """``batch [B, T]`` with each slice, with probability ``share``, replaced by its left-right
    mirror image: the robot's motion on the mirrored lake (robot and lidar are symmetric about
    the forward axis), so a physically possible slice with the same rewards, distances and
    flags. The laser's beams reversed, ``proprio`` ``(u, −v, −r)``, ``pose`` ``(x, −y, −yaw)``,
    the action the robot's mirrored one (``envs.robots.Robot.mirrored_action``), at the root
    and under ``"next"``."""
    flip = torch.rand(batch.shape[0], device=batch.device) < share
    if not flip.any():
        return batch
    out = batch.clone(recurse=False)
    out.set("next", batch.get("next").clone(recurse=False))
    mirror = ROBOT_CLASSES[robot].mirrored_action
    where = flip.reshape(-1, *([1] * (batch.ndim - 1)), 1)
    present = batch.keys(True)
    for prefix in ((), ("next",)):
        for key in (*MIRRORED_KEYS, "action"):
            if (*prefix, key) not in present:
                continue
            value = batch.get((*prefix, key))
            if key == "laser":
                mirrored = value.flip(-1)
            elif key == "action":
                mirrored = torch.stack(mirror(value[..., 0], value[..., 1]), -1)
            else:
                mirrored = value * value.new_tensor(_MIRROR_SIGNS[key])
            out.set((*prefix, key), torch.where(where, mirrored, value))
    return out


def sample_slices(rb: TensorDictReplayBuffer) -> TensorDictBase:
    """One batch from a replay made by :func:`make_replay` (or :func:`recent_replay`), as
    ``[batch_size, slice_len]``."""
    return rb.sample().reshape(-1, rb.sampler.slice_len)
