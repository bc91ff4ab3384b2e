"""The dynamics slot (DESIGN §4): one interface, three implementations.

``learned`` and ``frozen`` live in :mod:`physdreamer.dynamics.learned`; ``analytic`` (the robots'
equations) in :mod:`physdreamer.dynamics.analytic`.
"""

from physdreamer.dynamics.analytic import AnalyticHeronDynamics, AnalyticHuskyDynamics
from physdreamer.dynamics.base import DynamicsModel
from physdreamer.dynamics.learned import LearnedDynamics, load_frozen_dynamics, save_dynamics

__all__ = [
    "AnalyticHeronDynamics",
    "AnalyticHuskyDynamics",
    "DynamicsModel",
    "LearnedDynamics",
    "load_frozen_dynamics",
    "save_dynamics",
]
