"""The objectives as TorchRL ``LossModule``s (``docs/design.md`` §4), one per objective: the
world model and the learned dynamics (``world_model.py``), the actor and the value
(``behaviour.py``), over the shared terms of ``terms.py``. Each ``forward`` returns a
TensorDict of scalar ``loss_*`` entries (and, for the world model and the actor, the data the
next loss needs)."""

from physdreamer.agent.losses.behaviour import ActorLoss, ValueLoss
from physdreamer.agent.losses.terms import (
    FREE_NATS_MODES,
    KLOptions,
    PercentileScale,
    check_finite,
    gaussian_kl,
    gaussian_nll,
    kl_loss,
    lambda_return,
    parameters_held_out,
)
from physdreamer.agent.losses.world_model import OVERSHOOT_STRIDE, DynamicsLoss, WorldModelLoss

__all__ = [
    "FREE_NATS_MODES", "OVERSHOOT_STRIDE", "ActorLoss", "DynamicsLoss", "KLOptions",
    "PercentileScale", "ValueLoss", "WorldModelLoss", "check_finite", "gaussian_kl",
    "gaussian_nll", "kl_loss", "lambda_return", "parameters_held_out",
]
