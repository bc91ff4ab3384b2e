"""The dynamics slot (DESIGN §4): one interface, three implementations.

``learned`` and ``frozen`` live in :mod:`physdreamer.dynamics.learned`; ``analytic`` (the robots'
equations) in :mod:`physdreamer.dynamics.analytic`, imported on first use.
"""

from __future__ import annotations

import importlib

from physdreamer.dynamics.base import DynamicsModel
from physdreamer.dynamics.learned import LearnedDynamics, load_frozen_dynamics, save_dynamics

_ANALYTIC = ("AnalyticHeronDynamics", "AnalyticHuskyDynamics")

__all__ = ["DynamicsModel", "LearnedDynamics", "load_frozen_dynamics", "save_dynamics", *_ANALYTIC]


def __getattr__(name: str):
    if name in _ANALYTIC:
        return getattr(importlib.import_module("physdreamer.dynamics.analytic"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
