"""Plain networks (they know nothing about tensordicts): the laser encoder and decoder, MLPs
and the actors (Dreamer v1's tanh-normal, DreamerV3's bounded normal). Sizes default to
docs/design.md §4 (the paper).

Shapes: ``*B`` is any batch shape, ``L`` the number of beams, ``F`` a feature size.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

CHANNEL_MULTIPLIERS = (1, 2, 3, 4, 8)  # 32-64-96-128-256 at depth 32


def mlp(in_dim: int, out_dim: int, layers: int, units: int) -> nn.Sequential:
    """``layers`` hidden ELU layers of ``units``, then a linear layer: ``[*B, in] -> [*B, out]``."""
    sizes = [in_dim] + [units] * layers
    modules: list[nn.Module] = []
    for size_in, size_out in zip(sizes[:-1], sizes[1:], strict=True):
        modules += [nn.Linear(size_in, size_out), nn.ELU()]
    modules.append(nn.Linear(sizes[-1], out_dim))
    return nn.Sequential(*modules)


#: encoder input channels (:class:`LaserEncoder`), by count
LASER_INPUTS = ("inverse", "both")


def inverse_range(laser: torch.Tensor, min_range: float) -> torch.Tensor:
    """The network's view of a scan (and the decoder's target): ``1 / r - 0.5``, ``r`` clamped at
    ``min_range`` so that a zero range cannot produce an infinity."""
    return laser.clamp_min(min_range).reciprocal() - 0.5


def _conv_lengths(n_beams: int, kernel: int, stride: int) -> list[int]:
    """Lengths through the conv stack: all 5 layers, or as many as a short scan allows."""
    lengths = [n_beams]
    while len(lengths) <= len(CHANNEL_MULTIPLIERS) and lengths[-1] >= kernel:
        lengths.append((lengths[-1] - kernel) // stride + 1)
    if len(lengths) == 1:
        raise ValueError(f"{n_beams} beams are too few for a conv layer of kernel {kernel}")
    return lengths


class LaserEncoder(nn.Module):
    """Conv1d encoder of a scan: ``laser [*B, L]`` (ranges, m) -> ``embed [*B, out_dim]``.

    5 layers, kernel 6, stride 2, channels ``depth * (1, 2, 3, 4, 8)``, ReLU (Dreamer v1's conv
    activation); 256 beams -> 256 x 4 = 1024 features at ``depth=32``. A scan too short for 5
    layers (e.g. 64 beams in a smoke test) keeps the first layers that fit. ``inputs``: the
    input channels, "inverse" (``1/r - 0.5``, the paper's, sharp near and nearly flat at 10 m)
    or "both" (that and ``r / max_range``, linear in the distance). ``angles [L]`` (rad, the
    beams' body-frame angles) given: the embedding ends with the nearest return's range
    ``r_min / max_range`` and direction ``(cos, sin)``, 3 features exact for a narrow nearest
    return (a peninsula's tip) that the strided convolutions blur.
    """

    def __init__(
        self,
        n_beams: int = 256,
        depth: int = 32,
        kernel: int = 6,
        stride: int = 2,
        min_range: float = 0.1,
        inputs: str = "inverse",
        max_range: float = 20.0,
        angles: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        if inputs not in LASER_INPUTS:
            raise ValueError(f"laser_input must be one of {list(LASER_INPUTS)}, got {inputs!r}")
        self.lengths = _conv_lengths(n_beams, kernel, stride)
        in_channels = LASER_INPUTS.index(inputs) + 1
        channels = [in_channels] + [depth * m for m in CHANNEL_MULTIPLIERS[: len(self.lengths) - 1]]
        self.n_beams, self.min_range, self.max_range = n_beams, min_range, max_range
        layers: list[nn.Module] = []
        for c_in, c_out in zip(channels[:-1], channels[1:], strict=True):
            layers += [nn.Conv1d(c_in, c_out, kernel, stride), nn.ReLU()]
        self.net = nn.Sequential(*layers)
        self.out_channels = channels[-1]
        self.out_dim = channels[-1] * self.lengths[-1]
        self.nearest = angles is not None
        if self.nearest:
            if angles.shape != (n_beams,):
                raise ValueError(f"angles must have shape ({n_beams},), got {tuple(angles.shape)}")
            directions = torch.stack([angles.cos(), angles.sin()], -1).float()
            self.register_buffer("directions", directions, persistent=False)
            self.out_dim += 3

    def forward(self, laser: torch.Tensor) -> torch.Tensor:
        batch = laser.shape[:-1]
        x = inverse_range(laser, self.min_range).reshape(-1, 1, self.n_beams)
        if self.net[0].in_channels == 2:
            x = torch.cat([x, laser.reshape(-1, 1, self.n_beams) / self.max_range], 1)
        embed = self.net(x).reshape(*batch, -1)
        if not self.nearest:
            return embed
        nearest, index = laser.min(-1, keepdim=True)
        return torch.cat([embed, nearest / self.max_range, self.directions[index.squeeze(-1)]], -1)


class LaserDecoder(nn.Module):
    """Mirror of :class:`LaserEncoder`: ``feature [*B, F]`` -> predicted ``1/r - 0.5`` ``[*B, L]``
    (the mean of a unit Gaussian). Transposed convs (ReLU) with the output paddings that restore
    the encoder's lengths exactly."""

    def __init__(
        self,
        feature_dim: int,
        n_beams: int = 256,
        depth: int = 32,
        kernel: int = 6,
        stride: int = 2,
    ) -> None:
        super().__init__()
        lengths = _conv_lengths(n_beams, kernel, stride)[::-1]
        channels = [depth * m for m in reversed(CHANNEL_MULTIPLIERS[: len(lengths) - 1])] + [1]
        self.n_beams, self.start_channels, self.start_length = n_beams, channels[0], lengths[0]
        self.project = nn.Linear(feature_dim, channels[0] * lengths[0])
        layers: list[nn.Module] = []
        for i, (c_in, c_out) in enumerate(zip(channels[:-1], channels[1:], strict=True)):
            padding = lengths[i + 1] - ((lengths[i] - 1) * stride + kernel)
            layers.append(nn.ConvTranspose1d(c_in, c_out, kernel, stride, output_padding=padding))
            if i < len(channels) - 2:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        batch = feature.shape[:-1]
        x = self.project(feature).reshape(-1, self.start_channels, self.start_length)
        return self.net(x).reshape(*batch, self.n_beams)


class _GaussianActor(nn.Module):
    """Shared sampling of the actors: ``forward`` gives ``(mean, std)``, ``_draw`` turns them
    and standard-normal ``noise`` into ``(action, entropy)``."""

    action_dim: int

    def _draw(
        self, mean: torch.Tensor, std: torch.Tensor, noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def squash_input(self, feature: torch.Tensor) -> torch.Tensor:
        """The mean before the squashing ``tanh`` ``[*B, A]``: where it is large the mode sits
        at a bound and the gradient through ``tanh`` vanishes."""
        raise NotImplementedError

    def sample(self, feature: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Reparameterised sample ``[*B, A]``; ``noise`` (standard normal, ``[*B, A]``) if given."""
        return self.sample_with_entropy(feature, noise)[0]

    def sample_with_entropy(
        self, feature: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A sample ``[*B, A]`` and the policy's entropy (or its estimate) ``[*B]``."""
        mean, std = self(feature)
        return self._draw(mean, std, torch.randn_like(mean) if noise is None else noise)

    def score_log_prob(self, feature: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """``log pi`` ``[*B]`` (up to a constant) of the sample that ``noise [*B, A]`` drew, as a
        function of the actor's parameters only: the Gaussian's log-density at its fixed
        pre-squash sample. Its gradient is the score function (REINFORCE); the squashing's
        Jacobian at a fixed sample does not depend on the parameters."""
        mean, std = self(feature)
        sample = (mean + std * noise).detach()
        return (-0.5 * ((sample - mean) / std).square() - std.log()).sum(-1)


class TanhNormalActor(_GaussianActor):
    """Dreamer v1 action model: ``feature [*B, F]`` -> an action in ``[-1, 1]^A``.

    Pre-tanh Normal with ``mean = 5 tanh(m / 5)`` and ``std = softplus(s + softplus^-1(init_std))
    + min_std``; a sample is ``tanh(mean + std * eps)`` (reparameterised), the mode is taken as
    ``tanh(mean)``.
    """

    def __init__(
        self,
        feature_dim: int,
        action_dim: int,
        layers: int = 4,
        units: int = 400,
        init_std: float = 5.0,
        min_std: float = 1e-4,
        mean_scale: float = 5.0,
    ) -> None:
        super().__init__()
        if init_std <= 0:
            raise ValueError(f"init_std must be > 0, got {init_std}")
        self.net = mlp(feature_dim, 2 * action_dim, layers, units)
        self.action_dim, self.min_std, self.mean_scale = action_dim, min_std, mean_scale
        self.raw_init_std = math.log(math.expm1(init_std))

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Pre-tanh ``(mean, std)``, each ``[*B, A]``."""
        mean, std = self.net(feature).chunk(2, dim=-1)
        mean = self.mean_scale * torch.tanh(mean / self.mean_scale)
        return mean, F.softplus(std + self.raw_init_std) + self.min_std

    def _draw(
        self, mean: torch.Tensor, std: torch.Tensor, noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``tanh`` of the pre-tanh sample; the entropy is a one-sample estimate: the pre-tanh
        Normal's plus ``log |d tanh|`` at the sample."""
        action = torch.tanh(mean + std * noise)
        log_det = torch.log1p(-action.square() + 1e-6)
        return action, (std.log() + _NORMAL_ENTROPY + log_det).sum(-1)

    def mode(self, feature: torch.Tensor) -> torch.Tensor:
        """Deterministic action ``tanh(mean)`` ``[*B, A]``."""
        return torch.tanh(self(feature)[0])

    def squash_input(self, feature: torch.Tensor) -> torch.Tensor:
        return self(feature)[0]


class BoundedNormalActor(_GaussianActor):
    """DreamerV3's continuous actor: ``feature [*B, F]`` -> ``Normal(tanh(m), s)`` with
    ``s = (max_std - min_std) sigmoid(x + 2) + min_std`` in ``[min_std, max_std]``; the output
    layer starts at ``0.01`` of its default scale and zero bias (mean ~ 0, std ~ 0.9 at init).

    A sample is not squashed: it is divided by ``stop_grad(max(1, |a|))``, so it lies in
    ``[-1, 1]`` while its gradient keeps the unsquashed slope (DreamerV3 scales the RSSM's
    action input this way); the mode is ``tanh(m)``.
    """

    def __init__(
        self,
        feature_dim: int,
        action_dim: int,
        layers: int = 4,
        units: int = 400,
        min_std: float = 0.1,
        max_std: float = 1.0,
    ) -> None:
        super().__init__()
        if not 0 < min_std < max_std:
            raise ValueError(f"need 0 < min_std < max_std, got {min_std}, {max_std}")
        self.net = mlp(feature_dim, 2 * action_dim, layers, units)
        with torch.no_grad():
            self.net[-1].weight.mul_(0.01)
            self.net[-1].bias.zero_()
        self.action_dim, self.min_std, self.max_std = action_dim, min_std, max_std

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean, std)``, each ``[*B, A]``."""
        mean, std = self.net(feature).chunk(2, dim=-1)
        std = (self.max_std - self.min_std) * torch.sigmoid(std + 2.0) + self.min_std
        return torch.tanh(mean), std

    def _draw(
        self, mean: torch.Tensor, std: torch.Tensor, noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The sample scaled back into ``[-1, 1]`` (see class doc) and the Normal's entropy."""
        action = mean + std * noise
        action = action / action.detach().abs().clamp_min(1.0)
        return action, (std.log() + _NORMAL_ENTROPY).sum(-1)

    def mode(self, feature: torch.Tensor) -> torch.Tensor:
        """Deterministic action ``tanh(m)`` ``[*B, A]``."""
        return self(feature)[0]

    def squash_input(self, feature: torch.Tensor) -> torch.Tensor:
        return self.net(feature)[..., : self.action_dim]


_NORMAL_ENTROPY = 0.5 * math.log(2 * math.pi * math.e)
ACTORS = ("tanh_normal", "bounded_normal")


def make_actor(
    kind: str, feature_dim: int, action_dim: int, layers: int, units: int, init_std: float
) -> TanhNormalActor | BoundedNormalActor:
    """The actor ``kind`` (one of :data:`ACTORS`); ``init_std`` is the tanh-normal's only."""
    if kind == "tanh_normal":
        return TanhNormalActor(feature_dim, action_dim, layers, units, init_std)
    if kind == "bounded_normal":
        return BoundedNormalActor(feature_dim, action_dim, layers, units)
    raise ValueError(f"actor must be one of {list(ACTORS)}, got {kind!r}")
