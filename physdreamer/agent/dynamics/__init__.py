"""The dynamics slot (docs/design.md §4): one interface, three implementations.

``learned`` and ``frozen`` live in :mod:`physdreamer.agent.dynamics.learned`; ``analytic``
(the robots' equations) in :mod:`physdreamer.agent.dynamics.analytic`; ``analytic_randomised``
(the same with damping and current drawn per imagined trajectory) in
:mod:`physdreamer.agent.dynamics.randomised`.
"""

from physdreamer.agent.dynamics.analytic import AnalyticHeronDynamics, AnalyticHuskyDynamics
from physdreamer.agent.dynamics.base import DynamicsModel
from physdreamer.agent.dynamics.learned import LearnedDynamics, load_frozen_dynamics, save_dynamics
from physdreamer.agent.dynamics.randomised import RandomisedHeronDynamics, RandomisedHuskyDynamics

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
