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


def _recurrent_leaves(world_model: WorldModel) -> dict[tuple[str, ...], int]:
    initial = world_model.initial_recurrent(torch.Size([]))
    keys = (k if isinstance(k, tuple) else (k,) for k in initial.keys(True, True))
    return {key: initial.get(key).shape[-1] for key in keys}


def _leaves(world_model: WorldModel, action_repeat: int) -> dict[tuple[str, ...], int]:
    """The recurrent leaves and their sizes, with ``("phase",)`` when actions are held."""
    leaves = _recurrent_leaves(world_model)
    return leaves | {PHASE: 1} if action_repeat > 1 else leaves


class FilterPolicy(TensorDictModuleBase):
    """``td -> td`` with ``action`` in ``[-1, 1]^A`` (see module doc). ``explore``: sample the
    actor and add ``N(0, noise^2)``, clipped; else the actor's mode. ``action_repeat``: env
    steps each decision is held. Runs without gradient."""

    def __init__(
        self,
        world_model: WorldModel,
        actor: TanhNormalActor,
        *,
        explore: bool,
        noise: float = 0.0,
        action_repeat: int = 1,
    ) -> None:
        super().__init__()
        self.world_model, self.actor, self.explore, self.noise = world_model, actor, explore, noise
        self.action_repeat = action_repeat
        leaves = [(RECURRENT, *key) for key in _leaves(world_model, action_repeat)]
        self.in_keys = ["laser", "proprio", "is_init", *leaves]
        self.out_keys = ["action", *(("next", *key) for key in leaves)]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        recurrent = tensordict.get(RECURRENT)
        if self.action_repeat == 1:
            latent = self._decide(recurrent, tensordict)
        else:
            phase = recurrent.get(PHASE)
            decide = (phase == 0) | tensordict.get("is_init")
            held = recurrent.exclude(PHASE)
            if decide.any():  # else hold the last decision; the filter waits
                latent = self._decide(held, tensordict).where(decide.reshape(held.shape), held)
            else:
                latent = held
            latent.set(PHASE, torch.where(decide, 1.0, phase + 1.0) % self.action_repeat)
        tensordict.set("action", latent.get("action"))
        tensordict.set(("next", RECURRENT), latent)
        return tensordict

    def _decide(self, recurrent: TensorDictBase, tensordict: TensorDictBase) -> TensorDictBase:
        """The filtered latent of this step, with the new ``action`` and this ``proprio``."""
        proprio = tensordict.get("proprio")
        latent = self.world_model.filter_step(
            recurrent, tensordict.get("laser"), proprio, tensordict.get("is_init")
        )
        feature = self.world_model.feature(latent)
        if self.explore:
            action = self.actor.sample(feature)
            if self.noise > 0:
                action = (action + self.noise * torch.randn_like(action)).clamp(-1.0, 1.0)
        else:
            action = self.actor.mode(feature)
        latent.set("action", action)
        latent.set("proprio", proprio)
        return latent


def make_primer(world_model: WorldModel, action_repeat: int = 1) -> Transform:
    """``TensorDictPrimer`` of the recurrent keys (zeros at reset) for a TorchRL env; the env
    also needs an ``InitTracker`` (before or after it) for ``is_init``."""
    specs = Composite(
        {
            (RECURRENT, *key): Unbounded(shape=(size,))
            for key, size in _leaves(world_model, action_repeat).items()
        }
    )
    return TensorDictPrimer(specs, default_value=0.0, expand_specs=True)
