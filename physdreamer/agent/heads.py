"""Scalar output heads (reward, value) whose likelihood is a config choice, behind one surface:
``raw = head(feature)``, ``head.predict(raw)`` (the mean, ``[*B, 1]``) and ``head.nll(raw,
target)`` (``[*B]``, ``target [*B, 1]``). The actor and the value loss share one forward pass.

* ``mse``: Dreamer v1's unit Gaussian (``nll = 0.5 (y - y_hat)^2``), the raw output is the mean.
* ``symlog``: the same in symlog space (DreamerV3's ``symlog_mse``): robust to large returns.
* ``twohot``: DreamerV3's categorical over ``symexp(linspace(-20, 20, bins))`` with a two-hot
  target; zero-initialised output, so it predicts 0 at first and its gradient does not scale
  with the target's magnitude.
* ``twohot_linear``: the same over ``linspace(0, 30, bins)``, for a target in metres such as the
  distance to the shore: 0.12 m between bins, where the symexp bins are 1.7 m apart at 10 m.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from physdreamer.agent.models import mlp

HEADS = ("mse", "symlog", "twohot", "twohot_linear")


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(x.abs())


class MSEHead(nn.Module):
    """Unit-Gaussian mean: ``feature [*B, F]`` -> raw ``[*B, 1]``."""

    def __init__(self, in_dim: int, layers: int, units: int, out_dim: int = 1) -> None:
        super().__init__()
        self.net = mlp(in_dim, out_dim, layers, units)

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        """Always in fp32, also under bf16 autocast: a value or distance read from bf16 logits
        would be off by up to ~0.5 % of itself."""
        with torch.autocast(feature.device.type, enabled=False):
            return self.net(feature.float())

    def predict(self, raw: torch.Tensor) -> torch.Tensor:
        return raw

    def nll(self, raw: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return 0.5 * (raw - target).square().sum(-1)


class SymlogHead(MSEHead):
    """Unit Gaussian on ``symlog(y)``; predicts ``symexp(raw)``."""

    def predict(self, raw: torch.Tensor) -> torch.Tensor:
        return symexp(raw)

    def nll(self, raw: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return 0.5 * (raw - symlog(target)).square().sum(-1)


class TwoHotHead(MSEHead):
    """Categorical over ``bins`` symexp-spaced values; raw = logits ``[*B, bins]``."""

    def __init__(self, in_dim: int, layers: int, units: int, bins: int = 255) -> None:
        if bins < 3 or bins % 2 == 0:
            raise ValueError(f"bins must be odd and >= 3 (symmetric around 0), got {bins}")
        super().__init__(in_dim, layers, units, out_dim=bins)
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)
        self.register_buffer("bins", self.bin_values(bins))

    @staticmethod
    def bin_values(bins: int) -> torch.Tensor:
        return symexp(torch.linspace(-20.0, 20.0, bins))

    def predict(self, raw: torch.Tensor) -> torch.Tensor:
        """The expected bin value; mirrored bins are added pairwise first, so that equal
        probabilities on ``+b`` and ``-b`` (e.g. at init, with ``b`` up to ``e^20``) cancel
        exactly in float32."""
        weighted = raw.softmax(-1) * self.bins
        half = len(self.bins) // 2
        pairs = weighted[..., :half].flip(-1) + weighted[..., -half:]
        return pairs.sum(-1, keepdim=True) + weighted[..., half : len(self.bins) - half].sum(
            -1, keepdim=True
        )

    def nll(self, raw: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        target = target.squeeze(-1).clamp(self.bins[0], self.bins[-1]).contiguous()
        above = torch.bucketize(target, self.bins).clamp(1, len(self.bins) - 1)
        below = above - 1
        low, high = self.bins[below], self.bins[above]
        weight_high = ((target - low) / (high - low)).clamp(0.0, 1.0)
        log_probs = F.log_softmax(raw, -1)
        picked = log_probs.gather(-1, torch.stack([below, above], -1))
        weights = torch.stack([1.0 - weight_high, weight_high], -1)
        return -(picked * weights).sum(-1)


class LinearTwoHotHead(TwoHotHead):
    """:class:`TwoHotHead` over evenly spaced bins on [0, 30] (targets outside are clamped)."""

    @staticmethod
    def bin_values(bins: int) -> torch.Tensor:
        return torch.linspace(0.0, 30.0, bins)


def make_head(kind: str, in_dim: int, layers: int, units: int) -> MSEHead:
    """The head ``kind`` (one of :data:`HEADS`)."""
    classes = {
        "mse": MSEHead,
        "symlog": SymlogHead,
        "twohot": TwoHotHead,
        "twohot_linear": LinearTwoHotHead,
    }
    if kind not in classes:
        raise ValueError(f"head must be one of {list(HEADS)}, got {kind!r}")
    return classes[kind](in_dim, layers, units)
