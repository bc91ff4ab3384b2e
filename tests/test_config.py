"""Every robot × perturbation × agent × dynamics composes and instantiates; the schema
rejects typos and wrong types."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
from conftest import compose_cfg
from hydra.errors import ConfigCompositionException
from hydra.utils import get_method
from omegaconf.errors import ValidationError

from physdreamer import config as schema
from physdreamer.agent.dynamics.learned import LearnedDynamics, save_dynamics
from physdreamer.runs.build import build_agent, build_learner

ROBOTS = ["heron", "husky"]
PERTURBATIONS = ["nominal", "damping_x2", "current", "damping_x2_current", "sensor_noise"]
AGENTS = ["physdreamer", "dreamer", "dreamer_proprio"]
DYNAMICS = ["learned", "frozen", "analytic"]
SMALL = ["agent.model.env_stoch=4", "agent.model.env_deter=8", "agent.model.env_hidden=8",
         "agent.model.cnn_depth=2", "robot.n_beams=64"]


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("dyn")
    paths, repeat = {}, compose_cfg().agent.model.action_repeat  # the default agent's step
    for robot in ROBOTS:
        paths[robot] = folder / f"{robot}.pt"
        dynamics = LearnedDynamics(stoch=5, deter=50, hidden=50)
        save_dynamics(dynamics, paths[robot], robot=robot, action_repeat=repeat)
    return paths


@pytest.mark.parametrize("robot, perturbation", itertools.product(ROBOTS, PERTURBATIONS))
def test_every_combination_composes_and_instantiates(robot, perturbation, checkpoints):
    for agent, dynamics in itertools.product(AGENTS, DYNAMICS):
        if agent != "physdreamer" and dynamics != "learned":
            continue  # the baselines have no dynamics slot
        cfg = compose_cfg(f"robot={robot}", f"perturbation={perturbation}", f"agent={agent}",
                          f"dynamics={dynamics}", f"dynamics.checkpoint={checkpoints[robot]}",
                          *SMALL)
        schema.validate(cfg)
        model = build_agent(cfg)
        assert (model.dynamics is not None) == (agent == "physdreamer")
        build_learner(cfg, model)


@pytest.mark.parametrize(
    "name", ["paper", "smoke", "fig4_robustness", "fig5_transfer", "demonstrations"]
)
def test_presets_compose(name):
    cfg = compose_cfg(f"experiment={name}", "transfer.source_run=x")
    schema.validate(cfg)


def test_the_default_learns_from_held_random_actions_and_demonstrations_change_only_its_prefill():
    default, demos = compose_cfg(), compose_cfg("experiment=demonstrations")
    assert default.dynamics.name == "analytic" and default.velocity_reward == "analytic"
    assert default.train.prefill_policy == "random" and default.train.prefill_hold == 25
    assert default.train.prefill_episodes == 20 and default.train.env_steps == 60_000
    assert default.learner.value_lr == 8e-4 and default.learner.actor_lr == 3e-4
    model = default.agent.model
    assert model.actor == "bounded_normal" and model.distance_head == "twohot_linear"
    assert model.start_temperature == 5.0 and model.decode_stride == 2
    assert model.action_repeat == 5 and default.pretrain.policy == "held"
    assert demos.train.prefill_policy == "mixed" and demos.train.env_steps == 30_000
    assert demos.agent.model.action_repeat == 1  # the controller acts every env step
    demos.train.prefill_policy, demos.train.env_steps = "random", 60_000
    demos.agent.model.action_repeat = 5
    assert demos == default  # nothing else
    # the figure presets train the default's agent; the paper's values are experiment=paper
    for figure in ("fig4_robustness", "fig5_transfer"):
        assert compose_cfg(f"experiment={figure}").agent.model == model
    paper = compose_cfg("experiment=paper")
    assert paper.agent.model.actor == "tanh_normal" and paper.agent.model.env_deter == 300
    assert paper.dynamics.name == "learned" and paper.train.prefill_hold == 1
    assert paper.agent.model.action_repeat == 1


def test_the_baselines_inherit_the_physdreamer_values_they_share():
    physdreamer = compose_cfg().agent.model
    for agent in ("dreamer", "dreamer_proprio"):
        model = compose_cfg(f"agent={agent}").agent.model
        assert model._target_ == "physdreamer.agent.DreamerAgent"
        assert model.use_proprio == (agent == "dreamer_proprio") and model.reward_input == "env"
        shared = set(physdreamer) - {"_target_", "reward_input"}
        assert {k: model[k] for k in shared} == {k: physdreamer[k] for k in shared}


@pytest.mark.parametrize("agent", AGENTS)
def test_every_agent_keyword_is_in_its_yaml_and_overridable_without_plus(agent):
    """Every size and option the agent class takes is listed, so ``agent.model.k=v`` works."""
    cfg = compose_cfg(f"agent={agent}", "agent.model.actor_units=64", "agent.model.reward_units=8")
    built_in = {"self", "dynamics", "n_beams", "action_dim", "target_speed", "velocity_reward",
                "reward_input", "embed_proprio", "x_hat_timing"} - set(cfg.agent.model)
    accepted = set(schema.accepted_kwargs(get_method(cfg.agent.model._target_)))
    assert accepted - built_in <= set(cfg.agent.model), accepted - built_in - set(cfg.agent.model)
    # the default's options apply to every agent (the baselines learn r_velocity)
    preset = compose_cfg(f"agent={agent}", *SMALL)
    schema.validate(preset)
    model = build_agent(preset)
    assert model.actor.__class__.__name__ == "BoundedNormalActor"
    expected = "analytic" if agent == "physdreamer" else "learned"
    assert model.world_model.velocity_reward == expected


def test_typo_and_wrong_type_fail_naming_the_key():
    with pytest.raises(ConfigCompositionException, match="batch_sise"):
        compose_cfg("train.batch_sise=3")
    with pytest.raises(ConfigCompositionException) as info:
        compose_cfg("train.batch_size=many")
    assert isinstance(info.value.__cause__, ValidationError)
    # agent.model is free-form (its _target_ decides), so its keys are checked by validate
    bad = compose_cfg("+agent.model.env_detr=3")
    with pytest.raises(ValueError, match="env_detr"):
        schema.validate(bad)


@pytest.mark.parametrize("key", ["train.mirror_share", "agent.model.explore_segments"])
def test_a_share_is_a_share(key):
    schema.validate(compose_cfg(f"{key}=0.5"))
    for value, message in (("1.5", "must be <= 1, got 1.5"), ("-0.1", "must be >= 0, got -0.1")):
        with pytest.raises(ValueError, match=f"{key} {message}"):
            schema.validate(compose_cfg(f"{key}={value}"))


def test_the_exploring_noise_correlation_is_below_one():
    schema.validate(compose_cfg("agent.model.explore_correlation=0.9"))
    for value, message in (("1.0", "must be < 1, got 1.0"), ("-0.1", "must be >= 0, got -0.1")):
        with pytest.raises(ValueError, match=f"agent.model.explore_correlation {message}"):
            schema.validate(compose_cfg(f"agent.model.explore_correlation={value}"))


def test_dynamics_overshoot_is_refused_where_it_would_train_nothing_or_not_fit():
    schema.validate(compose_cfg("dynamics=learned", "dynamics.overshoot=45"))
    for overrides, message in (
        (("dynamics=analytic", "dynamics.overshoot=45"), "dynamics=analytic .* has none"),
        (("dynamics=learned", "dynamics.overshoot=51"), "does not fit .* train.seq_len=50"),
        (("dynamics=learned", "dynamics.overshoot=-1"), "dynamics.overshoot must be >= 0"),
    ):
        with pytest.raises(ValueError, match=message):
            schema.validate(compose_cfg(*overrides))


def test_an_action_repeat_needs_whole_decisions_and_held_segments_of_them():
    repeat = "agent.model.action_repeat=5"
    schema.validate(compose_cfg(repeat))  # the 25-step prefill hold is 5 decisions
    schema.validate(compose_cfg(repeat, "dynamics=learned"))
    schema.validate(compose_cfg(repeat, "experiment=demonstrations"))  # the controller held
    schema.validate(compose_cfg(
        repeat, "dynamics=frozen", "dynamics.checkpoint=pretrain", "pretrain.policy=mixed"
    ))
    pretraining = ("agent.model.action_repeat=2", "train.prefill_hold=50", "dynamics=frozen")
    schema.validate(compose_cfg(  # the controller alone has no segments to split
        *pretraining, "dynamics.checkpoint=pretrain", "pretrain.policy=scripted"
    ))
    for overrides, message in (
        (("agent.model.action_repeat=3",), "divide the 500-step episode"),
        (("agent.model.action_repeat=4",), "prefill_hold that is a multiple of 4, got 25"),
        ((repeat, "agent.model.explore_segments=0.2", "agent.model.explore_segment_steps=12"),
         "explore_segment_steps that is a positive multiple of 5, got 12"),
        ((*pretraining, "dynamics.checkpoint=pretrain"), "must divide pretrain.policy=held's 25"),
        (
            ("agent.model.action_repeat=2", "train.prefill_hold=50", "experiment=fig5_transfer",
             "seed=0"),
            "must divide pretrain.policy=held's 25",
        ),
    ):
        with pytest.raises(ValueError, match=message):
            schema.validate(compose_cfg(*overrides))


def test_pretrained_slot_settings_apply_where_the_run_pretrains_only(tmp_path):
    """``dynamics.pretrain.*`` sets the learned slot a frozen run pretrains (by default open
    loop, overshoot 45); null keeps learned.yaml's value; a change from the frozen option's
    values with a trained checkpoint, or too long an overshoot, is refused."""
    frozen = ("dynamics=frozen", "dynamics.checkpoint=pretrain")
    learned = schema.pretrained_dynamics(compose_cfg(*frozen))
    assert learned.overshoot == 45 and learned.model.proprio_std == 0.3
    cfg = compose_cfg(*frozen, "dynamics.pretrain.overshoot=null")
    schema.validate(cfg)
    learned = schema.pretrained_dynamics(cfg)
    assert learned.model.proprio_std == 0.3 and learned.overshoot == 0
    assert learned.model._target_.endswith("LearnedDynamics") and learned.model.deter == 50
    checkpoint = tmp_path / "dynamics.pt"
    checkpoint.touch()
    trained = ("dynamics=frozen", f"dynamics.checkpoint={checkpoint}")
    schema.validate(compose_cfg(*trained))
    schema.validate(compose_cfg(*trained, "dynamics.pretrain.overshoot=null"))
    for overrides, message in (
        ((*trained, "dynamics.pretrain.overshoot=9"), "pretrain.overshoot=9 .* already trained"),
        ((*frozen, "dynamics.pretrain.overshoot=51"), "=51 does not fit .*pretrain.seq_len=50"),
        ((*frozen, "+dynamics.pretrain.model.depth=2"), "dynamics.pretrain.model.*depth"),
    ):
        with pytest.raises(ValueError, match=message):
            schema.validate(compose_cfg(*overrides))


def test_unknown_group_option_lists_the_choices():
    with pytest.raises(ConfigCompositionException, match="agent/dremer"):
        compose_cfg("agent=dremer")
