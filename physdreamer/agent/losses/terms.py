"""The terms the objectives share: Gaussian KL and NLL (sigma = 1, constant dropped: ``nll =
0.5 |y - y_hat|^2`` summed over feature dims), the free-nats KL options, lambda-returns,
DreamerV3's percentile return scale, holding modules out of a graph, and the batch checks."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn


def gaussian_kl(
    post_mean: torch.Tensor,
    post_std: torch.Tensor,
    prior_mean: torch.Tensor,
    prior_std: torch.Tensor,
) -> torch.Tensor:
    """KL(post || prior) of diagonal Gaussians, summed over the last dim: ``[*B, D] -> [*B]``;
    in fp32 also for bf16 inputs (from autocast)."""
    post_mean, post_std, prior_mean, prior_std = (
        t.float() for t in (post_mean, post_std, prior_mean, prior_std)
    )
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


def check_finite(td: TensorDictBase, keys: list | None = None) -> None:
    """Raise ``ValueError`` naming the first floating-point entry of ``td`` (or of ``keys``)
    with NaN or ±inf.

    One host sync when everything is finite (the usual case).
    """
    items = ((k, td.get(k)) for k in keys) if keys is not None else td.items(True, True)
    keys, values = [], []
    for key, value in items:
        if isinstance(value, torch.Tensor) and value.is_floating_point():
            keys.append(key)
            values.append(value)
    if not values:
        return
    finite = torch.stack([torch.isfinite(v).all() for v in values])
    if bool(finite.all()):
        return
    first = int((~finite).nonzero()[0])
    bad = values[first]
    n_nan = int(torch.isnan(bad).sum())
    n_inf = int(torch.isinf(bad).sum())
    raise ValueError(
        f"non-finite values in {keys[first]!r} (shape {tuple(bad.shape)}): "
        f"{n_nan} NaN, {n_inf} inf"
    )
