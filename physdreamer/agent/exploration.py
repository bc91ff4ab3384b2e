"""Directed exploration (Plan2Explore, Sekar et al. 2020): an ensemble of one-step predictors
of the environment latent, whose disagreement is the novelty of a transition. Added to the
imagined reward with a weight that anneals to zero, it sends the actor where the world model
has seen too little, without any knowledge of the task.

Shapes: ``N`` transitions, ``F`` the world model's feature, ``A`` the action, ``S`` the
environment posterior's mean (the target), ``K`` members.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.objectives import LossModule


class Ensemble(nn.Module):
    """``K`` MLPs with ELU hidden layers, evaluated as one batched matmul per layer:
    ``inputs [N, I]`` -> ``[K, N, O]``."""

    def __init__(self, in_dim: int, out_dim: int, members: int, layers: int, units: int) -> None:
        super().__init__()
        if members < 2:
            raise ValueError(f"an ensemble needs at least 2 members to disagree, got {members}")
        sizes = [in_dim] + [units] * layers + [out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for size_in, size_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1.0 / math.sqrt(size_in)  # nn.Linear's default init, per member
            weight = torch.empty(members, size_in, size_out).uniform_(-bound, bound)
            bias = torch.empty(members, 1, size_out).uniform_(-bound, bound)
            self.weights.append(nn.Parameter(weight))
            self.biases.append(nn.Parameter(bias))
        self.members = members

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        x = inputs.unsqueeze(0).expand(self.members, *inputs.shape)
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(bias, x, weight)
            if i < last:
                x = F.elu(x)
        return x


class Disagreement(nn.Module):
    """The novelty bonus: ``K`` members predict the next environment posterior mean from
    ``[feature, action]``; the bonus of a transition is their variance (mean over ``S``)
    divided by its running mean (an EMA of ``rate``, set by the first batch), times ``scale``
    annealed linearly to 0 over ``anneal_updates`` training steps (0: constant). Buffers keep
    the running mean and the step count in checkpoints."""

    def __init__(
        self,
        feature_dim: int,
        action_dim: int,
        target_dim: int,
        scale: float,
        anneal_updates: int = 0,
        members: int = 5,
        layers: int = 2,
        units: int = 128,
        rate: float = 0.01,
    ) -> None:
        super().__init__()
        if scale <= 0:
            raise ValueError(f"agent.model.explore_scale must be > 0 for the bonus, got {scale}")
        if anneal_updates < 0:
            raise ValueError(
                f"agent.model.explore_anneal_updates must be >= 0, got {anneal_updates}"
            )
        self.ensemble = Ensemble(feature_dim + action_dim, target_dim, members, layers, units)
        self.scale, self.anneal_updates, self.rate = scale, anneal_updates, rate
        self.register_buffer("steps", torch.zeros((), dtype=torch.long))
        self.register_buffer("mean_disagreement", torch.ones(()))
        self.register_buffer("initialised", torch.zeros((), dtype=torch.bool))

    def weight(self) -> float:
        """The bonus weight now: ``scale``, annealed to 0 over ``anneal_updates`` steps."""
        if not self.anneal_updates:
            return self.scale
        return self.scale * max(0.0, 1.0 - int(self.steps) / self.anneal_updates)

    def loss(self, feature: torch.Tensor, action: torch.Tensor, target: torch.Tensor,
             mask: torch.Tensor) -> torch.Tensor:
        """Mean squared error of every member on the replayed transitions ``feature [N, F]``,
        ``action [N, A]`` -> ``target [N, S]``, over ``mask [N]`` (no episode start between);
        counts one training step."""
        predicted = self.ensemble(torch.cat([feature, action], -1))
        error = (predicted - target).square().mean(-1)  # [K, N]
        mask = mask.to(error.dtype)
        self.steps += 1
        return (error * mask).sum() / (mask.sum() * self.members).clamp_min(1.0)

    @property
    def members(self) -> int:
        return self.ensemble.members

    def bonus(self, feature: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``feature [*B, F]``, ``action [*B, A]`` -> the weighted, normalised bonus ``[*B, 1]``
        (differentiable in both: the actor is trained through it, as through the reward)."""
        batch = feature.shape[:-1]
        inputs = torch.cat([feature, action], -1).reshape(-1, feature.shape[-1] + action.shape[-1])
        variance = self.ensemble(inputs).var(0).mean(-1)  # [N]
        with torch.no_grad():  # the first call sets the running mean (no sync)
            rate = torch.where(self.initialised, self.rate, 1.0)
            self.mean_disagreement.lerp_(variance.mean(), rate)
            self.initialised.fill_(True)
        bonus = self.weight() * variance / self.mean_disagreement.clamp_min(1e-8)
        return bonus.reshape(*batch, 1)


class DisagreementLoss(LossModule):
    """Trains the :class:`Disagreement` ensemble on the world-model pass's detached posterior
    latents ``[B, T + 1]`` and the replayed actions ``[B, T]``: every member predicts the
    environment posterior mean of ``k + 1`` from the feature of ``k`` and the action taken at
    ``k``, over the transitions with no episode start between (``"keep"``)."""

    def __init__(self, bonus: Disagreement, world_model: nn.Module) -> None:
        super().__init__()
        self.bonus = bonus
        self.__dict__["world_model"] = world_model  # read-only here: not this loss's module

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, latents: TensorDictBase, action: torch.Tensor) -> TensorDict:
        feature = self.world_model.feature(latents)[:, :-1]
        target = latents.get(("env", "post_mean"))[:, 1:]
        mask = latents.get("keep")[:, 1:]
        flat = feature.shape[0] * feature.shape[1]
        loss = self.bonus.loss(
            feature.reshape(flat, -1), action.reshape(flat, -1), target.reshape(flat, -1),
            mask.reshape(flat),
        )
        return TensorDict(loss_explore=loss)
