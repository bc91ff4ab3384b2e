"""Diagnostics of a training run that are not part of the algorithm: where its wall time goes
(``time/*``), and how much of what it collected is the task being done (``*/cruising_share``).

The coverage diagnostic uses task knowledge (the follow line at 10 m, the robot's target
speed) to *describe* the replay; nothing the agent learns from reads it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

import torch
from tensordict import TensorDictBase

#: the follow line's distance to the shore (m), ``envs.shore_following``'s target
LINE_DISTANCE = 10.0
#: "near the line and moving": within this distance of it (m), at this fraction of the
#: target speed or more
NEAR_LINE_M, MOVING_FRACTION = 1.0, 0.7
PHASES = ("collect", "update", "sample", "evaluate", "checkpoint")


class PhaseTimer:
    """Cumulative wall seconds per phase of a run (:data:`PHASES`), carried in the run's
    counters so that a resumed run keeps counting: ``with timer("update"): ...``."""

    def __init__(self, counters: dict) -> None:
        self.counters = counters
        for phase in PHASES:
            counters.setdefault(f"{phase}_s", 0.0)

    @contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        start = time.monotonic()
        try:
            yield
        finally:
            self.counters[f"{phase}_s"] += time.monotonic() - start

    def metrics(self, wall_s: float) -> dict[str, float]:
        """``time/<phase>_s`` and ``time/<phase>_share`` (of ``wall_s``, the run's wall time)."""
        out = {}
        for phase in PHASES:
            seconds = self.counters[f"{phase}_s"]
            out[f"time/{phase}_s"] = seconds
            out[f"time/{phase}_share"] = seconds / wall_s if wall_s > 0 else 0.0
        return out


def cruising(batch: TensorDictBase, target_speed: float) -> torch.Tensor:
    """Which collected steps ``[N]`` arrive near the line (``|d - 10| < 1`` m) while moving
    forward at ``>= 0.7`` of ``target_speed``: the steps a shore-following policy is made of."""
    distance = batch.get(("next", "distance")).reshape(-1)
    forward_speed = batch.get(("next", "proprio"))[..., 0].reshape(-1)
    near = (distance - LINE_DISTANCE).abs() < NEAR_LINE_M
    return near & (forward_speed >= MOVING_FRACTION * target_speed)


class Coverage:
    """The share of cruising steps (:func:`cruising`) in each collected batch and in the whole
    replay so far (counts carried in ``counters``)."""

    def __init__(self, counters: dict, target_speed: float) -> None:
        self.counters, self.target_speed = counters, target_speed
        counters.setdefault("cruising_steps", 0)
        counters.setdefault("coverage_steps", 0)

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """Count ``batch``; returns ``collect/cruising_share`` and ``replay/cruising_share``."""
        steps = cruising(batch, self.target_speed)
        count = int(steps.sum())
        self.counters["cruising_steps"] += count
        self.counters["coverage_steps"] += steps.numel()
        return {
            "collect/cruising_share": count / max(steps.numel(), 1),
            "replay/cruising_share": self.counters["cruising_steps"]
            / max(self.counters["coverage_steps"], 1),
        }
