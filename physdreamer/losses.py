"""The objectives as TorchRL ``LossModule``s (DESIGN §4): world model, learned dynamics, actor
(Dreamer v1 lambda-returns through imagination) and value.

Gaussian likelihoods have sigma = 1 and drop their constant: ``nll = 0.5 |y - y_hat|^2`` summed
over feature dims, averaged over batch x time. Each ``forward`` returns a TensorDict of scalar
``loss_*`` entries (and, for the world model and the actor, the data the next loss needs).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule

from physdreamer.data import check_finite
from physdreamer.dynamics.learned import LearnedDynamics
from physdreamer.imagination import imagine
from physdreamer.models import TanhNormalActor
from physdreamer.world_model import (
    WorldModel,
    observed_sequence,
    previous_sequence,
    reset_mask,
)


def gaussian_kl(
    post_mean: torch.Tensor,
    post_std: torch.Tensor,
    prior_mean: torch.Tensor,
    prior_std: torch.Tensor,
) -> torch.Tensor:
    """KL(post || prior) of diagonal Gaussians, summed over the last dim: ``[*B, D] -> [*B]``."""
    var_ratio = (post_std / prior_std).square()
    mahalanobis = ((post_mean - prior_mean) / prior_std).square()
    return 0.5 * (var_ratio + mahalanobis - 1.0 - var_ratio.log()).sum(-1)


def kl_free_nats(sequence: TensorDictBase, free_nats: float) -> torch.Tensor:
    """``max(mean_{B,K} KL(post || prior), free_nats)`` of a filtered sequence (free nats on the
    mean, as in Dreamer v1)."""
    kl = gaussian_kl(
        *(sequence.get(k) for k in ("post_mean", "post_std", "prior_mean", "prior_std"))
    )
    return kl.mean().clamp_min(free_nats)


def gaussian_nll(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Unit-Gaussian negative log-likelihood without its constant, summed over the last dim."""
    return 0.5 * (prediction - target).square().sum(-1)


def lambda_return(
    reward: torch.Tensor,
    value: torch.Tensor,
    bootstrap: torch.Tensor,
    gamma: float,
    lmbda: float,
) -> torch.Tensor:
    """Dreamer v1 lambda-return over time dim 1: ``reward, value [N, H', 1]``, ``bootstrap
    [N, 1]`` (the value after the last step) -> ``R [N, H', 1]`` with
    ``R_t = r_t + gamma ((1 - lmbda) v_{t+1} + lmbda R_{t+1})``, ``v_{H'} = R_{H'} = bootstrap``.
    """
    next_value = torch.cat([value[:, 1:], bootstrap.unsqueeze(1)], 1)
    inputs = (reward + gamma * (1.0 - lmbda) * next_value).unbind(1)
    returns, last = [], bootstrap
    for step_input in reversed(inputs):
        last = step_input + gamma * lmbda * last
        returns.append(last)
    return torch.stack(returns[::-1], 1)


@contextmanager
def parameters_held_out(*modules: nn.Module) -> Iterator[None]:
    """Build the graph with every parameter of ``modules`` held out (``requires_grad`` False),
    restoring each flag afterwards: gradients still flow *through* these modules, none lands in
    them, and autograd skips their weight gradients. (TorchRL's ``hold_out_net`` checks only the
    first parameter; this checks all.)"""
    params = [p for m in modules for p in m.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def _validated(batch: TensorDictBase, keys: dict[str, NestedKey]) -> TensorDict:
    """Check the ``set_keys`` entries of ``batch`` for NaN/inf, then return them under the
    canonical names the models read (``next_x`` -> ``("next", "x")``; ``is_init`` optional)."""
    keys = {name: key for name, key in keys.items() if name != "is_init" or key in batch.keys(True)}
    check_finite(batch, [key for name, key in keys.items() if name != "is_init"])
    out = TensorDict(batch_size=batch.batch_size, device=batch.device)
    for name, key in keys.items():
        out.set(("next", name[5:]) if name.startswith("next_") else name, batch.get(key))
    return out


class WorldModelLoss(LossModule):
    """Environment KL (free nats on the mean), laser reconstruction and reward likelihood.

    The dynamics slot is trained separately (paper §3): its KL and ``x`` reconstruction are
    :class:`DynamicsLoss`, run by the learner on its own schedule; here it is only filtered (no
    gradient) for the reward input and the imagination starts. ``train_env_model=False``
    (transfer): the encoder, the environment RSSM and the decoder run without gradient and only
    the reward term can train (its head). Returns ``(losses, latents)`` with ``latents`` the
    detached :meth:`WorldModel.observe` output ``[B, T + 1]``.
    """

    @dataclass
    class _AcceptedKeys:
        """Batch keys read (TorchRL replay convention, see ``world_model.py``)."""

        laser: NestedKey = "laser"
        proprio: NestedKey = "proprio"
        action: NestedKey = "action"
        is_init: NestedKey = "is_init"
        next_laser: NestedKey = ("next", "laser")
        next_proprio: NestedKey = ("next", "proprio")
        next_reward: NestedKey = ("next", "reward")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self, world_model: WorldModel, *, free_nats: float = 3.0, train_env_model: bool = True
    ) -> None:
        super().__init__()
        self.world_model = world_model
        self.free_nats, self.train_env_model = free_nats, train_env_model

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, batch: TensorDictBase) -> tuple[TensorDict, TensorDict]:
        batch = _validated(batch, vars(self.tensor_keys))
        model = self.world_model
        with torch.set_grad_enabled(self.train_env_model and torch.is_grad_enabled()):
            latents = model.observe(batch)
            feature = model.feature(latents)
            kl = kl_free_nats(latents["env"], self.free_nats)
            laser = gaussian_nll(model.predict_laser(feature), model.laser_target(latents["laser"]))
        reward = model.predict_reward(feature[:, 1:], latents["proprio"][:, 1:])
        mask = latents["keep"][:, 1:].to(reward.dtype)
        reward_nll = gaussian_nll(reward, batch.get(("next", "reward")))
        losses = TensorDict(
            loss_model_kl=kl,
            loss_model_reco=laser.mean(),
            loss_model_reward=(reward_nll * mask).sum() / mask.sum(),
        )
        return losses, latents.detach()


class DynamicsLoss(LossModule):
    """The learned dynamics alone: its KL (free nats on the mean) and the ``x`` reconstruction
    from its posteriors, over the ``T + 1`` proprio observations of a slice ``[B, T]``."""

    @dataclass
    class _AcceptedKeys:
        """Batch keys read."""

        proprio: NestedKey = "proprio"
        action: NestedKey = "action"
        is_init: NestedKey = "is_init"
        next_proprio: NestedKey = ("next", "proprio")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(self, dynamics: LearnedDynamics, *, free_nats: float = 1.5) -> None:
        super().__init__()
        self.dynamics, self.free_nats = dynamics, free_nats

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, batch: TensorDictBase) -> TensorDict:
        batch = _validated(batch, vars(self.tensor_keys))
        proprio = observed_sequence(batch, "proprio")
        out = self.dynamics.observe(proprio, previous_sequence(batch, "action"), reset_mask(batch))
        sequence = TensorDict(out, batch_size=proprio.shape[:2])
        return TensorDict(
            loss_dyn_kl=kl_free_nats(sequence, self.free_nats),
            loss_dyn_reco=gaussian_nll(out["x_hat"], proprio).mean(),
        )


class ActorLoss(LossModule):
    """Dreamer v1 actor objective: ``-mean(discount * R_lambda)`` over imagined trajectories.

    Starts: every posterior latent ``k = 1..T`` of the world-model pass (``B x T`` of them, or a
    random ``imagine_subsample`` of them). With ``H`` imagined latents ``s_1..s_H``, reward and
    value are the heads' means on them, ``R`` (:func:`lambda_return`) covers ``s_1..s_{H-1}``
    bootstrapped with ``v(s_H)``, and ``discount = gamma^t``. The world model (dynamics slot
    included) is held out of the graph: gradients flow through it and none lands in it. The
    value head is not held out, so that :class:`ValueLoss` reuses its predictions instead of
    running it again: differentiate ``loss_actor`` w.r.t. the actor's parameters only (the
    learner does, with ``torch.autograd.grad``). Returns ``(losses, trajectory [N, H - 1])`` with
    ``"feature"``, ``"reward"`` (predicted), ``"state_value"`` (attached), ``"lambda_target"``
    and ``"discount"``.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys written to the trajectory."""

        value: NestedKey = "state_value"
        lambda_target: NestedKey = "lambda_target"
        discount: NestedKey = "discount"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self,
        actor: TanhNormalActor,
        value: nn.Module,
        world_model: WorldModel,
        *,
        horizon: int = 15,
        gamma: float = 0.97,
        lmbda: float = 0.95,
        imagine_subsample: int | None = None,
    ) -> None:
        super().__init__()
        self.actor, self.world_model = actor, world_model
        self.__dict__["value"] = value  # not registered twice: ValueLoss owns it
        self.horizon, self.gamma, self.lmbda = horizon, gamma, lmbda
        self.imagine_subsample = imagine_subsample

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def starts(self, latents: TensorDictBase) -> TensorDictBase:
        """Imagination starts ``[N]`` from world-model latents ``[B, T + 1]``."""
        start = latents[:, 1:].reshape(-1)
        if self.imagine_subsample is not None and self.imagine_subsample < start.shape[0]:
            start = start[
                torch.randperm(start.shape[0], device=start.device)[: self.imagine_subsample]
            ]
        return start

    def forward(self, latents: TensorDictBase) -> tuple[TensorDict, TensorDict]:
        model, keys = self.world_model, self.tensor_keys
        with parameters_held_out(model):
            trajectory = imagine(self.starts(latents), self.actor, model, self.horizon)
            feature, proprio = trajectory["feature"], trajectory.get("proprio", None)
            reward = model.predict_reward(
                feature[:, :-1], None if proprio is None else proprio[:, :-1]
            )
        value = self.value(feature)
        returns = lambda_return(reward, value[:, :-1], value[:, -1], self.gamma, self.lmbda)
        steps = returns.shape[1]
        discount = self.gamma ** torch.arange(steps, device=returns.device, dtype=returns.dtype)
        discount = discount.reshape(1, steps, 1).expand_as(returns)
        out = trajectory[:, :-1]
        out.set("reward", reward.detach())
        out.set(keys.value, value[:, :-1])
        out.set(keys.lambda_target, returns.detach())
        out.set(keys.discount, discount)
        return TensorDict(loss_actor=-(discount * returns).mean()), out


class ValueLoss(LossModule):
    """Value regression on the imagined trajectory, ``mean(discount * 0.5 (v(s) - sg R)^2)``,
    from the predictions :class:`ActorLoss` made (``"state_value"``): their graph also runs
    through the imagination, so differentiate ``loss_value`` w.r.t. the value's parameters only
    (this is Dreamer's ``v(sg s)``; the learner does it with ``torch.autograd.grad``)."""

    @dataclass
    class _AcceptedKeys:
        """Trajectory keys read."""

        value: NestedKey = "state_value"
        lambda_target: NestedKey = "lambda_target"
        discount: NestedKey = "discount"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(self, value: nn.Module) -> None:
        super().__init__()
        self.value = value

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, trajectory: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        squared = gaussian_nll(trajectory.get(keys.value), trajectory.get(keys.lambda_target))
        return TensorDict(loss_value=(trajectory.get(keys.discount)[..., 0] * squared).mean())
