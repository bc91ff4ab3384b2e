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

from physdreamer.agent.dynamics.learned import LearnedDynamics
from physdreamer.agent.heads import MSEHead
from physdreamer.agent.imagination import imagine
from physdreamer.agent.rssm import open_loop_windows, roll_prior
from physdreamer.agent.world_model import (
    WorldModel,
    observed_sequence,
    previous_sequence,
    reset_mask,
)
from physdreamer.runs.replay import check_finite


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


FREE_NATS_MODES = ("batch_mean", "per_step")


@dataclass
class KLOptions:
    """How an RSSM's KL term is formed. ``free_nats``: the floor; ``mode``: "batch_mean" clamps
    the mean over batch x time (Dreamer v1: once the mean is below the floor no prior gets a
    gradient), "per_step" clamps each step's KL summed over latents (DreamerV3's free bits);
    ``balance``: None for plain ``KL(post || prior)``, else ``balance`` weighs the prior's term
    ``KL(sg(post) || prior)`` and ``1 - balance`` the posterior's ``KL(post || sg(prior))``
    (DreamerV2's KL balancing), each with its own floor."""

    free_nats: float = 3.0
    mode: str = "batch_mean"
    balance: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in FREE_NATS_MODES:
            raise ValueError(
                f"kl_free_mode must be one of {list(FREE_NATS_MODES)}, got {self.mode!r}"
            )
        if self.balance is not None and not 0.0 <= self.balance <= 1.0:
            raise ValueError(f"kl_balance must be in [0, 1] or null, got {self.balance}")
        if not self.free_nats >= 0:
            raise ValueError(f"free nats must be >= 0, got {self.free_nats}")


def kl_loss(sequence: TensorDictBase, options: KLOptions) -> tuple[torch.Tensor, torch.Tensor]:
    """``(loss, raw mean KL)`` of a filtered sequence (``post_* / prior_* [B, K, D]``)."""
    post = sequence.get("post_mean"), sequence.get("post_std")
    prior = sequence.get("prior_mean"), sequence.get("prior_std")

    def floored(kl: torch.Tensor) -> torch.Tensor:
        if options.mode == "per_step":
            return kl.clamp_min(options.free_nats).mean()
        return kl.mean().clamp_min(options.free_nats)

    raw = gaussian_kl(*post, *prior)
    if options.balance is None:
        return floored(raw), raw.mean().detach()
    prior_term = gaussian_kl(*(t.detach() for t in post), *prior)
    post_term = gaussian_kl(*post, *(t.detach() for t in prior))
    loss = options.balance * floored(prior_term) + (1 - options.balance) * floored(post_term)
    return loss, raw.mean().detach()


def gaussian_nll(
    prediction: torch.Tensor, target: torch.Tensor, std: float = 1.0
) -> torch.Tensor:
    """Negative log-likelihood of ``target`` under a Gaussian of mean ``prediction`` and fixed
    ``std``, without its constant, summed over the last dim."""
    return 0.5 * ((prediction - target) / std).square().sum(-1)


class PercentileScale(nn.Module):
    """DreamerV3's return scale ``S = max(1, P95 - P5)`` of the lambda-returns, the
    percentiles tracked by an EMA of ``rate``; a module so that checkpoints keep it."""

    def __init__(self, rate: float = 0.01, low: float = 0.05, high: float = 0.95) -> None:
        super().__init__()
        self.rate, self.quantiles = rate, torch.tensor([low, high])
        self.register_buffer("range", torch.zeros(2))
        self.register_buffer("initialised", torch.zeros((), dtype=torch.bool))

    @torch.no_grad()
    def update(self, returns: torch.Tensor) -> torch.Tensor:
        """Track ``returns`` (any shape); returns the scale, a 0-d tensor (no sync)."""
        values = returns.detach().reshape(-1).float()
        current = torch.quantile(values, self.quantiles.to(values.device))
        rate = torch.where(self.initialised, self.rate, 1.0)
        self.range.lerp_(current, rate)
        self.initialised.fill_(True)
        return (self.range[1] - self.range[0]).clamp_min(1.0)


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
    optional = ("is_init", "next_reward_distance", "next_reward_velocity", "next_distance")
    present = batch.keys(True)
    keys = {name: key for name, key in keys.items() if name not in optional or key in present}
    check_finite(batch, [key for name, key in keys.items() if name != "is_init"])
    out = TensorDict(batch_size=batch.batch_size, device=batch.device)
    for name, key in keys.items():
        out.set(("next", name[5:]) if name.startswith("next_") else name, batch.get(key))
    return out


#: every how many filtered latents an overshoot rollout starts: neighbouring windows overlap
#: (``steps`` > this), so a quarter of the cost sees nearly every step
OVERSHOOT_STRIDE = 4


class WorldModelLoss(LossModule):
    """Environment KL (free nats on the mean), laser reconstruction and reward likelihood;
    with a distance head its NLL, and ``distance_overshoot > 0`` adds it along open-loop
    prior rollouts of that many steps (``loss_model_overshoot``), sampled or at the prior's
    mean as imagination is (``env_sample``). ``decode_stride`` = k: the decoder reconstructs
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
        env_sample: bool = True,
        decode_stride: int = 1,
    ) -> None:
        super().__init__()
        if distance_overshoot and world_model.distance_head is None:
            raise ValueError("distance_overshoot needs a distance head (distance_reward='head')")
        if decode_stride < 1:
            raise ValueError(f"decode_stride must be >= 1, got {decode_stride}")
        self.world_model = world_model
        self.kl, self.train_env_model = kl or KLOptions(3.0), train_env_model
        self.distance_overshoot, self.env_sample = distance_overshoot, env_sample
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
            losses["loss_model_distance"] = (nll * mask).sum() / mask.sum()
            if self.distance_overshoot:
                losses["loss_model_overshoot"] = self._overshoot(latents, distance)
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
            features, valid = model.open_loop_env(
                latents, steps, OVERSHOOT_STRIDE, sample=self.env_sample
            )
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


class ActorLoss(LossModule):
    """Actor objective through imagined trajectories: ``-mean(discount * R_lambda / S) -
    entropy_scale * mean(discount * H[pi])`` (Dreamer v1: ``S = 1``, no entropy term).

    Starts: every posterior latent ``k = 1..T`` of the world-model pass (``B x T`` of them), or
    ``imagine_subsample`` of them drawn without replacement: uniformly, or with
    ``start_temperature`` = tau in proportion to ``exp(r_k / tau)`` of the real reward on
    arriving there (the latents' ``"reward"``), which weights the actor's training towards the
    states where the task is being done (the line, for shore following). With ``H`` imagined
    latents ``s_1..s_H``, reward and value are the heads' means on them, ``R``
    (:func:`lambda_return`) covers ``s_1..s_{H-1}`` bootstrapped with ``v(s_H)``, and ``discount
    = gamma^t``. ``slow_value`` (an EMA copy of the value, DreamerV2's slow target), if given,
    supplies the values in ``R``. ``return_scale`` (a :class:`PercentileScale`), if given,
    divides ``R`` by DreamerV3's ``max(1, P95 - P5)``. The world model (dynamics slot included)
    is held out of the graph: gradients flow through it and none lands in it. The value head is
    not held out, so that :class:`ValueLoss` reuses its raw outputs instead of running it again:
    differentiate ``loss_actor`` w.r.t. the actor's parameters only (the learner does, with
    ``torch.autograd.grad``). Returns ``(losses, trajectory [N, H - 1])`` with ``"feature"``,
    ``"reward"`` (predicted), ``"state_value"`` (the value head's raw output, attached),
    ``"lambda_target"`` and ``"discount"``; the losses also hold two diagnostics of the critic:
    ``imagined_reward`` (mean) and ``value_spread`` (the std of the values of the starts: near
    0, the value tells no state from another).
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
        actor: nn.Module,
        value: MSEHead,
        world_model: WorldModel,
        *,
        horizon: int = 15,
        gamma: float = 0.97,
        lmbda: float = 0.95,
        imagine_subsample: int | None = None,
        start_temperature: float | None = None,
        entropy_scale: float = 0.0,
        slow_value: MSEHead | None = None,
        return_scale: PercentileScale | None = None,
        env_sample: bool = True,
    ) -> None:
        super().__init__()
        if start_temperature is not None and (imagine_subsample is None or start_temperature <= 0):
            raise ValueError(
                "start_temperature weights which imagine_subsample starts are drawn: it needs "
                f"imagine_subsample set and a temperature > 0, got {imagine_subsample}, "
                f"{start_temperature}"
            )
        self.actor, self.world_model, self.env_sample = actor, world_model, env_sample
        self.start_temperature = start_temperature
        self.__dict__["value"] = value  # not registered twice: ValueLoss owns it
        self.__dict__["slow_value"] = slow_value
        self.__dict__["return_scale"] = return_scale
        self.horizon, self.gamma, self.lmbda = horizon, gamma, lmbda
        self.imagine_subsample, self.entropy_scale = imagine_subsample, entropy_scale

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def starts(self, latents: TensorDictBase) -> TensorDictBase:
        """Imagination starts ``[N]`` from world-model latents ``[B, T + 1]``."""
        start = latents[:, 1:].reshape(-1)
        count = self.imagine_subsample
        if count is None or count >= start.shape[0]:
            return start
        if self.start_temperature is None:
            return start[torch.randperm(start.shape[0], device=start.device)[:count]]
        # Gumbel top-k: ``count`` draws without replacement, each in proportion to exp(logit)
        logits = start["reward"].squeeze(-1) / self.start_temperature
        gumbel = -torch.empty_like(logits).exponential_().log()
        return start[(logits + gumbel).topk(count).indices]

    def forward(self, latents: TensorDictBase) -> tuple[TensorDict, TensorDict]:
        model, keys = self.world_model, self.tensor_keys
        with parameters_held_out(model):
            trajectory = imagine(
                self.starts(latents), self.actor, model, self.horizon, self.env_sample
            )
            feature, proprio = trajectory["feature"], trajectory.get("proprio", None)
            reward = model.predict_reward(
                feature[:, :-1], None if proprio is None else proprio[:, :-1]
            )
        raw_value = self.value(feature)
        if self.slow_value is None:
            value = self.value.predict(raw_value)
        else:
            value = self.slow_value.predict(self.slow_value(feature))
        returns = lambda_return(reward, value[:, :-1], value[:, -1], self.gamma, self.lmbda)
        steps = returns.shape[1]
        discount = self.gamma ** torch.arange(steps, device=returns.device, dtype=returns.dtype)
        discount = discount.reshape(1, steps, 1).expand_as(returns)
        scale = 1.0 if self.return_scale is None else self.return_scale.update(returns)
        entropy = trajectory["entropy"][:, :-1].unsqueeze(-1)
        objective = discount * (returns / scale + self.entropy_scale * entropy)
        out = trajectory[:, :-1]
        out.set("reward", reward.detach())
        out.set(keys.value, raw_value[:, :-1])
        out.set(keys.lambda_target, returns.detach())
        out.set(keys.discount, discount)
        losses = TensorDict(
            loss_actor=-objective.mean(),
            actor_entropy=entropy.detach().mean(),
            return_scale=torch.as_tensor(scale).detach(),
            imagined_reward=reward.detach().mean(),
            value_spread=value[:, 0].detach().std(),
        )
        return losses, out


class ValueLoss(LossModule):
    """Value regression on the imagined trajectory, ``mean(discount * nll(v(s), sg R))`` with
    the value head's likelihood (``heads.py``), from the raw outputs :class:`ActorLoss` made
    (``"state_value"``): their graph also runs through the imagination, so differentiate
    ``loss_value`` w.r.t. the value's parameters only (this is Dreamer's ``v(sg s)``; the
    learner does it with ``torch.autograd.grad``).

    ``replay_scale > 0`` adds DreamerV3's replay value loss, grounding the critic in real
    rewards: on the replay's posterior latents ``s_1..s_T`` the value also regresses the
    lambda-returns of the observed rewards ``r_k`` (those :class:`WorldModelLoss` fits at
    ``s_k``), bootstrapped with ``bootstrap`` (the slow value if given, else the value, without
    gradient) where DreamerV3 bootstraps with the imagined returns; ``loss_value_replay`` is the
    scaled mean over the latents whose return stays inside one episode.
    """

    @dataclass
    class _AcceptedKeys:
        """Trajectory keys read (imagination), then replay keys read (``forward(replay=)``)."""

        value: NestedKey = "state_value"
        lambda_target: NestedKey = "lambda_target"
        discount: NestedKey = "discount"
        feature: NestedKey = "feature"
        reward: NestedKey = "reward"
        keep: NestedKey = "keep"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self,
        value: MSEHead,
        *,
        replay_scale: float = 0.0,
        gamma: float = 0.97,
        lmbda: float = 0.95,
        bootstrap: MSEHead | None = None,
    ) -> None:
        super().__init__()
        self.value = value
        self.__dict__["bootstrap"] = value if bootstrap is None else bootstrap  # the agent owns it
        self.replay_scale, self.gamma, self.lmbda = replay_scale, gamma, lmbda

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(
        self, trajectory: TensorDictBase, replay: TensorDictBase | None = None
    ) -> TensorDict:
        """``trajectory [N, H - 1]`` from :class:`ActorLoss`; ``replay [B, T + 1]`` (used iff
        ``replay_scale > 0``) holds ``"feature"`` of the replay latents, ``"reward"`` (``r_k``
        at ``k``, any value at ``k = 0``) and ``"keep"`` (``WorldModel.observe``'s mask)."""
        keys = self.tensor_keys
        nll = self.value.nll(trajectory.get(keys.value), trajectory.get(keys.lambda_target))
        losses = TensorDict(loss_value=(trajectory.get(keys.discount)[..., 0] * nll).mean())
        if self.replay_scale > 0:
            if replay is None:
                raise ValueError("replay_scale > 0: ValueLoss needs the replay latents (replay=)")
            losses["loss_value_replay"] = self.replay_scale * self._replay(replay)
        return losses

    def _replay(self, replay: TensorDictBase) -> torch.Tensor:
        keys = self.tensor_keys
        feature = replay.get(keys.feature)[:, 1:]
        with torch.no_grad():
            boot = self.bootstrap.predict(self.bootstrap(feature))
        reward = replay.get(keys.reward)[:, 1:-1]
        returns = lambda_return(reward, boot[:, :-1], boot[:, -1], self.gamma, self.lmbda)
        kept = replay.get(keys.keep)[:, 1:].to(torch.int8).flip(1).cumprod(1).flip(1)
        mask = kept[:, :-1].to(returns.dtype)
        nll = self.value.nll(self.value(feature[:, :-1]), returns)
        return (nll * mask).sum() / mask.sum().clamp_min(1.0)
