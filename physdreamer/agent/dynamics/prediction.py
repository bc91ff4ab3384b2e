"""The dynamics slot's open-loop prediction (paper Fig. 2): filter the first steps of a replay
slice, then roll the prior with the slice's actions alone; for any slot (learned, frozen,
analytic)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from physdreamer.agent.dynamics.base import DynamicsModel
from physdreamer.agent.rssm import roll_prior
from physdreamer.agent.world_model import reset_mask


def predict_open_loop(
    dynamics: DynamicsModel, batch: TensorDictBase, observed: int, horizon: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Filter ``dynamics`` over the first ``observed`` root proprio of ``batch [B, T]``, then
    predict open loop with the batch's actions (prior means, decoded). Returns
    ``(predicted x [B, horizon, X], true x [B, horizon, X])``."""
    proprio, action = batch.get("proprio"), batch.get("action")
    if observed < 1 or proprio.shape[1] < observed + horizon:
        raise ValueError(
            f"need 1 <= observed and observed + horizon <= T; got {observed}, {horizon}, "
            f"T={proprio.shape[1]}"
        )
    keep = reset_mask(batch)[:, :observed]
    prev_action = torch.cat([torch.zeros_like(action[:, :1]), action[:, : observed - 1]], 1)
    post = dynamics.filter(proprio[:, :observed], prev_action, keep)
    inputs = action[:, observed - 1 : observed - 1 + horizon]
    states, beliefs = roll_prior(
        dynamics, post["post_mean"][:, -1], post["belief"][:, -1], inputs, sample=False
    )
    return dynamics.decode(states, beliefs), proprio[:, observed : observed + horizon]


def open_loop_errors(
    dynamics: DynamicsModel, batch: TensorDictBase, observed: int = 5, horizon: int = 45
) -> dict[str, float]:
    """Fig. 2 in numbers: mean absolute error of the open-loop prediction
    (:func:`predict_open_loop`) per proprio component (``model_u``, ``model_v``, ``model_r``)
    and of constant velocity, the last observed ``x`` held (``constant_u`` ...)."""
    with torch.no_grad():
        predicted, truth = predict_open_loop(dynamics, batch, observed, horizon)
    constant = batch.get("proprio")[:, observed - 1 : observed].expand_as(truth)
    out = {}
    for name, guess in (("model", predicted), ("constant", constant)):
        error = (guess - truth).abs().mean((0, 1))
        out |= {f"{name}_{c}": float(e) for c, e in zip("uvr", error, strict=True)}
    return out
