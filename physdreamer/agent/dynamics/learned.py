"""The learned dynamics slot: an RSSM over the proprio ``x`` driven by the action, with a decoder
``x_hat = MLP(S_dyn)``; and its frozen variant, loaded from a checkpoint it wrote."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from physdreamer.agent.dynamics.base import DynamicsModel
from physdreamer.agent.models import mlp
from physdreamer.agent.rssm import RSSM

CHECKPOINT_KIND = "learned_dynamics"


class LearnedDynamics(DynamicsModel):
    """Dynamics RSSM (docs/design.md §4): posterior corrects with the raw ``x [*B, X]``, the
    transition
    consumes the action ``[*B, A]``; ``decode`` is ``MLP(decoder_layers x decoder_units)``, read
    as the mean of a Gaussian of std ``proprio_std`` (v1: 1) in the reconstruction loss.
    ``state_dim = stoch``, ``belief_dim = deter``."""

    def __init__(
        self,
        proprio_dim: int = 3,
        action_dim: int = 2,
        stoch: int = 5,
        deter: int = 50,
        hidden: int = 50,
        decoder_layers: int = 1,
        decoder_units: int = 60,
        min_std: float = 0.1,
        proprio_std: float = 1.0,
    ) -> None:
        super().__init__()
        if not proprio_std > 0:
            raise ValueError(f"need proprio_std > 0, got {proprio_std}")
        self.config = dict(
            proprio_dim=proprio_dim,
            action_dim=action_dim,
            stoch=stoch,
            deter=deter,
            hidden=hidden,
            decoder_layers=decoder_layers,
            decoder_units=decoder_units,
            min_std=min_std,
            proprio_std=proprio_std,
        )
        self.proprio_std = proprio_std
        self.rssm = RSSM(proprio_dim, action_dim, stoch, deter, hidden, min_std)
        self.decoder = mlp(stoch + deter, proprio_dim, decoder_layers, decoder_units)
        self.state_dim, self.belief_dim = stoch, deter
        self.trainable = True

    def prior_step(self, state, belief, action):
        return self.rssm.prior_step(state, belief, action)

    def posterior_step(self, belief, x):
        return self.rssm.posterior_step(belief, x)

    def decode(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        return self.decoder(torch.cat([state, belief], -1))

    def filter(
        self, x: torch.Tensor, actions: torch.Tensor, keep: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """The filter with the sequence's projections batched (:meth:`RSSM.observe`)."""
        return self.rssm.observe(x, actions, keep)

    def observe(
        self, x: torch.Tensor, actions: torch.Tensor, keep: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Filter ``x [B, K, X]`` with the previous actions ``[B, K, A]`` (:meth:`filter`);
        adds ``x_hat [B, K, X]`` decoded from the posteriors."""
        out = self.filter(x, actions, keep)
        out["x_hat"] = self.decode(out["state"], out["belief"])
        return out

    def freeze(self) -> LearnedDynamics:
        """In place: no parameter requires grad, ``trainable = False``, eval mode."""
        self.requires_grad_(False)
        self.trainable = False
        return self.eval()


def save_dynamics(
    dynamics: LearnedDynamics, path: str | os.PathLike, robot: str, action_repeat: int = 1
) -> None:
    """Write ``{"kind", "robot", "action_repeat", "config", "state_dict"}`` atomically (temp
    file + rename); ``action_repeat``: the env steps of one of its steps (its data's)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "kind": CHECKPOINT_KIND,
        "robot": robot,
        "action_repeat": action_repeat,
        "config": dict(dynamics.config),
        "state_dict": dynamics.state_dict(),
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_frozen_dynamics(
    checkpoint: str | os.PathLike, robot: str | None = None, action_repeat: int | None = None
) -> LearnedDynamics:
    """The frozen slot: a :class:`LearnedDynamics` from ``checkpoint`` (written by
    :func:`save_dynamics`), frozen. ``robot`` and ``action_repeat``, if given, must match the
    checkpoint's (a checkpoint without an action repeat was trained on every env step).

    Raises FileNotFoundError for a missing file, ValueError for anything that does not match."""
    path = Path(checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"dynamics checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise ValueError(f"{path} is not a readable dynamics checkpoint: {error}") from error
    if not isinstance(payload, dict) or payload.get("kind") != CHECKPOINT_KIND:
        kind = payload.get("kind") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(f"{path} is not a learned-dynamics checkpoint (kind={kind!r})")
    if robot is not None and payload.get("robot") != robot:
        raise ValueError(
            f"dynamics checkpoint {path} is for robot {payload.get('robot')!r}, not {robot!r}"
        )
    trained_repeat = payload.get("action_repeat", 1)
    if action_repeat is not None and trained_repeat != action_repeat:
        raise ValueError(
            f"dynamics checkpoint {path} steps {trained_repeat} env steps at a time, the agent "
            f"{action_repeat} (agent.model.action_repeat): pretrain it with the agent's repeat"
        )
    try:
        dynamics = LearnedDynamics(**payload["config"])
        dynamics.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, RuntimeError) as error:
        raise ValueError(
            f"dynamics checkpoint {path} does not match LearnedDynamics: {error}"
        ) from error
    return dynamics.freeze()
