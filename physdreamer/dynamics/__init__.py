"""The dynamics slot (DESIGN §4): one interface, three implementations.

``learned`` and ``frozen`` live in :mod:`physdreamer.dynamics.learned`; ``analytic`` (the robots'
equations) in :mod:`physdreamer.dynamics.analytic`; ``analytic_randomised`` (the same with
damping and current drawn per imagined trajectory) in :mod:`physdreamer.dynamics.randomised`.
"""

from physdreamer.dynamics.analytic import AnalyticHeronDynamics, AnalyticHuskyDynamics
from physdreamer.dynamics.base import DynamicsModel
from physdreamer.dynamics.learned import LearnedDynamics, load_frozen_dynamics, save_dynamics
from physdreamer.dynamics.randomised import RandomisedHeronDynamics, RandomisedHuskyDynamics

__all__ = [
    "AnalyticHeronDynamics",
    "AnalyticHuskyDynamics",
    "DynamicsModel",
    "LearnedDynamics",
    "RandomisedHeronDynamics",
    "RandomisedHuskyDynamics",
    "load_frozen_dynamics",
    "save_dynamics",
]
