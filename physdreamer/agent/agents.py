"""The agents: PhysDreamer (two RSSMs, a dynamics slot) and the single-RSSM Dreamer baselines
(``dreamer``, ``dreamer_proprio``), one class hierarchy with every part shared.

Built by Hydra (``instantiate(cfg.agent, dynamics=..., n_beams=..., action_dim=...)``); the
learner (``learner.py``) trains them, ``policy()`` + ``primer()`` act in a TorchRL env.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs import Transform

from envs.lidar import beam_angles
from envs.shore_following import LASER_MAX_RANGE
from physdreamer.agent.dynamics.base import DynamicsModel
from physdreamer.agent.dynamics.prediction import predict_open_loop
from physdreamer.agent.exploration import Disagreement
from physdreamer.agent.heads import make_head
from physdreamer.agent.losses import (
    ActorLoss,
    KLOptions,
    PercentileScale,
    ValueLoss,
    WorldModelLoss,
)
from physdreamer.agent.models import LaserDecoder, LaserEncoder, make_actor
from physdreamer.agent.policy import FilterPolicy, make_primer
from physdreamer.agent.rssm import RSSM
from physdreamer.agent.world_model import WorldModel, reward_input_dim

PROPRIO_DIM = 3


class _Agent(nn.Module):
    """World model + actor + value, with their losses and the acting policy.

    Every size and option is a keyword (``conf/agent/physdreamer.yaml`` lists them all, with the
    values the default trains and what each does; the defaults here are the paper's / Dreamer
    v1's, as ``experiment=paper`` sets them). The options of the actor's objective
    (``value_gradient``, ``reinforce_scale``, ``actor_mean_penalty``, ``entropy_scale``, the
    return scale and the slow value) are :class:`~physdreamer.agent.losses.ActorLoss`'s;
    ``explore_scale`` / ``explore_anneal_updates`` weight Plan2Explore's disagreement bonus
    (:class:`~physdreamer.agent.exploration.Disagreement`; 0: none); ``explore_segments`` is
    the acting policy's chance per decision of starting an ``explore_segment_steps``-long held
    uniform random action (:class:`~physdreamer.agent.policy.FilterPolicy`; 0: none), and
    ``explore_correlation`` the correlation between its decisions' sampling noise (0: white).
    ``action_repeat``: env steps each decision is held; the world model, imagination and the
    λ-return run at that step (the replay stores one step per decision:
    ``physdreamer.runs.collection.agent_steps``).
    The constructor builds, in this order, the world model (:func:`_world_model`), the actor
    and the value; the remaining keywords configure the losses (:meth:`losses`) and the acting
    policy (:meth:`policy`).
    """

    def __init__(
        self,
        dynamics: DynamicsModel | None,
        n_beams: int,
        action_dim: int,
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
        actor: str = "tanh_normal",
        init_std: float = 5.0,
        reward_head: str = "mse",
        value_head: str = "mse",
        free_nats_env: float = 3.0,
        free_nats_dyn: float = 1.5,
        kl_free_mode: str = "batch_mean",
        kl_balance: float | None = None,
        laser_input: str = "inverse",
        laser_nearest: bool = False,
        laser_target: str = "inverse",
        laser_std: float = 1.0,
        reward_input: str = "env",
        velocity_reward: str = "learned",
        target_speed: float = 1.0,
        distance_reward: str = "learned",
        distance_head: str | None = None,
        distance_overshoot: int = 0,
        distance_scale: float = 1.0,
        decode_stride: int = 1,
        horizon: int = 15,
        gamma: float = 0.97,
        lmbda: float = 0.95,
        imagine_subsample: int | None = None,
        start_temperature: float | None = None,
        entropy_scale: float = 0.0,
        return_norm: bool = False,
        slow_value_rate: float = 0.0,
        value_gradient: bool = True,
        reinforce_scale: float = 0.0,
        actor_mean_penalty: float = 0.0,
        x_hat_timing: str = "previous",
        explore_noise: float = 0.3,
        explore_scale: float = 0.0,
        explore_anneal_updates: int = 0,
        explore_segments: float = 0.0,
        explore_segment_steps: int = 25,
        explore_correlation: float = 0.0,
        embed_proprio: bool = False,
        action_repeat: int = 1,
    ) -> None:
        super().__init__()
        if action_repeat < 1:
            raise ValueError(f"action_repeat must be >= 1, got {action_repeat}")
        uneven = explore_segment_steps < action_repeat or explore_segment_steps % action_repeat
        if not 0.0 <= explore_segments <= 1.0 or (explore_segments > 0 and uneven):
            raise ValueError(
                f"need explore_segments in [0, 1] and (if > 0) explore_segment_steps a positive "
                f"multiple of action_repeat={action_repeat}, got {explore_segments}, "
                f"{explore_segment_steps}"
            )
        if not 0.0 <= explore_correlation < 1.0:
            raise ValueError(f"explore_correlation must be in [0, 1), got {explore_correlation}")
        _check_sizes(
            env_stoch=env_stoch, env_deter=env_deter, env_hidden=env_hidden, cnn_depth=cnn_depth,
            reward_units=reward_units, value_units=value_units, actor_units=actor_units,
            horizon=horizon,
        )
        _check_rates(gamma, lmbda, slow_value_rate)
        _check_weights(entropy_scale=entropy_scale, explore_noise=explore_noise,
                       actor_mean_penalty=actor_mean_penalty)
        _check_heads(reward_head, value_head, distance_overshoot)
        # the world model: encoder, environment RSSM, decoder, reward (and distance) heads
        self.world_model = _world_model(
            dynamics, n_beams, action_dim,
            sizes=dict(
                env_stoch=env_stoch, env_deter=env_deter, env_hidden=env_hidden,
                embed_dim=embed_dim, cnn_depth=cnn_depth, reward_layers=reward_layers,
                reward_units=reward_units,
            ),
            reward_head=reward_head, distance_head=distance_head, laser_input=laser_input,
            laser_nearest=laser_nearest, embed_proprio=embed_proprio,
            options=dict(
                reward_input=reward_input, x_hat_timing=x_hat_timing, laser_target=laser_target,
                laser_std=laser_std, velocity_reward=velocity_reward, target_speed=target_speed,
                distance_reward=distance_reward,
            ),
        )
        # behaviour: the actor and the value (with its slow copy) on the world model's feature
        feature = self.world_model.feature_dim
        self.actor = make_actor(actor, feature, action_dim, actor_layers, actor_units, init_std)
        self.value = make_head(value_head, feature, value_layers, value_units)
        self.slow_value = None
        if slow_value_rate > 0:
            self.slow_value = copy.deepcopy(self.value).requires_grad_(False)
        self.return_scale = PercentileScale() if return_norm else None
        # directed exploration: the ensemble-disagreement bonus in imagination (0: none)
        self.explore = None
        if explore_scale > 0:
            self.explore = Disagreement(
                feature, action_dim, env_stoch, explore_scale, explore_anneal_updates
            )
        # the options of the losses and of acting
        self.slow_value_rate = slow_value_rate
        self.env_kl = KLOptions(free_nats_env, kl_free_mode, kl_balance)
        self.dynamics_kl = KLOptions(free_nats_dyn, kl_free_mode, kl_balance)
        self.distance_overshoot, self.decode_stride = distance_overshoot, decode_stride
        self.distance_scale = distance_scale
        self.explore_noise, self.entropy_scale = explore_noise, entropy_scale
        self.horizon, self.gamma, self.lmbda = horizon, gamma, lmbda
        self.imagine_subsample, self.start_temperature = imagine_subsample, start_temperature
        self.value_gradient, self.reinforce_scale = value_gradient, reinforce_scale
        self.actor_mean_penalty = actor_mean_penalty
        self.action_repeat = action_repeat
        self.explore_segments = explore_segments
        self.explore_segment_decisions = explore_segment_steps // action_repeat
        self.explore_correlation = explore_correlation

    @property
    def dynamics(self) -> DynamicsModel | None:
        return self.world_model.dynamics

    def losses(self, train_env_model: bool = True) -> tuple[WorldModelLoss, ActorLoss, ValueLoss]:
        """``(world model, actor, value)`` losses over this agent's modules (new wrappers,
        shared parameters). ``train_env_model=False``: transfer (see :class:`WorldModelLoss`)."""
        return (
            WorldModelLoss(
                self.world_model,
                kl=self.env_kl,
                train_env_model=train_env_model,
                distance_overshoot=self.distance_overshoot,
                distance_scale=self.distance_scale,
                decode_stride=self.decode_stride,
            ),
            ActorLoss(
                self.actor,
                self.value,
                self.world_model,
                horizon=self.horizon,
                gamma=self.gamma,
                lmbda=self.lmbda,
                imagine_subsample=self.imagine_subsample,
                start_temperature=self.start_temperature,
                entropy_scale=self.entropy_scale,
                slow_value=self.slow_value,
                return_scale=self.return_scale,
                bonus=self.explore,
                value_gradient=self.value_gradient,
                reinforce_scale=self.reinforce_scale,
                mean_penalty=self.actor_mean_penalty,
            ),
            ValueLoss(self.value),
        )

    def policy(self, explore: bool) -> TensorDictModuleBase:
        """Acting policy: filters the posteriors online; samples (with ``explore_correlation``'s
        correlated noise, + Gaussian ``explore_noise``, clipped, and ``explore_segments``' held
        random actions) when ``explore``, else takes the actor's mode."""
        return FilterPolicy(
            self.world_model,
            self.actor,
            explore=explore,
            noise=self.explore_noise if explore else 0.0,
            action_repeat=self.action_repeat,
            segment_prob=self.explore_segments,
            segment=self.explore_segment_decisions,
            correlation=self.explore_correlation,
        )

    def primer(self) -> Transform:
        """Env transform (a ``TensorDictPrimer``) that creates and zeroes the policy's recurrent
        keys at reset; append it to a ``TransformedEnv`` that also has an ``InitTracker``."""
        return make_primer(self.world_model, self.action_repeat, self.explore_segments > 0,
                           self.explore_correlation > 0)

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


class PhysDreamerAgent(_Agent):
    """PhysDreamer (paper §3): environment RSSM driven by ``x``, the ``dynamics`` slot driven by
    the action, reward from ``[S_env, sg(S_dyn)]`` (or ``[S_env, x]``); ``velocity_reward``
    "analytic" computes ``r_velocity`` from the imagined ``x_hat`` (``target_speed``: the
    robot's). ``options``: the sizes and options of :class:`_Agent`."""

    def __init__(
        self,
        dynamics: DynamicsModel,
        n_beams: int = 256,
        action_dim: int = 2,
        *,
        reward_input: str = "env_and_dyn",
        velocity_reward: str = "learned",
        target_speed: float = 1.0,
        x_hat_timing: str = "previous",
        **options,
    ) -> None:
        if not isinstance(dynamics, DynamicsModel):
            raise TypeError(f"dynamics must be a DynamicsModel, got {type(dynamics).__name__}")
        super().__init__(
            dynamics,
            n_beams,
            action_dim,
            reward_input=reward_input,
            velocity_reward=velocity_reward,
            target_speed=target_speed,
            x_hat_timing=x_hat_timing,
            embed_proprio=False,
            **options,
        )


class DreamerAgent(_Agent):
    """The baselines: one RSSM over the laser, driven by the action (``dreamer``), with ``x``
    appended to the laser embedding when ``use_proprio`` (``dreamer_proprio``). ``options``:
    the sizes and options of :class:`_Agent` (with no dynamics slot, ``free_nats_dyn`` and
    ``x_hat_timing`` have no effect)."""

    def __init__(
        self,
        n_beams: int = 256,
        action_dim: int = 2,
        *,
        use_proprio: bool = False,
        reward_input: str = "env",
        **options,
    ) -> None:
        if reward_input != "env":
            raise ValueError(
                f"the baselines' reward reads their one RSSM: reward_input=env, got {reward_input}"
            )
        super().__init__(
            None, n_beams, action_dim, reward_input="env", embed_proprio=use_proprio, **options
        )


def _check_sizes(**sizes: int) -> None:
    bad = {k: v for k, v in sizes.items() if not (isinstance(v, int) and v >= 1)}
    if bad:
        raise ValueError(f"sizes must be positive integers, got {bad}")


def _check_rates(gamma: float, lmbda: float, slow_value_rate: float) -> None:
    if not (0 < gamma <= 1 and 0 <= lmbda <= 1 and 0 <= slow_value_rate <= 1):
        raise ValueError(
            f"need 0 < gamma <= 1 and lmbda, slow_value_rate in [0, 1], got {gamma}, {lmbda}, "
            f"{slow_value_rate}"
        )


def _check_weights(**weights: float) -> None:
    bad = {k: v for k, v in weights.items() if not v >= 0}
    if bad:
        raise ValueError(f"weights must be >= 0, got {bad}")


def _check_heads(reward_head: str, value_head: str, distance_overshoot: int) -> None:
    if "twohot_linear" in (reward_head, value_head):
        raise ValueError(
            "twohot_linear covers [0, 30] (a distance in metres): a distance_head option, "
            f"not a reward or value head (reward_head={reward_head}, value_head={value_head})"
        )
    if distance_overshoot < 0:
        raise ValueError(f"distance_overshoot must be >= 0, got {distance_overshoot}")


def _world_model(
    dynamics: DynamicsModel | None,
    n_beams: int,
    action_dim: int,
    *,
    sizes: dict[str, int | None],
    reward_head: str,
    distance_head: str | None,
    laser_input: str,
    laser_nearest: bool,
    embed_proprio: bool,
    options: dict,
) -> WorldModel:
    """The world model of an agent: the laser encoder, the environment RSSM (driven by ``x``
    with a dynamics slot, else by the action; ``embed_proprio``: ``x`` joins the embedding),
    the decoder, the reward head and, with ``distance_reward="head"``, the distance head (as
    ``reward_head`` when ``distance_head`` is None); ``laser_nearest``: the embedding ends with
    the nearest return (:class:`LaserEncoder`). ``sizes``: the ``env_*``, ``cnn_depth``,
    ``embed_dim`` and ``reward_*`` keywords of :class:`_Agent`; ``options``: the
    :class:`WorldModel` keywords. Modules are created in this order (it fixes their init)."""
    depth = sizes["cnn_depth"]
    angles = torch.from_numpy(beam_angles(n_beams)) if laser_nearest else None
    encoder = LaserEncoder(n_beams, depth, inputs=laser_input, max_range=LASER_MAX_RANGE,
                           angles=angles)
    if sizes["embed_dim"] is not None and sizes["embed_dim"] != encoder.out_dim:
        raise ValueError(
            f"embed_dim={sizes['embed_dim']} but the encoder gives {encoder.out_dim} for "
            f"{n_beams} beams at cnn_depth={depth} (leave embed_dim unset to derive it)"
        )
    env_rssm = RSSM(
        encoder.out_dim + (PROPRIO_DIM if embed_proprio else 0),
        PROPRIO_DIM if dynamics is not None else action_dim,
        sizes["env_stoch"],
        sizes["env_deter"],
        sizes["env_hidden"],
    )
    env_feature = env_rssm.feature_dim
    dyn_feature = 0 if dynamics is None else dynamics.feature_dim
    layers, units = sizes["reward_layers"], sizes["reward_units"]
    reward_in = reward_input_dim(options["reward_input"], env_feature, dyn_feature, PROPRIO_DIM)
    decoder = LaserDecoder(env_feature, n_beams, depth)
    reward = make_head(reward_head, reward_in, layers, units)
    distance = None
    if options["distance_reward"] == "head":
        distance = make_head(distance_head or reward_head, env_feature, layers, units)
    return WorldModel(
        encoder,
        env_rssm,
        decoder,
        reward,
        dynamics,
        action_dim=action_dim,
        proprio_dim=PROPRIO_DIM,
        env_input="proprio" if dynamics is not None else "action",
        embed_proprio=embed_proprio,
        distance_head=distance,
        **options,
    )
