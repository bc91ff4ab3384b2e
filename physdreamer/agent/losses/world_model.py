"""The world model's objectives: the environment model (:class:`WorldModelLoss`: KL, laser
reconstruction, reward and distance likelihoods) and the learned dynamics slot's
(:class:`DynamicsLoss`, run by the learner on its own schedule)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from physdreamer.agent.dynamics.learned import LearnedDynamics
from physdreamer.agent.losses.terms import KLOptions, _validated, gaussian_nll, kl_loss
from physdreamer.agent.rssm import open_loop_windows, roll_prior
from physdreamer.agent.world_model import (
    WorldModel,
    observed_sequence,
    previous_sequence,
    reset_mask,
)

#: every how many filtered latents an overshoot rollout starts: neighbouring windows overlap
#: (``steps`` > this), so a quarter of the cost sees nearly every step
OVERSHOOT_STRIDE = 4


class WorldModelLoss(LossModule):
    """Environment KL (free nats on the mean), laser reconstruction and reward likelihood;
    with a distance head its NLL, and ``distance_overshoot > 0`` adds it along open-loop
    prior rollouts of that many steps (``loss_model_overshoot``), sampled as imagination is;
    ``distance_scale`` weights both (against the reconstruction's ``laser_std``, the latent's
    precision about the distance to the shore). ``decode_stride`` = k: the decoder reconstructs
    every k-th latent of each sequence, from a random phase per update (k = 1: all of them,
    Dreamer's), so its convolutions cost 1/k of the full batch.

    The dynamics slot is trained separately (paper §3): its KL and ``x`` reconstruction are
    :class:`DynamicsLoss`, run by the learner on its own schedule; here it is only filtered (no
    gradient) for the reward input and the imagination starts. ``train_env_model=False``
    (transfer): the encoder, the environment RSSM and the decoder run without gradient and only
    the reward term can train (its head). Returns ``(losses, latents)`` with ``latents`` the
    detached :meth:`WorldModel.observe` output ``[B, T + 1]`` plus ``"reward"``, the observed
    reward on arriving at each latent (``r_k`` at ``k``, 0 at ``k = 0``).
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
        next_reward_distance: NestedKey = ("next", "reward_distance")
        next_reward_velocity: NestedKey = ("next", "reward_velocity")
        next_distance: NestedKey = ("next", "distance")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self,
        world_model: WorldModel,
        *,
        kl: KLOptions | None = None,
        train_env_model: bool = True,
        distance_overshoot: int = 0,
        distance_scale: float = 1.0,
        decode_stride: int = 1,
    ) -> None:
        super().__init__()
        if distance_overshoot and world_model.distance_head is None:
            raise ValueError("distance_overshoot needs a distance head (distance_reward='head')")
        if not distance_scale > 0:
            raise ValueError(f"distance_scale must be > 0, got {distance_scale}")
        if decode_stride < 1:
            raise ValueError(f"decode_stride must be >= 1, got {decode_stride}")
        self.world_model = world_model
        self.kl, self.train_env_model = kl or KLOptions(3.0), train_env_model
        self.distance_overshoot, self.distance_scale = distance_overshoot, distance_scale
        self.decode_stride = decode_stride

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, batch: TensorDictBase) -> tuple[TensorDict, TensorDict]:
        batch = _validated(batch, vars(self.tensor_keys))
        model = self.world_model
        with torch.set_grad_enabled(self.train_env_model and torch.is_grad_enabled()):
            latents = model.observe(batch)
            feature = model.feature(latents)
            kl, raw_kl = kl_loss(latents["env"], self.kl)
            laser = model.laser_nll(*self._decoded(feature, latents["laser"]))
        raw = model.reward_raw(feature[:, 1:], latents["proprio"][:, 1:])
        mask = latents["keep"][:, 1:].to(raw.dtype)
        reward_nll = model.reward_head.nll(raw, model.reward_target(batch))
        losses = TensorDict(
            loss_model_kl=kl,
            loss_model_reco=laser.mean(),
            loss_model_reward=(reward_nll * mask).sum() / mask.sum(),
            kl_env=raw_kl,
        )
        if model.distance_head is not None:
            distance = batch.get(("next", "distance")).reshape(*mask.shape, 1)
            nll = model.distance_head.nll(model.distance_raw(feature[:, 1:]), distance)
            scale = self.distance_scale
            losses["loss_model_distance"] = scale * (nll * mask).sum() / mask.sum()
            if self.distance_overshoot:
                losses["loss_model_overshoot"] = scale * self._overshoot(latents, distance)
        reward = batch.get(("next", "reward")).reshape(*mask.shape, 1)
        latents = latents.detach()
        latents.set("reward", torch.cat([torch.zeros_like(reward[:, :1]), reward], 1))
        return losses, latents

    def _decoded(
        self, feature: torch.Tensor, laser: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The latents ``[B, T + 1, F]`` and scans ``[B, T + 1, L]`` the decoder reconstructs:
        every ``decode_stride``-th step from a random phase (all of them at 1)."""
        if self.decode_stride == 1:
            return feature, laser
        phase = int(torch.randint(self.decode_stride, ()))
        return feature[:, phase :: self.decode_stride], laser[:, phase :: self.decode_stride]

    def _overshoot(self, latents: TensorDict, distance: torch.Tensor) -> torch.Tensor:
        """Distance NLL along the open-loop environment prior (``WorldModel.open_loop_env``),
        averaged over the valid steps: it trains the transition to carry what imagination
        reads. ``distance [B, T, 1]`` is the observed ``d_{k}`` for ``k = 1 .. T``."""
        model, steps = self.world_model, self.distance_overshoot
        with torch.set_grad_enabled(self.train_env_model and torch.is_grad_enabled()):
            features, valid = model.open_loop_env(latents, steps, OVERSHOOT_STRIDE, sample=True)
        target = distance.squeeze(-1).unfold(1, steps, OVERSHOOT_STRIDE).unsqueeze(-1)
        nll = model.distance_head.nll(model.distance_head(features), target)
        valid = valid.to(nll.dtype)
        return (nll * valid).sum() / valid.sum().clamp(min=1.0)


class DynamicsLoss(LossModule):
    """The learned dynamics alone: its KL (free nats on the mean) and the ``x`` reconstruction
    from its posteriors, over the ``T + 1`` proprio observations of a slice ``[B, T]``.
    ``overshoot > 0`` adds the reconstruction along open-loop prior rollouts of that many steps
    from every :data:`OVERSHOOT_STRIDE`-th posterior, driven by the replayed actions and at the
    prior's mean, as Fig. 2 predicts (``loss_dyn_overshoot``; PlaNet's observation overshooting).
    """

    @dataclass
    class _AcceptedKeys:
        """Batch keys read."""

        proprio: NestedKey = "proprio"
        action: NestedKey = "action"
        is_init: NestedKey = "is_init"
        next_proprio: NestedKey = ("next", "proprio")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self, dynamics: LearnedDynamics, *, kl: KLOptions | None = None, overshoot: int = 0
    ) -> None:
        super().__init__()
        if overshoot < 0:
            raise ValueError(f"the dynamics overshoot must be >= 0, got {overshoot}")
        self.dynamics, self.kl, self.overshoot = dynamics, kl or KLOptions(1.5), overshoot

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, batch: TensorDictBase) -> TensorDict:
        batch = _validated(batch, vars(self.tensor_keys))
        proprio, actions = observed_sequence(batch, "proprio"), previous_sequence(batch, "action")
        keep = reset_mask(batch)
        out = self.dynamics.observe(proprio, actions, keep)
        sequence = TensorDict(out, batch_size=proprio.shape[:2])
        kl, raw_kl = kl_loss(sequence, self.kl)
        losses = TensorDict(
            loss_dyn_kl=kl,
            loss_dyn_reco=gaussian_nll(out["x_hat"], proprio, self.dynamics.proprio_std).mean(),
            kl_dyn=raw_kl,
        )
        if self.overshoot:
            losses["loss_dyn_overshoot"] = self._overshoot(out, proprio, actions, keep)
        return losses

    def _overshoot(self, out, proprio, actions, keep) -> torch.Tensor:
        """Reconstruction NLL of ``x`` along the open-loop prior, over the valid steps."""
        model, steps = self.dynamics, self.overshoot
        state, belief, inputs, valid = open_loop_windows(
            out["post_mean"], out["belief"], actions, keep, steps, OVERSHOOT_STRIDE
        )
        states, beliefs = roll_prior(model, state, belief, inputs, sample=False)
        target = proprio[:, 1:].unfold(1, steps, OVERSHOOT_STRIDE).movedim(-1, 2)
        predicted = model.decode(states, beliefs).reshape(target.shape)
        nll = gaussian_nll(predicted, target, model.proprio_std)
        valid = valid.to(nll.dtype)
        return (nll * valid).sum() / valid.sum().clamp(min=1.0)
