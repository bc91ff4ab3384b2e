"""The algorithm: networks, the two RSSMs, the world model, the dynamics slot, imagination, the
losses, the policy and the learner. Imports nothing of ``physdreamer.runs`` / ``results`` /
``config``."""

from physdreamer.agent.agents import DreamerAgent, PhysDreamerAgent
from physdreamer.agent.dynamics.prediction import open_loop_errors, predict_open_loop
from physdreamer.agent.learner import Learner

__all__ = ["DreamerAgent", "Learner", "PhysDreamerAgent", "open_loop_errors", "predict_open_loop"]
