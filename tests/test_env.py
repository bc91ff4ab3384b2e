"""The Gymnasium environment (envs/shore_following.py), its registration, the reward, the scripted
controllers, rendering and the demo."""

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs
from envs import ENV_IDS, ShoreFollowingController, ShoreFollowingEnv
from envs.demo import main as demo_main
from envs.demo import run_episode
from envs.render import LAND, WATER
from envs.shore_following import distance_reward, velocity_reward

INFO_KEYS = ("reward_distance", "reward_velocity", "distance", "pose", "collision", "current")


def rollout(env: ShoreFollowingEnv, seed: int, steps: int, actions: np.ndarray | None = None):
    """Observations and infos of ``steps`` steps from ``reset(seed)`` with seeded random
    actions (or the given ones)."""
    obs, info = env.reset(seed=seed)
    if actions is None:
        actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 2)).astype(np.float32)
    trajectory = [(obs, info)]
    for action in actions[:steps]:
        obs, _, _, _, info = env.step(action)
        trajectory.append((obs, info))
    return trajectory


@pytest.mark.parametrize("env_id", ENV_IDS.values())
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array", lake="evaluation")
    check_env(env.unwrapped)
    assert env.spec.max_episode_steps == envs.EPISODE_STEPS


@pytest.mark.parametrize("env_id", ENV_IDS.values())
def test_torchrl_gym_env_passes_check_env_specs(env_id):
    torchrl_gym = pytest.importorskip("torchrl.envs.libs.gym")
    from torchrl.envs.gym_like import default_info_dict_reader
    from torchrl.envs.utils import check_env_specs

    from physdreamer.runs.environment import INFO_SPEC

    env = torchrl_gym.GymEnv(env_id, lake="evaluation", n_beams=64)
    env.set_info_dict_reader(default_info_dict_reader(list(INFO_SPEC.keys()), spec=INFO_SPEC))
    check_env_specs(env, seed=0)
    rollout = env.rollout(5)
    assert rollout["laser"].shape == (5, 64) and rollout["proprio"].shape == (5, 3)
    next_ = rollout["next"]
    total = next_["reward_distance"] + next_["reward_velocity"]
    assert np.allclose(next_["reward"].squeeze(-1).numpy(), total.numpy(), atol=1e-5)


def test_episode_is_truncated_after_500_steps():
    env = gym.make(ENV_IDS["husky"], lake="evaluation", n_beams=16)
    env.reset(seed=0)
    for step in range(envs.EPISODE_STEPS):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
        assert not terminated
        assert truncated == (step == envs.EPISODE_STEPS - 1)


def test_distance_reward_values():
    assert distance_reward(10.0, 10.0) == pytest.approx(2.5)
    assert distance_reward(10.3, 10.0) == pytest.approx(2.3875)
    assert distance_reward(9.7, 10.0) == pytest.approx(2.3875)
    assert distance_reward(2.0, 10.0) == -20.0
    assert distance_reward(40.0, 10.0) == -20.0


def test_velocity_reward_values():
    assert velocity_reward(1.0, 1.0) == pytest.approx(1.0)
    assert velocity_reward(0.5, 1.0) == pytest.approx(0.5)
    assert velocity_reward(0.8, 0.8) == pytest.approx(1.0)
    assert velocity_reward(1.2, 0.8) == pytest.approx(0.5)
    assert velocity_reward(-0.2, 1.0) == pytest.approx(-0.2)
    assert velocity_reward(-0.3, 1.0) == pytest.approx(-0.625)


def test_reward_is_the_sum_of_the_components_of_the_true_state():
    env = ShoreFollowingEnv(robot="heron", lake="evaluation", n_beams=32, proprio_noise=0.2)
    env.reset(seed=3)
    for _ in range(30):
        _, reward, _, _, info = env.step(np.array([0.5, 0.45], dtype=np.float32))
        assert reward == pytest.approx(info["reward_distance"] + info["reward_velocity"], abs=1e-6)
        x, y, _ = info["pose"]
        assert info["distance"] == pytest.approx(env.lidar.distance(x, y), abs=1e-4)
        e = env.target_distance - info["distance"]
        assert info["reward_distance"] == pytest.approx(2.5 * (1 - 0.5 * e * e), abs=1e-5)
        u = env.robot.body_velocity[0]  # true, not the noisy proprio
        assert info["reward_velocity"] == pytest.approx(1 - abs(1.0 - u), abs=1e-5)


def test_spawn_on_the_follow_line_gives_the_full_distance_reward():
    env = ShoreFollowingEnv(robot="husky", lake="evaluation", spawn_lateral=0.0)
    _, info = env.reset(seed=1)
    assert info["distance"] == pytest.approx(env.target_distance, abs=0.5)
    assert info["reward_velocity"] == pytest.approx(0.0)  # at rest
    assert info["collision"] == 0.0


def test_spawn_before_the_turn_starts_every_episode_there():
    env = ShoreFollowingEnv(robot="husky", lake="evaluation", spawn_lateral=0.0,
                            spawn_before_turn=12.0)
    poses = [env.reset(seed=seed)[1]["pose"] for seed in range(3)]
    expected = env.lake.spawn_pose(np.random.default_rng(), 0.0, env.lake.sharpest_turn_arc - 12.0)
    for pose in poses:
        np.testing.assert_allclose(pose, expected, atol=1e-5)
    # the scripted controller, started there, rounds the hairpin on the line
    controller = ShoreFollowingController("husky", env.lidar.angles)
    obs, _ = env.reset(seed=0)
    turn = env.lake.spawn_pose(np.random.default_rng(), 0.0, env.lake.sharpest_turn_arc)
    passes, errors = [], []
    for _ in range(envs.EPISODE_STEPS):
        obs, _, _, _, info = env.step(controller.act(obs["laser"], obs["proprio"]))
        passes.append(math.dist(info["pose"][:2], turn[:2]))
        errors.append(abs(info["distance"] - env.target_distance))
    assert min(passes) < 1.5 and max(errors) < 1.5


def test_observations_and_infos_have_the_declared_types():
    env = ShoreFollowingEnv(robot="heron", n_beams=128, laser_noise=0.5, proprio_noise=3.0)
    for obs, info in rollout(env, seed=0, steps=20):
        assert env.observation_space.contains(obs)
        assert set(info) == set(INFO_KEYS)
        for key in INFO_KEYS:
            assert np.asarray(info[key]).dtype == np.float32
            assert isinstance(info[key], np.floating | np.ndarray)
        assert info["pose"].shape == (3,) and info["current"].shape == (2,)
        assert obs["laser"].min() >= 0.3 and obs["laser"].max() <= 20.0


def test_same_seed_reproduces_the_episode_exactly():
    kwargs = dict(robot="heron", current_speed=0.4, current_direction=None, proprio_noise=0.05,
                  laser_noise=0.1, laser_dropout=0.05)
    first = rollout(ShoreFollowingEnv(**kwargs), seed=7, steps=40)
    env = ShoreFollowingEnv(**kwargs)
    rollout(env, seed=123, steps=10)  # another episode in between must not matter
    second = rollout(env, seed=7, steps=40)
    for (obs_a, info_a), (obs_b, info_b) in zip(first, second, strict=True):
        for key in obs_a:
            np.testing.assert_array_equal(obs_a[key], obs_b[key])
        for key in info_a:
            np.testing.assert_array_equal(info_a[key], info_b[key])
    other = rollout(env, seed=8, steps=1)
    assert not np.array_equal(other[0][1]["pose"], first[0][1]["pose"])


def test_random_lake_changes_per_episode_unless_seeded():
    env = ShoreFollowingEnv(n_beams=16)
    names = set()
    for seed in range(3):
        env.reset(seed=seed)
        names.add(env.lake.name)
    assert len(names) == 3
    fixed = ShoreFollowingEnv(n_beams=16, lake_seed=5)
    fixed.reset(seed=0)
    lake = fixed.lake
    fixed.reset(seed=1)
    assert fixed.lake is lake and lake.name == "random-5"


def test_peninsula_share_draws_that_share_of_peninsula_lakes_and_zero_none():
    def lake_names(**kwargs) -> list[str]:
        env = ShoreFollowingEnv(n_beams=16, **kwargs)
        env.reset(seed=0)
        names = [env.lake.name]
        for _ in range(29):
            env.reset()
            names.append(env.lake.name)
        return names

    star = lake_names()
    assert all(name.startswith("random-") for name in star)
    assert lake_names(peninsula_share=0.0) == star  # the star lakes' stream is unchanged
    assert all(name.startswith("peninsula-") for name in lake_names(peninsula_share=1.0))
    assert 5 <= sum(name.startswith("peninsula-") for name in lake_names(peninsula_share=0.5)) <= 25


def test_spawn_reversed_share_turns_that_share_of_the_spawns_round_and_zero_none():
    def along_the_line(**kwargs) -> list[bool]:
        """Per episode: does the spawn head along the follow line (shore on the right)?"""
        env = ShoreFollowingEnv(n_beams=16, spawn_lateral=0.0, **kwargs)
        heads_along = []
        for episode in range(30):
            x, y, yaw = env.reset(seed=0 if episode == 0 else None)[1]["pose"]
            line = env.lake.follow_line
            k = int(np.argmin(np.hypot(*(line - [x, y]).T)))
            dx, dy = line[(k + 1) % len(line)] - line[k]
            heads_along.append(math.cos(math.atan2(dy, dx) - yaw) > 0.0)
        return heads_along

    assert all(along_the_line()) and all(along_the_line(spawn_reversed_share=0.0))
    assert not any(along_the_line(spawn_reversed_share=1.0))
    assert 5 <= sum(along_the_line(spawn_reversed_share=0.5)) <= 25


def test_current_is_fixed_or_drawn_per_episode():
    env = ShoreFollowingEnv(n_beams=16, lake="evaluation", current_speed=0.4,
                            current_direction=math.pi / 2)
    _, info = env.reset(seed=0)
    np.testing.assert_allclose(info["current"], [0.0, 0.4], atol=1e-6)
    env = ShoreFollowingEnv(n_beams=16, lake="evaluation", current_speed=0.4,
                            current_direction=None)
    directions = set()
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert np.linalg.norm(info["current"]) == pytest.approx(0.4, rel=1e-6)
        directions.add(round(math.atan2(info["current"][1], info["current"][0]), 4))
    assert len(directions) == 3


def first_scans(seeds=range(5), **kwargs) -> np.ndarray:
    """The reset laser scans (len(seeds), 256) of the evaluation lake."""
    env = ShoreFollowingEnv(n_beams=256, lake="evaluation", **kwargs)
    return np.stack([env.reset(seed=seed)[0]["laser"] for seed in seeds])


def test_laser_dropout_and_noise():
    reference = first_scans()
    seen = reference < 19.0
    assert seen.sum() > 200
    dropped_scans = first_scans(laser_dropout=0.5)
    dropped = dropped_scans == 20.0
    assert 0.4 < dropped[seen].mean() < 0.6
    np.testing.assert_array_equal(dropped_scans[~dropped], reference[~dropped])
    error = first_scans(laser_noise=0.2)[seen] - reference[seen]
    assert 0.15 < error.std() < 0.25 and abs(error.mean()) < 0.03


@pytest.mark.parametrize(
    ("action", "problem"),
    [
        (np.zeros(3), "shape"),
        (np.zeros((1, 2)), "shape"),
        (np.array([np.nan, 0.0]), "NaN"),
        (np.array([0.0, np.inf]), "inf"),
        (np.array([-np.inf, 0.0]), "inf"),
    ],
)
def test_bad_actions_raise_value_error(action, problem):
    env = ShoreFollowingEnv(n_beams=16, lake="evaluation")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=problem):
        env.step(action)


def test_out_of_range_actions_are_clipped():
    a = ShoreFollowingEnv(n_beams=16, lake="evaluation")
    b = ShoreFollowingEnv(n_beams=16, lake="evaluation")
    a.reset(seed=0), b.reset(seed=0)
    for _ in range(5):
        obs_a, *_ = a.step(np.array([3.0, -7.0]))
        obs_b, *_ = b.step(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(obs_a["proprio"], obs_b["proprio"])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(robot="boat"), "robot"),
        (dict(damping_scale=-1.0), "damping_scale"),
        (dict(damping_scale=0.0), "damping_scale"),
        (dict(current_speed=-0.4), "current_speed"),
        (dict(current_direction=math.nan), "current_direction"),
        (dict(proprio_noise=-0.1), "proprio_noise"),
        (dict(laser_noise=-0.1), "laser_noise"),
        (dict(laser_dropout=1.0), "laser_dropout"),
        (dict(n_beams=0), "n_beams"),
        (dict(lake="pond"), "lake"),
        (dict(lake="evaluation", lake_seed=3), "lake_seed"),
        (dict(peninsula_share=1.5), "peninsula_share"),
        (dict(lake="evaluation", peninsula_share=0.5), "peninsula_share"),
        (dict(target_distance=-1.0), "target_distance"),
        (dict(target_speed=0.0), "target_speed"),
        (dict(spawn_lateral=-1.0), "spawn_lateral"),
        (dict(spawn_before_turn=math.nan), "spawn_before_turn"),
        (dict(spawn_reversed_share=-0.1), "spawn_reversed_share"),
        (dict(render_mode="human"), "render_mode"),
    ],
)
def test_invalid_constructor_kwargs_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ShoreFollowingEnv(**kwargs)


@pytest.mark.parametrize("robot", ["heron", "husky"])
@pytest.mark.parametrize("lake", ["random", "evaluation"])
def test_scripted_controller_solves_the_nominal_task(robot, lake):
    env = ShoreFollowingEnv(robot=robot, lake=lake)
    env.reset(seed=0)
    controller = ShoreFollowingController(robot, env.lidar.angles)
    episodes = [run_episode(env, controller, seed, envs.EPISODE_STEPS) for seed in range(3)]
    assert np.mean([e["reward_distance"] for e in episodes]) >= 2.0
    assert np.mean([e["reward_velocity"] for e in episodes]) >= 0.8
    assert sum(e["collisions"] for e in episodes) == 0


def test_controller_mirrors_for_a_left_hand_shore():
    """Nearest return slightly ahead of the beam at 8 m (too close): turn away from the shore."""
    angles = np.linspace(-2.2, 2.2, 256)
    proprio = np.array([0.8, 0.0, 0.0], dtype=np.float32)

    def scan(bearing: float) -> np.ndarray:
        laser = np.full(256, 20.0, dtype=np.float32)
        laser[np.argmin(np.abs(angles - bearing))] = 8.0
        return laser

    left = ShoreFollowingController("husky", angles, shore_side="left").act(scan(1.4), proprio)
    right = ShoreFollowingController("husky", angles, shore_side="right").act(scan(-1.4), proprio)
    assert right[1] > 0.1 and left[1] == pytest.approx(-right[1])
    assert left[0] == pytest.approx(right[0])


def test_render_draws_land_water_and_the_robot():
    env = ShoreFollowingEnv(robot="heron", lake="evaluation", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(24):
        env.step(np.array([0.6, 0.6], dtype=np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    colors = {tuple(c) for c in frame.reshape(-1, 3)[::7]}
    assert LAND in colors and WATER in colors
    renderer = env._renderer
    row, col = np.floor(renderer.to_pixels(np.array([env.robot.pose[:2]]))[0]).astype(int)
    assert tuple(frame[row, col]) not in (LAND, WATER)  # the robot is drawn where it is
    corner = renderer.to_pixels(np.array([[env.lake.shore[:, 0].min() - 4.0, 0.0]]))[0]
    assert tuple(frame[int(corner[0]), int(corner[1])]) == LAND
    assert ShoreFollowingEnv(n_beams=16).render() is None


def test_demo_writes_a_png(tmp_path, capsys):
    out = tmp_path / "demo.png"
    stats = demo_main(["--robot", "husky", "--steps", "40", "--out", str(out)])
    assert out.stat().st_size > 1000
    assert set(stats) >= {"reward_distance", "reward_velocity"}
    assert "reward_distance" in capsys.readouterr().out


def test_the_simulator_does_not_import_torch():
    code = "import sys, envs, envs.demo; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
