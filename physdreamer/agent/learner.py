"""Optimisation: one full update of an agent (world model, the learned dynamics on its slower
schedule, actor, value) and the stand-alone pretraining of a learned dynamics model.

Each objective has its own Adam and grad-norm clip (docs/design.md §4). The world-model pass happens
first; imagination starts from its detached posteriors, and every step differentiates its loss
w.r.t. its own parameters only (``torch.autograd.grad``), so no actor gradient lands in the
world model or the value, and no value gradient in the actor (``ActorLoss`` also holds the world
model out of its graph).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import torch
from tensordict import TensorDict
from torch import nn
from tqdm.auto import tqdm

from physdreamer.agent.dynamics.learned import LearnedDynamics
from physdreamer.agent.exploration import DisagreementLoss
from physdreamer.agent.losses import DynamicsLoss, KLOptions
from physdreamer.agent.precision import autocast, resolve_precision

OPTIMIZERS = ("model", "dynamics", "actor", "value", "explore")


def clipped_step(
    optimizer: torch.optim.Optimizer,
    params: list[nn.Parameter],
    loss: torch.Tensor,
    clip: float,
    retain_graph: bool = False,
) -> torch.Tensor:
    """Set the grads of ``params`` (and of nothing else: ``torch.autograd.grad``) to those of
    ``loss``, clip their norm to ``clip``, step; returns the norm before clipping (a tensor: no
    sync)."""
    grads = torch.autograd.grad(loss, params, retain_graph=retain_graph, allow_unused=True)
    for param, grad in zip(params, grads, strict=True):
        param.grad = grad
    norm = nn.utils.clip_grad_norm_(params, clip, foreach=True)
    optimizer.step()
    return norm


def _sum_losses(losses: TensorDict) -> torch.Tensor:
    return sum(v for k, v in losses.items() if k.startswith("loss_"))


def _to_floats(metrics: dict[str, torch.Tensor]) -> dict[str, float]:
    """One sync for all metrics."""
    values = torch.stack([v.detach().float().reshape(()) for v in metrics.values()]).tolist()
    return dict(zip(metrics, values, strict=True))


def _adam(params: Iterable[nn.Parameter], lr: float) -> torch.optim.Adam | None:
    params = list(params)
    return torch.optim.Adam(params, lr=lr) if params else None


class Learner:
    """Trains ``agent`` (a PhysDreamer or Dreamer agent).

    ``dynamics_train_every`` / ``dynamics_train_steps``: a trainable (learned) dynamics slot runs
    ``dynamics_train_steps`` updates of its own after every ``dynamics_train_every``-th update
    (ignored for the other slots), with ``dynamics_overshoot`` steps of open-loop
    reconstruction (:class:`DynamicsLoss`).
    ``train_env_model=False`` (transfer): encoder, environment RSSM and laser decoder are in no
    optimizer and run without gradient; the reward head trains iff ``train_reward``.
    ``precision``: the losses' forward passes in exact "fp32", in "bf16" autocast, or "auto"
    (bf16 where the hardware has it; ``physdreamer.agent.precision``); ``self.precision`` is
    the resolved one.
    """

    def __init__(
        self,
        agent: nn.Module,
        *,
        model_lr: float = 6e-4,
        actor_lr: float = 8e-5,
        value_lr: float = 8e-5,
        dynamics_lr: float = 2e-4,
        grad_clip: float = 100.0,
        dynamics_train_every: int = 10,
        dynamics_train_steps: int = 50,
        dynamics_overshoot: int = 0,
        train_env_model: bool = True,
        train_reward: bool = True,
        precision: str = "fp32",
    ) -> None:
        dynamics = agent.dynamics
        self.device_type = next(agent.parameters()).device.type
        self.precision = resolve_precision(precision, self.device_type)
        self.trains_dynamics = dynamics is not None and dynamics.trainable
        if self.trains_dynamics and (dynamics_train_every < 1 or dynamics_train_steps < 0):
            raise ValueError(
                f"a learned dynamics slot needs dynamics_train_every >= 1 and "
                f"dynamics_train_steps >= 0, got {dynamics_train_every}, {dynamics_train_steps}"
            )
        self.agent, self.grad_clip = agent, grad_clip
        self.dynamics_train_every = dynamics_train_every
        self.dynamics_train_steps = dynamics_train_steps
        world_model = agent.world_model
        self.world_model_loss, self.actor_loss, self.value_loss = agent.losses(train_env_model)
        model_params = world_model.env_model_parameters() if train_env_model else []
        if train_reward:
            model_params += list(world_model.reward_head.parameters())
        self.dynamics_loss = (
            DynamicsLoss(dynamics, kl=agent.dynamics_kl, overshoot=dynamics_overshoot)
            if self.trains_dynamics
            else None
        )
        explore = agent.explore
        self.explore_loss = DisagreementLoss(explore, world_model) if explore is not None else None
        self.params = {
            "model": model_params,
            "dynamics": list(dynamics.parameters()) if self.trains_dynamics else [],
            "actor": list(agent.actor.parameters()),
            "value": list(agent.value.parameters()),
            "explore": list(explore.parameters()) if explore is not None else [],
        }
        lrs = {
            "model": model_lr, "dynamics": dynamics_lr, "actor": actor_lr, "value": value_lr,
            "explore": model_lr,
        }
        self.optimizers = {name: _adam(self.params[name], lrs[name]) for name in OPTIMIZERS}
        self.num_updates = 0
        self.num_dynamics_updates = 0

    def _autocast(self):
        return autocast(self.precision, self.device_type)

    def _step(self, name: str, loss: torch.Tensor, retain_graph: bool = False) -> torch.Tensor:
        return clipped_step(
            self.optimizers[name], self.params[name], loss, self.grad_clip, retain_graph
        )

    def update(
        self,
        batch: TensorDict,
        dynamics_batches: Callable[[], TensorDict] | None = None,
        behaviour: bool = True,
    ) -> dict[str, float]:
        """One full update on a replay slice ``batch [B, T]``; the scheduled dynamics updates
        draw from ``dynamics_batches`` (default: ``batch`` again); ``behaviour=False``: the
        models only, no actor or value step (a model warm-up). Returns float metrics: ``loss_*``
        of each objective (dynamics ones averaged over its steps, present only on updates that
        ran them) and ``grad_norm_*``."""
        metrics, latents = self.update_world_model(batch)
        if self.dynamics_due():
            metrics.update(self.update_dynamics(dynamics_batches or (lambda: batch)))
        if behaviour:
            actor_metrics, trajectory = self.update_actor(latents)
            metrics.update(actor_metrics)
            metrics.update(self.update_value(trajectory))
        return _to_floats(metrics)

    def update_world_model(self, batch: TensorDict) -> tuple[dict[str, torch.Tensor], TensorDict]:
        """World-model step (validates ``batch`` first); counts an update. Returns its metrics
        and the detached posterior latents ``[B, T + 1]``."""
        with self._autocast():
            losses, latents = self.world_model_loss(batch)
        metrics = dict(losses.items())
        if self.optimizers["model"] is not None:
            metrics["grad_norm_model"] = self._step("model", _sum_losses(losses))
        if self.explore_loss is not None:  # the ensemble, on the same (detached) latents
            with self._autocast():
                explore = self.explore_loss(latents, batch.get("action"))
            self._step("explore", explore["loss_explore"])
            metrics |= dict(explore.items())
        self.num_updates += 1
        return metrics, latents

    def dynamics_due(self) -> bool:
        """Whether the learned slot's schedule asks for its updates after this update."""
        return self.trains_dynamics and self.num_updates % self.dynamics_train_every == 0

    def update_dynamics(self, sample: Callable[[], TensorDict]) -> dict[str, torch.Tensor]:
        """``dynamics_train_steps`` updates of the learned slot on slices from ``sample()``;
        returns their mean losses."""
        history = []
        for _ in range(self.dynamics_train_steps):
            with self._autocast():
                losses = self.dynamics_loss(sample())
            self._step("dynamics", _sum_losses(losses))
            self.num_dynamics_updates += 1
            history.append(losses.detach())
        return dict(torch.stack(history).mean(0).items()) if history else {}

    def update_actor(self, latents: TensorDict) -> tuple[dict[str, torch.Tensor], TensorDict]:
        """Actor step through imagination from ``latents``; returns its metrics and the
        imagined trajectory for :meth:`update_value` (whose value predictions share this graph,
        hence ``retain_graph``)."""
        with self._autocast():
            losses, trajectory = self.actor_loss(latents)
        grad_norm = self._step("actor", losses["loss_actor"], retain_graph=True)
        return dict(losses.items()) | {"grad_norm_actor": grad_norm}, trajectory

    def update_value(self, trajectory: TensorDict) -> dict[str, torch.Tensor]:
        """Value step on the imagined ``trajectory``; then the slow value's EMA."""
        with self._autocast():
            losses = self.value_loss(trajectory)
        grad_norm = self._step("value", _sum_losses(losses))
        slow = self.agent.slow_value
        if slow is not None:
            with torch.no_grad():
                torch._foreach_lerp_(
                    list(slow.parameters()), self.params["value"], self.agent.slow_value_rate
                )
        return dict(losses.items()) | {"grad_norm_value": grad_norm}

    def state_dict(self) -> dict:
        """Optimiser states and counters (the modules are saved with ``agent.state_dict()``)."""
        return {
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items() if o is not None},
            "num_updates": self.num_updates,
            "num_dynamics_updates": self.num_dynamics_updates,
        }

    def load_state_dict(self, state_dict: dict) -> None:
        expected = {k for k, o in self.optimizers.items() if o is not None}
        saved = set(state_dict["optimizers"])
        if saved != expected:
            raise ValueError(
                f"learner state has optimizers {sorted(saved)}, expected {sorted(expected)}"
            )
        for name in expected:
            self.optimizers[name].load_state_dict(state_dict["optimizers"][name])
        self.num_updates = int(state_dict["num_updates"])
        self.num_dynamics_updates = int(state_dict["num_dynamics_updates"])


def pretrain_dynamics(
    dynamics: LearnedDynamics,
    sample: Callable[[], TensorDict],
    steps: int,
    lr: float = 2e-4,
    grad_clip: float = 100.0,
    progress: bool = True,
    kl: KLOptions | None = None,
    overshoot: int = 0,
    on_update: Callable[[int], None] | None = None,
) -> list[dict[str, float]]:
    """Train ``dynamics`` alone for ``steps`` updates on slices drawn from ``sample()`` (replay of
    any policy's data), its KL formed by ``kl`` (default: 1.5 free nats on the batch mean) and
    ``overshoot`` steps of open-loop reconstruction (:class:`DynamicsLoss`); returns each
    step's ``loss_dyn_kl`` / ``loss_dyn_reco`` / ``kl_dyn`` (and ``loss_dyn_overshoot``).
    ``on_update(n)`` is called after the n-th update (1-based)."""
    if not dynamics.trainable:
        raise ValueError("pretrain_dynamics needs a trainable (learned, not frozen) dynamics model")
    loss = DynamicsLoss(dynamics, kl=kl, overshoot=overshoot)
    params = list(dynamics.parameters())
    optimizer = torch.optim.Adam(params, lr=lr)
    history = []
    bar = tqdm(range(steps), desc="dynamics", disable=not progress)
    for step in bar:
        losses = loss(sample())
        clipped_step(optimizer, params, _sum_losses(losses), grad_clip)
        history.append(losses.detach())
        if on_update is not None:
            on_update(step + 1)
        if progress and step % 100 == 0:
            bar.set_postfix(loss=float(_sum_losses(losses)))
    if not history:
        return []
    stacked = torch.stack(history)
    columns = {k: v.tolist() for k, v in stacked.items()}
    return [{k: values[i] for k, values in columns.items()} for i in range(steps)]
