"""The agents: PhysDreamer (two RSSMs, a dynamics slot) and the single-RSSM Dreamer baselines
(``dreamer``, ``dreamer_proprio``), one class hierarchy with every part shared.

Built by Hydra (``instantiate(cfg.agent, dynamics=..., n_beams=..., action_dim=...)``); the
learner (``learner.py``) trains them, ``policy()`` + ``primer()`` act in a TorchRL env.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs import Transform

from physdreamer.dynamics.base import DynamicsModel
from physdreamer.losses import ActorLoss, ValueLoss, WorldModelLoss
from physdreamer.models import LaserDecoder, LaserEncoder, TanhNormalActor, mlp
from physdreamer.policy import FilterPolicy, make_primer
from physdreamer.rssm import RSSM, filter_sequence
from physdreamer.world_model import WorldModel, reset_mask, reward_input_dim

PROPRIO_DIM = 3


class _Agent(nn.Module):
    """World model + actor + value, with their losses and the acting policy."""

    def __init__(
        self,
        dynamics: DynamicsModel | None,
        n_beams: int,
        action_dim: int,
        *,
        env_stoch: int,
        env_deter: int,
        env_hidden: int,
        cnn_depth: int,
        reward_layers: int,
        reward_units: int,
        value_layers: int,
        value_units: int,
        actor_layers: int,
        actor_units: int,
        init_std: float,
        free_nats_env: float,
        reward_input: str,
        horizon: int,
        gamma: float,
        lmbda: float,
        imagine_subsample: int | None,
        x_hat_timing: str,
        explore_noise: float,
        embed_proprio: bool,
        embed_dim: int | None,
    ) -> None:
        super().__init__()
        encoder = LaserEncoder(n_beams, cnn_depth)
        if embed_dim is not None and embed_dim != encoder.out_dim:
            raise ValueError(
                f"embed_dim={embed_dim} but the encoder gives {encoder.out_dim} for {n_beams} "
                f"beams at cnn_depth={cnn_depth} (leave embed_dim unset to derive it)"
            )
        env_input = "proprio" if dynamics is not None else "action"
        env_rssm = RSSM(
            encoder.out_dim + (PROPRIO_DIM if embed_proprio else 0),
            PROPRIO_DIM if dynamics is not None else action_dim,
            env_stoch,
            env_deter,
            env_hidden,
        )
        env_feature = env_rssm.feature_dim
        dyn_feature = 0 if dynamics is None else dynamics.feature_dim
        reward_in = reward_input_dim(reward_input, env_feature, dyn_feature, PROPRIO_DIM)
        self.world_model = WorldModel(
            encoder,
            env_rssm,
            LaserDecoder(env_feature, n_beams, cnn_depth),
            mlp(reward_in, 1, reward_layers, reward_units),
            dynamics,
            action_dim=action_dim,
            proprio_dim=PROPRIO_DIM,
            env_input=env_input,
            embed_proprio=embed_proprio,
            reward_input=reward_input,
            x_hat_timing=x_hat_timing,
        )
        feature = self.world_model.feature_dim
        self.actor = TanhNormalActor(feature, action_dim, actor_layers, actor_units, init_std)
        self.value = mlp(feature, 1, value_layers, value_units)
        self.free_nats_env, self.explore_noise = free_nats_env, explore_noise
        self.horizon, self.gamma, self.lmbda = horizon, gamma, lmbda
        self.imagine_subsample = imagine_subsample

    @property
    def dynamics(self) -> DynamicsModel | None:
        return self.world_model.dynamics

    def losses(self, train_env_model: bool = True) -> tuple[WorldModelLoss, ActorLoss, ValueLoss]:
        """``(world model, actor, value)`` losses over this agent's modules (new wrappers,
        shared parameters). ``train_env_model=False``: transfer (see :class:`WorldModelLoss`)."""
        return (
            WorldModelLoss(
                self.world_model, free_nats=self.free_nats_env, train_env_model=train_env_model
            ),
            ActorLoss(
                self.actor,
                self.value,
                self.world_model,
                horizon=self.horizon,
                gamma=self.gamma,
                lmbda=self.lmbda,
                imagine_subsample=self.imagine_subsample,
            ),
            ValueLoss(self.value),
        )

    def policy(self, explore: bool) -> TensorDictModuleBase:
        """Acting policy: filters the posteriors online; samples (+ Gaussian ``explore_noise``,
        clipped) when ``explore``, else takes the actor's mode."""
        return FilterPolicy(
            self.world_model,
            self.actor,
            explore=explore,
            noise=self.explore_noise if explore else 0.0,
        )

    def primer(self) -> Transform:
        """Env transform (a ``TensorDictPrimer``) that creates and zeroes the policy's recurrent
        keys at reset; append it to a ``TransformedEnv`` that also has an ``InitTracker``."""
        return make_primer(self.world_model)

    @torch.no_grad()
    def predict_proprio(
        self, batch: TensorDictBase, observed: int = 5, horizon: int = 45
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Fig. 2: filter the dynamics over the first ``observed`` root proprio of ``batch [B, T]``,
        then predict open-loop with the batch's actions (prior means, decoded). Returns
        ``(predicted x [B, horizon, X], true x [B, horizon, X])``."""
        if self.dynamics is None:
            raise TypeError(f"{type(self).__name__} has no dynamics model to predict proprio with")
        return predict_open_loop(self.dynamics, batch, observed, horizon)


def predict_open_loop(
    dynamics: DynamicsModel, batch: TensorDictBase, observed: int, horizon: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """See :meth:`_Agent.predict_proprio` (works for any dynamics slot)."""
    proprio, action = batch.get("proprio"), batch.get("action")
    if observed < 1 or proprio.shape[1] < observed + horizon:
        raise ValueError(
            f"need 1 <= observed and observed + horizon <= T; got {observed}, {horizon}, "
            f"T={proprio.shape[1]}"
        )
    keep = reset_mask(batch)[:, :observed]
    prev_action = torch.cat([torch.zeros_like(action[:, :1]), action[:, : observed - 1]], 1)
    post = filter_sequence(dynamics, proprio[:, :observed], prev_action, keep)
    state, belief = post["post_mean"][:, -1], post["belief"][:, -1]
    predictions = []
    for k in range(observed - 1, observed - 1 + horizon):
        state, _, _, belief = dynamics.prior_step(state, belief, action[:, k])
        predictions.append(dynamics.decode(state, belief))
    return torch.stack(predictions, 1), proprio[:, observed : observed + horizon]


class PhysDreamerAgent(_Agent):
    """PhysDreamer (paper §3): environment RSSM driven by ``x``, the ``dynamics`` slot driven by
    the action, reward from ``[S_env, sg(S_dyn)]`` (or ``[S_env, x]``)."""

    def __init__(
        self,
        dynamics: DynamicsModel,
        n_beams: int = 256,
        action_dim: int = 2,
        *,
        env_stoch: int = 30,
        env_deter: int = 300,
        env_hidden: int = 300,
        embed_dim: int | None = None,
        cnn_depth: int = 32,
        reward_layers: int = 2,
        reward_units: int = 400,
        value_layers: int = 3,
        value_units: int = 400,
        actor_layers: int = 4,
        actor_units: int = 400,
        init_std: float = 5.0,
        free_nats_env: float = 3.0,
        free_nats_dyn: float = 1.5,
        reward_input: str = "env_and_dyn",
        horizon: int = 15,
        gamma: float = 0.97,
        lmbda: float = 0.95,
        imagine_subsample: int | None = None,
        x_hat_timing: str = "previous",
        explore_noise: float = 0.3,
    ) -> None:
        if not isinstance(dynamics, DynamicsModel):
            raise TypeError(f"dynamics must be a DynamicsModel, got {type(dynamics).__name__}")
        super().__init__(
            dynamics,
            n_beams,
            action_dim,
            env_stoch=env_stoch,
            env_deter=env_deter,
            env_hidden=env_hidden,
            cnn_depth=cnn_depth,
            reward_layers=reward_layers,
            reward_units=reward_units,
            value_layers=value_layers,
            value_units=value_units,
            actor_layers=actor_layers,
            actor_units=actor_units,
            init_std=init_std,
            free_nats_env=free_nats_env,
            reward_input=reward_input,
            horizon=horizon,
            gamma=gamma,
            lmbda=lmbda,
            imagine_subsample=imagine_subsample,
            x_hat_timing=x_hat_timing,
            explore_noise=explore_noise,
            embed_proprio=False,
            embed_dim=embed_dim,
        )
        self.free_nats_dyn = free_nats_dyn


class DreamerAgent(_Agent):
    """The baselines: one RSSM over the laser, driven by the action (``dreamer``), with ``x``
    appended to the laser embedding when ``use_proprio`` (``dreamer_proprio``)."""

    def __init__(
        self,
        n_beams: int = 256,
        action_dim: int = 2,
        *,
        use_proprio: bool = False,
        env_stoch: int = 30,
        env_deter: int = 300,
        env_hidden: int = 300,
        embed_dim: int | None = None,
        cnn_depth: int = 32,
        reward_layers: int = 2,
        reward_units: int = 400,
        value_layers: int = 3,
        value_units: int = 400,
        actor_layers: int = 4,
        actor_units: int = 400,
        init_std: float = 5.0,
        free_nats_env: float = 3.0,
        horizon: int = 15,
        gamma: float = 0.97,
        lmbda: float = 0.95,
        imagine_subsample: int | None = None,
        explore_noise: float = 0.3,
    ) -> None:
        super().__init__(
            None,
            n_beams,
            action_dim,
            env_stoch=env_stoch,
            env_deter=env_deter,
            env_hidden=env_hidden,
            cnn_depth=cnn_depth,
            reward_layers=reward_layers,
            reward_units=reward_units,
            value_layers=value_layers,
            value_units=value_units,
            actor_layers=actor_layers,
            actor_units=actor_units,
            init_std=init_std,
            free_nats_env=free_nats_env,
            reward_input="env",
            horizon=horizon,
            gamma=gamma,
            lmbda=lmbda,
            imagine_subsample=imagine_subsample,
            x_hat_timing="previous",
            explore_noise=explore_noise,
            embed_proprio=use_proprio,
            embed_dim=embed_dim,
        )
