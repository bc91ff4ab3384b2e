"""The dynamics slot: one small surface, three implementations (learned, frozen, analytic).

A dynamics model owns the robot's physical latent state ``S_dyn = (state, belief)``:
``state`` is the stochastic (or, for the analytic model, physical) part of size ``state_dim``,
``belief`` the deterministic (or actuator) part of size ``belief_dim``. Shapes below use ``*B``
for any batch shape; ``A`` = action dim (2), ``X`` = proprio dim (3: u, v, r).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch
from torch import nn

from physdreamer.agent.rssm import filter_sequence


class DynamicsModel(nn.Module, ABC):
    """Interface of the dynamics slot (docs/design.md §4)."""

    state_dim: int
    belief_dim: int
    #: whether the world-model learner may update it (False for frozen and analytic)
    trainable: bool = False

    @property
    def feature_dim(self) -> int:
        """Size of what the actor, value and reward read of ``S_dyn`` (:meth:`feature_parts`)."""
        return self.state_dim + self.belief_dim

    def feature_parts(
        self, state: torch.Tensor, belief: torch.Tensor
    ) -> tuple[torch.Tensor, ...]:
        """The parts of ``S_dyn`` that are features (concatenated by the world model, after
        ``S_env``): all of it, ``(state, belief)``. A slot whose latent carries what the agent
        must not read (the randomised slot's drawn parameters) leaves it out here."""
        return state, belief

    def imagine_start(
        self, state: torch.Tensor, belief: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The latent an imagined trajectory starts from, given a filtered one ``[*B, ...]``:
        the same (the randomised slot draws its per-trajectory parameters here)."""
        return state, belief

    def filter(
        self, x: torch.Tensor, actions: torch.Tensor, keep: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Filter over a replay slice: ``x [B, K, X]`` the observed proprio, ``actions
        [B, K, A]`` what the prior step for ``k`` consumes (``a_{k-1}``), ``keep [B, K]``.
        Returns :data:`~physdreamer.agent.rssm.SEQUENCE_KEYS` -> ``[B, K, ...]``; here step by
        step (:func:`~physdreamer.agent.rssm.filter_sequence`), a slot may batch it."""
        return filter_sequence(self, x, actions, keep)

    def initial(self, batch_shape: torch.Size, device: torch.device | None = None):
        """Zero latent ``(state [*B, state_dim], belief [*B, belief_dim])``."""
        zeros = torch.zeros(*batch_shape, self.state_dim + self.belief_dim, device=device)
        return zeros[..., : self.state_dim], zeros[..., self.state_dim :]

    @abstractmethod
    def prior_step(
        self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """One control step of the transition: ``(state, belief, action [*B, A])`` ->
        ``(prior_mean, prior_std, next_state, next_belief)``; means/stds ``[*B, state_dim]``."""

    @abstractmethod
    def posterior_step(
        self, belief: torch.Tensor, x: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Correct with the observed proprio ``x [*B, X]``: ``(belief, x)`` ->
        ``(post_mean, post_std, state)``."""

    @abstractmethod
    def decode(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        """Predicted proprio ``x_hat [*B, X]`` (the mean, never a sample)."""

