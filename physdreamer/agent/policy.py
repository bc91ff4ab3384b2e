"""The acting policy: a TensorDict module that filters the world model's posteriors online from
(laser, proprio, previous action and proprio) and acts; and the env transform that carries its
recurrent keys.

Keys: reads ``laser``, ``proprio``, ``is_init`` (TorchRL ``InitTracker``) and the recurrent
TensorDict ``"recurrent"`` (``("env" | "dyn", "state" | "belief")``, ``"action"``, ``"proprio"``:
the previous ones); writes ``action`` and ``("next", "recurrent")``, which TorchRL's
``step_mdp`` moves to the root for the next step. The ``TensorDictPrimer`` of :func:`make_primer`
zeroes the recurrent keys at every reset (the env needs an ``InitTracker`` too); the policy also
re-initialises them where ``is_init`` is True, so a batch of envs with partial resets is handled
too.

With ``action_repeat`` k > 1 the policy decides every k env steps and holds its action in
between: the recurrent TensorDict also carries ``"phase"`` (env steps since the last decision,
0 at reset), and the filter and the actor run on the decision steps only, so the posteriors
advance at the agent's rate, as the replay stores them (``physdreamer.runs.collection.
agent_steps``).

With ``segment_prob`` > 0 the exploring policy mixes in temporally extended random actions
(ez-greedy, Dabney et al. 2021): at each decision outside a segment it starts, with that
probability, a segment of ``segment`` decisions holding one uniform random action instead of the
actor's; the recurrent TensorDict then also carries ``("explore", "action")`` and
``("explore", "left")`` (the segment's action and its decisions left, 0 at reset). The filter
reads the action taken, random or not.

With ``correlation`` ρ > 0 the exploring policy's sampling noise is temporally correlated: at
each decision the standard-normal noise of the actor's reparameterised sample is
``ρ n + sqrt(1 - ρ²) ε`` (an AR(1) process, a fresh draw at reset), so each action keeps the
policy's own distribution while its deviations from the mean persist for about ``1 / (1 - ρ)``
decisions (temporally correlated action noise, Eberhard et al. 2023); the recurrent TensorDict
then carries ``("explore", "noise")``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import TensorDictPrimer, Transform

from physdreamer.agent.models import TanhNormalActor
from physdreamer.agent.world_model import WorldModel

RECURRENT = "recurrent"
PHASE = ("phase",)  # env steps since the last decision (action_repeat > 1)
SEGMENT_ACTION = ("explore", "action")  # the random segment's held action (segment_prob > 0)
SEGMENT_LEFT = ("explore", "left")  # its decisions left, 0 outside a segment
NOISE = ("explore", "noise")  # the correlated sampling noise (correlation > 0)


def _recurrent_leaves(world_model: WorldModel) -> dict[tuple[str, ...], int]:
    initial = world_model.initial_recurrent(torch.Size([]))
    keys = (k if isinstance(k, tuple) else (k,) for k in initial.keys(True, True))
    return {key: initial.get(key).shape[-1] for key in keys}


def _control_leaves(world_model: WorldModel, action_repeat: int, segments: bool,
                    correlated: bool) -> dict[tuple[str, ...], int]:
    """The policy's own recurrent leaves (not the filter's): ``("phase",)`` when actions are
    held, the random segment's with ``segments``, the sampling noise's when ``correlated``."""
    leaves = {PHASE: 1} if action_repeat > 1 else {}
    if segments:
        leaves |= {SEGMENT_ACTION: world_model.action_dim, SEGMENT_LEFT: 1}
    if correlated:
        leaves |= {NOISE: world_model.action_dim}
    return leaves


def _leaves(world_model: WorldModel, action_repeat: int, segments: bool = False,
            correlated: bool = False) -> dict[tuple[str, ...], int]:
    """The recurrent leaves and their sizes: the filter's and the policy's own."""
    return _recurrent_leaves(world_model) | _control_leaves(
        world_model, action_repeat, segments, correlated
    )


class FilterPolicy(TensorDictModuleBase):
    """``td -> td`` with ``action`` in ``[-1, 1]^A`` (see module doc). ``explore``: sample the
    actor (with noise of ``correlation`` between decisions) and add ``N(0, noise^2)``, clipped,
    and mix in ``segment_prob``'s random segments of ``segment`` decisions; else the actor's
    mode. ``action_repeat``: env steps each decision is held. Runs without gradient."""

    def __init__(
        self,
        world_model: WorldModel,
        actor: TanhNormalActor,
        *,
        explore: bool,
        noise: float = 0.0,
        action_repeat: int = 1,
        segment_prob: float = 0.0,
        segment: int = 1,
        correlation: float = 0.0,
    ) -> None:
        super().__init__()
        self.world_model, self.actor, self.explore, self.noise = world_model, actor, explore, noise
        self.action_repeat, self.segment_prob, self.segment = action_repeat, segment_prob, segment
        self.correlation = correlation
        flags = (segment_prob > 0, correlation > 0)
        self._control = tuple(_control_leaves(world_model, action_repeat, *flags))
        leaves = [(RECURRENT, *key) for key in _leaves(world_model, action_repeat, *flags)]
        self.in_keys = ["laser", "proprio", "is_init", *leaves]
        self.out_keys = ["action", *(("next", *key) for key in leaves)]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        recurrent = tensordict.get(RECURRENT)
        control = recurrent.select(*self._control)
        held = recurrent.exclude(*self._control)
        is_init = tensordict.get("is_init")
        decide = (torch.ones_like(is_init) if self.action_repeat == 1
                  else (control.get(PHASE) == 0) | is_init)
        if self.action_repeat == 1 or decide.any():  # else hold the last decision; the filter waits
            noise = None
            if self.explore and self.correlation > 0:
                noise = self._correlated_noise(control, is_init, decide)
            latent = self._decide(held, tensordict, noise)
            if self.explore and self.segment_prob > 0:
                self._random_segments(latent, control, is_init, decide)
            if self.action_repeat > 1:
                latent = latent.where(decide.reshape(held.shape), held)
        else:
            latent = held
        if self.action_repeat > 1:
            phase = control.get(PHASE)
            control.set(PHASE, torch.where(decide, 1.0, phase + 1.0) % self.action_repeat)
        latent.update(control)
        tensordict.set("action", latent.get("action"))
        tensordict.set(("next", RECURRENT), latent)
        return tensordict

    def _correlated_noise(
        self, control: TensorDictBase, is_init: torch.Tensor, decide: torch.Tensor
    ) -> torch.Tensor:
        """This decision's standard-normal sampling noise ``[*B, A]`` (AR(1) in the decisions,
        fresh at reset); ``control``'s noise advances where the envs ``decide`` (in place)."""
        previous = control.get(NOISE)
        fresh = torch.randn_like(previous)
        rho = self.correlation
        noise = torch.where(is_init, fresh, rho * previous + (1.0 - rho * rho) ** 0.5 * fresh)
        control.set(NOISE, torch.where(decide, noise, previous))
        return noise

    def _decide(
        self, recurrent: TensorDictBase, tensordict: TensorDictBase,
        noise: torch.Tensor | None = None,
    ) -> TensorDictBase:
        """The filtered latent of this step, with the new ``action`` (exploring: the actor's
        sample from ``noise``, standard normal, if given) and this ``proprio``."""
        proprio = tensordict.get("proprio")
        latent = self.world_model.filter_step(
            recurrent, tensordict.get("laser"), proprio, tensordict.get("is_init")
        )
        feature = self.world_model.feature(latent)
        if self.explore:
            action = self.actor.sample(feature, noise)
            if self.noise > 0:
                action = (action + self.noise * torch.randn_like(action)).clamp(-1.0, 1.0)
        else:
            action = self.actor.mode(feature)
        latent.set("action", action)
        latent.set("proprio", proprio)
        return latent

    def _random_segments(
        self, latent: TensorDictBase, control: TensorDictBase, is_init: torch.Tensor,
        decide: torch.Tensor,
    ) -> None:
        """Where the envs ``decide [*B, 1]``: start a segment with ``segment_prob`` where none
        runs, and take the segment's action where one does (``latent``'s action and
        ``control``'s segment state, in place)."""
        left = torch.where(is_init, 0.0, control.get(SEGMENT_LEFT))
        action = latent.get("action")
        start = decide & (left <= 0) & (torch.rand_like(left) < self.segment_prob)
        held = torch.where(start, torch.rand_like(action) * 2.0 - 1.0, control.get(SEGMENT_ACTION))
        left = torch.where(start, float(self.segment), left)
        running = decide & (left > 0)
        latent.set("action", torch.where(running, held, action))
        control.set(SEGMENT_ACTION, held)
        control.set(SEGMENT_LEFT, left - running.float())


def make_primer(world_model: WorldModel, action_repeat: int = 1, segments: bool = False,
                correlated: bool = False) -> Transform:
    """``TensorDictPrimer`` of the recurrent keys (zeros at reset) for a TorchRL env, with the
    random segments' keys if ``segments`` and the correlated noise's if ``correlated``; the env
    also needs an ``InitTracker`` (before or after it) for ``is_init``."""
    leaves = _leaves(world_model, action_repeat, segments, correlated)
    specs = Composite({(RECURRENT, *key): Unbounded(shape=(size,)) for key, size in leaves.items()})
    return TensorDictPrimer(specs, default_value=0.0, expand_specs=True)
