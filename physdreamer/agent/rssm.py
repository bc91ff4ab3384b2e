"""The recurrent state-space model (Dreamer v1), one class for both of PhysDreamer's RSSMs, and
the scan that filters any state-space model over a sequence.

A latent is ``(state, belief)``: ``state`` the stochastic part (``stoch``), ``belief`` the GRU
state (``deter``). One filter step ``k`` is a *prior step* (transition) with the input ``u_{k-1}``
followed by a *posterior step* (correction) with the embedding ``e_k``:

    belief_k = GRU(ELU(W [state_{k-1}, u_{k-1}]), belief_{k-1})
    prior_k  = N(mean, softplus(std) + min_std)  from MLP(belief_k)
    post_k   = N(mean, softplus(std) + min_std)  from MLP([belief_k, e_k]);  state_k ~ post_k

Environment RSSM: ``e`` = laser embedding, ``u`` = proprio ``x`` (or the action for the Dreamer
baseline). Dynamics RSSM: ``e`` = raw ``x``, ``u`` = action (see ``dynamics/learned.py``).
Sequences are batch-first ``[B, K, ...]``; ``keep [B, K]`` is False where a step starts from the
initial latent (zero for an RSSM) and a zero input (slice start, episode start).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import torch
import torch.nn.functional as F
from torch import nn

#: keys of a filtered sequence, each ``[B, K, stoch]`` (``belief``: ``[B, K, deter]``)
SEQUENCE_KEYS = ("prior_mean", "prior_std", "post_mean", "post_std", "state", "belief")


class StateSpaceModel(Protocol):
    """What :func:`filter_sequence` needs: the dynamics-slot surface (``dynamics/base.py``)."""

    def initial(self, batch_shape: torch.Size, device: torch.device | None = None): ...

    def prior_step(self, state, belief, inp): ...

    def posterior_step(self, belief, embed): ...


def _masked_inputs(inputs: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    return inputs * keep.unsqueeze(-1)


def scan(
    step: Callable[..., tuple[tuple[torch.Tensor, ...], tuple[torch.Tensor, ...]]],
    initial: tuple[torch.Tensor, ...],
    sequences: Sequence[torch.Tensor],
    keep: torch.Tensor,
) -> list[torch.Tensor]:
    """Run ``carry, out = step(carry, *xs_k)`` over ``k`` from ``initial``, to which the carry is
    reset where ``keep`` is False. ``sequences``: ``[B, K, ...]``; ``keep``: ``[B, K]`` bool;
    returns each output stacked ``[B, K, ...]``."""
    steps = zip(*(s.unbind(1) for s in sequences), strict=True)
    outputs, carry = [], initial
    for keep_k, xs in zip(keep.unsqueeze(-1).unbind(1), steps, strict=True):
        carry = tuple(torch.where(keep_k, c, c0) for c, c0 in zip(carry, initial, strict=True))
        carry, out = step(carry, *xs)
        outputs.append(out)
    return [torch.stack(seq, 1) for seq in zip(*outputs, strict=True)]


def filter_sequence(
    model: StateSpaceModel, embeds: torch.Tensor, inputs: torch.Tensor, keep: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Filter any model with the dynamics-slot surface: ``embeds [B, K, E]`` (what the posterior
    step corrects with), ``inputs [B, K, I]`` (what the prior step for ``k`` consumes, i.e.
    ``u_{k-1}``), ``keep [B, K]``. Returns :data:`SEQUENCE_KEYS` -> ``[B, K, ...]``."""

    def step(carry, inp, embed):
        prior_mean, prior_std, _, belief = model.prior_step(*carry, inp)
        post_mean, post_std, state = model.posterior_step(belief, embed)
        return (state, belief), (prior_mean, prior_std, post_mean, post_std, state, belief)

    initial = model.initial(keep.shape[:1], device=embeds.device)
    outs = scan(step, initial, (_masked_inputs(inputs, keep), embeds), keep)
    return dict(zip(SEQUENCE_KEYS, outs, strict=True))


def open_loop_windows(
    state: torch.Tensor, belief: torch.Tensor, inputs: torch.Tensor, keep: torch.Tensor,
    steps: int, stride: int = 1,
) -> tuple[torch.Tensor, ...]:
    """Open-loop windows over a filtered slice: ``state``/``belief`` ``[B, K, ...]`` the latents,
    ``inputs [B, K, I]`` what the prior step for ``k`` consumes (``u_{k-1}``), ``keep [B, K]``.
    Windows start at the latents ``k = 0, stride, .. <= K - 1 - steps`` and cover ``k + 1 ..
    k + steps``. Returns the start ``state``/``belief`` ``[B * S, ...]`` (``S`` windows), their
    inputs ``[B * S, steps, I]`` and ``valid`` (no episode start in the window) ``[B, S, steps]``.
    """
    batch, length = keep.shape
    if length - steps < 1:
        raise ValueError(f"cannot roll {steps} steps open loop in a slice of {length - 1}")
    windows = inputs[:, 1:].unfold(1, steps, stride).movedim(-1, 2)
    starts = windows.shape[1]
    first = slice(0, (starts - 1) * stride + 1, stride)
    valid = keep[:, 1:].unfold(1, steps, stride).to(torch.int8).cumprod(-1).bool()
    return (
        state[:, first].reshape(batch * starts, -1),
        belief[:, first].reshape(batch * starts, -1),
        windows.reshape(batch * starts, steps, -1),
        valid,
    )


def roll_prior(
    model: StateSpaceModel, state: torch.Tensor, belief: torch.Tensor, inputs: torch.Tensor,
    sample: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The prior of ``model`` rolled open loop from ``(state, belief) [N, ...]`` through
    ``inputs [N, H, I]``; each state a sample, or (``sample=False``) the prior's mean. Returns
    the states ``[N, H, stoch]`` and beliefs ``[N, H, deter]`` of the ``H`` steps."""
    states, beliefs = [], []
    for inp in inputs.unbind(1):
        mean, _, state, belief = model.prior_step(state, belief, inp)
        state = state if sample else mean
        states.append(state)
        beliefs.append(belief)
    return torch.stack(states, 1), torch.stack(beliefs, 1)


def _gru(cell: nn.GRUCell, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """``nn.GRUCell`` over any leading batch shape."""
    return cell(x.reshape(-1, x.shape[-1]), h.reshape(-1, h.shape[-1])).reshape(h.shape)


class RSSM(nn.Module):
    """Dreamer v1 RSSM cell. ``embed_dim``: size of what the posterior corrects with;
    ``input_dim``: size of the transition input; ``stoch``/``deter``/``hidden``: latent sizes.

    The first layers of the transition and of the posterior are split into a latent part and an
    input part (``W [a, b] = W_a a + W_b b``): :meth:`observe` projects a whole sequence of
    inputs and embeddings in one matmul each and computes the priors after the scan, since
    filtering never feeds a prior sample forward.
    """

    def __init__(
        self,
        embed_dim: int,
        input_dim: int,
        stoch: int = 30,
        deter: int = 300,
        hidden: int = 300,
        min_std: float = 0.1,
    ) -> None:
        super().__init__()
        self.state_dim, self.belief_dim, self.min_std = stoch, deter, min_std
        self.state_to_hidden = nn.Linear(stoch, hidden)
        self.input_to_hidden = nn.Linear(input_dim, hidden, bias=False)
        self.cell = nn.GRUCell(hidden, deter)
        self.prior_head = nn.Sequential(
            nn.Linear(deter, hidden), nn.ELU(), nn.Linear(hidden, 2 * stoch)
        )
        self.belief_to_hidden = nn.Linear(deter, hidden)
        self.embed_to_hidden = nn.Linear(embed_dim, hidden, bias=False)
        self.posterior_head = nn.Linear(hidden, 2 * stoch)

    @property
    def feature_dim(self) -> int:
        return self.state_dim + self.belief_dim

    def initial(self, batch_shape: torch.Size, device: torch.device | None = None):
        """Zero latent ``(state [*B, stoch], belief [*B, deter])``."""
        zeros = torch.zeros(*batch_shape, self.feature_dim, device=device)
        return zeros[..., : self.state_dim], zeros[..., self.state_dim :]

    def _stats(self, raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, std = raw.chunk(2, dim=-1)
        return mean, F.softplus(std) + self.min_std

    def _transition(self, state, belief, projected_input):
        return _gru(self.cell, F.elu(self.state_to_hidden(state) + projected_input), belief)

    def _posterior(self, belief, projected_embed):
        return self._stats(
            self.posterior_head(F.elu(self.belief_to_hidden(belief) + projected_embed))
        )

    def prior_stats(self, belief: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``belief [*B, deter]`` -> prior ``(mean, std)`` ``[*B, stoch]``."""
        return self._stats(self.prior_head(belief))

    def prior_step(
        self,
        state: torch.Tensor,
        belief: torch.Tensor,
        inp: torch.Tensor,
        noise: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(state, belief, inp [*B, I])`` -> ``(prior_mean, prior_std, next_state (sample),
        next_belief)``; ``noise`` = the standard-normal draw ``[*B, stoch]`` if given."""
        belief = self._transition(state, belief, self.input_to_hidden(inp))
        mean, std = self.prior_stats(belief)
        noise = torch.randn_like(mean) if noise is None else noise
        return mean, std, mean + std * noise, belief

    def posterior_step(
        self, belief: torch.Tensor, embed: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(belief, embed [*B, E])`` -> ``(post_mean, post_std, state (sample))``."""
        mean, std = self._posterior(belief, self.embed_to_hidden(embed))
        noise = torch.randn_like(mean) if noise is None else noise
        return mean, std, mean + std * noise

    def observe(
        self,
        embeds: torch.Tensor,
        inputs: torch.Tensor,
        keep: torch.Tensor,
        noise: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Filter a sequence, same result as :func:`filter_sequence` on this model (given the
        same posterior ``noise [B, K, stoch]``); returns :data:`SEQUENCE_KEYS` ->
        ``[B, K, ...]``."""
        batch, steps = keep.shape
        if noise is None:
            noise = torch.randn(batch, steps, self.state_dim, device=embeds.device)
        projected_inputs = self.input_to_hidden(_masked_inputs(inputs, keep))
        projected_embeds = self.embed_to_hidden(embeds)

        def step(carry, projected_input, projected_embed, noise_k):
            belief = self._transition(*carry, projected_input)
            mean, std = self._posterior(belief, projected_embed)
            state = mean + std * noise_k
            return (state, belief), (mean, std, state, belief)

        carry = self.initial(torch.Size([batch]), device=embeds.device)
        post_mean, post_std, state, belief = scan(
            step, carry, (projected_inputs, projected_embeds, noise), keep
        )
        prior_mean, prior_std = self.prior_stats(belief)
        outs = (prior_mean, prior_std, post_mean, post_std, state, belief)
        return dict(zip(SEQUENCE_KEYS, outs, strict=True))
