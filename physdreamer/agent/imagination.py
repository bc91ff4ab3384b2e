"""Latent imagination (paper §3 "Learning behaviors"): from posterior latents, roll the actor
through the dynamics prior (physics engine) and the environment prior (renderer).

One code path for every slot (learned, frozen, analytic) and for the single-RSSM baselines: the
world model's :meth:`~physdreamer.agent.world_model.WorldModel.imagine_step` does the wiring.
The loop allocates no TensorDict: it carries plain tensors, draws all its noise up front and
stacks the trajectory once at the end.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn

from physdreamer.agent.world_model import WorldModel


def imagination_start(
    start: TensorDictBase, world_model: WorldModel
) -> tuple[tuple[torch.Tensor, ...], torch.Tensor | None]:
    """What :meth:`WorldModel.imagine_step` starts from, for posterior latents ``start [N]``:
    the latent parts (the dynamics slot's through its ``imagine_start``) and the start's
    ``x_hat [N, X]`` (None without a dynamics slot)."""
    latent = world_model.latent_parts(start)
    dynamics = world_model.dynamics
    if dynamics is None:
        return latent, None
    x_hat = dynamics.decode(start.get(("dyn", "post_mean")), start.get(("dyn", "belief")))
    return (*latent[:2], *dynamics.imagine_start(*latent[2:])), x_hat


def imagine(
    start: TensorDictBase,
    actor: nn.Module,
    world_model: WorldModel,
    horizon: int,
) -> TensorDict:
    """Imagine ``horizon`` steps from each latent of ``start [N]`` (``("env" | "dyn", "state" |
    "belief")``, and ``("dyn", "post_mean")``, whose decoding is the start's ``x_hat``).
    The environment prior's state is a sample at every step (Dreamer).

    The actor reads stop-gradient features and samples (reparameterised), so gradients reach it
    only through the transitions, as in Dreamer v1. Returns a TensorDict ``[N, horizon]``:
    ``"feature" [N, H, F]`` of the latents after each action, ``"action" [N, H, A]``, the
    policy's ``"entropy" [N, H]`` where it acted, the standard-normal ``"noise" [N, H, A]`` its
    samples drew and, with a dynamics slot, ``"proprio" [N, H, X]`` (their ``x_hat``).
    """
    if horizon < 2:
        raise ValueError(f"horizon must be >= 2, got {horizon}")
    start = start.reshape(-1)
    latent, x_hat = imagination_start(start, world_model)
    num = start.batch_size[0]
    device = latent[0].device
    noise_shape = (horizon, num, world_model.env_rssm.state_dim)
    env_noise = torch.randn(noise_shape, device=device)
    action_noise = torch.randn(horizon, num, actor.action_dim, device=device)
    feature = world_model.parts_feature(latent)
    features, actions, entropies, x_hats = [], [], [], []
    for h in range(horizon):
        action, entropy = actor.sample_with_entropy(feature.detach(), action_noise[h])
        latent, x_hat = world_model.imagine_step(latent, x_hat, action, env_noise[h])
        feature = world_model.parts_feature(latent)
        features.append(feature)
        actions.append(action)
        entropies.append(entropy)
        x_hats.append(x_hat)
    out = TensorDict(
        feature=torch.stack(features, 1),
        action=torch.stack(actions, 1),
        entropy=torch.stack(entropies, 1),
        noise=action_noise.transpose(0, 1),
        batch_size=[num, horizon],
    )
    if world_model.dynamics is not None:
        out["proprio"] = torch.stack(x_hats, 1)
    return out
