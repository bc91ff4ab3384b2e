"""Shared fixtures for the agent tests: small agents of every kind, and slices of real simulator
data in the replay convention (TorchRL ``GymEnv`` + ``InitTracker`` rollouts)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig
from tensordict import TensorDict
from torchrl.envs import InitTracker, TransformedEnv

from physdreamer import config
from physdreamer.agent import DreamerAgent, PhysDreamerAgent
from physdreamer.agent.dynamics import LearnedDynamics, load_frozen_dynamics, save_dynamics
from physdreamer.agent.dynamics.analytic import analytic_dynamics
from physdreamer.runs.environment import make_gym_env

# The test models are small: one thread is as fast as two, and it avoids OpenMP's spin-wait
# collapse (10x slower, measured) when the two cores are shared (pytest-xdist, other jobs).
torch.set_num_threads(1)
config.register()  # the schema and resolvers every composed config needs

ROOT = Path(__file__).resolve().parents[1]
#: what ``launch.py`` runs under in the tests: offline, one OpenMP thread, unbuffered output
LAUNCH_ENV = {
    **os.environ,
    "WANDB_MODE": "offline",
    "HYDRA_FULL_ERROR": "0",
    "OMP_NUM_THREADS": "1",
    "PYTHONUNBUFFERED": "1",
}
ENV_IDS = {"heron": "ShoreFollowing-Heron-v0", "husky": "ShoreFollowing-Husky-v0"}
ROBOTS = tuple(ENV_IDS)
SLOTS = ("learned", "frozen", "analytic")
AGENTS = ("physdreamer", "dreamer", "dreamer_proprio")
#: small sizes: every agent test runs in seconds
SMALL = dict(
    env_stoch=6,
    env_deter=24,
    env_hidden=24,
    cnn_depth=4,
    reward_layers=1,
    reward_units=24,
    value_layers=1,
    value_units=24,
    actor_layers=2,
    actor_units=24,
    horizon=5,
)
#: the default's learning options (conf/agent/physdreamer.yaml)
ROBUST = dict(
    actor="bounded_normal",
    entropy_scale=3e-4,
    return_norm=True,
    reward_head="twohot",
    value_head="twohot",
    slow_value_rate=0.02,
    kl_free_mode="per_step",
    kl_balance=0.8,
    free_nats_env=1.0,
    laser_target="range",
    laser_std=0.1,
    explore_noise=0.0,
)
SMALL_DYNAMICS = dict(stoch=4, deter=16, hidden=16, decoder_units=24)


def compose_cfg(*overrides: str) -> DictConfig:
    """The run config ``launch.py overrides`` would get (not validated)."""
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def launch(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``launch.py args`` run to completion, as a user runs it; stdout and stderr as text."""
    return subprocess.run(
        [sys.executable, "launch.py", *args],
        cwd=ROOT,
        env=LAUNCH_ENV,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def ok(result: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    """``result``, asserted to have exited 0 (the tail of its output otherwise)."""
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def start_launch(*args: str, stderr: int = subprocess.DEVNULL) -> subprocess.Popen:
    """``launch.py args`` in the background, in a process group of its own (``os.killpg``
    reaches its launcher's workers); stdout discarded, ``stderr`` (e.g. ``subprocess.PIPE``)
    as text."""
    return subprocess.Popen(
        [sys.executable, "launch.py", *args],
        cwd=ROOT,
        env=LAUNCH_ENV,
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        text=True,
        start_new_session=True,
    )


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``--dist loadgroup``), the tests of a module that use one of its
    module-scoped fixtures (a trained run folder, a report) go to one worker, which builds the
    fixture once; the other tests spread over the workers one by one."""
    for item in items:
        defs = item._fixtureinfo.name2fixturedefs
        if any(defs[name][-1].scope == "module" for name in item.fixturenames if name in defs):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


#: open-loop comparisons with the simulator's robots: no shore, 20 s at 12 Hz, a new action
#: every 1 s, the robots starting at this world-frame heading (rad)
OPEN_WATER = np.zeros((0, 2, 2))
START_HEADING = 0.8
STEPS, HOLD = 240, 12


def held_actions(batch: int) -> np.ndarray:
    """Uniform actions in [-1, 1] (seed 7), each held ``HOLD`` steps: ``[STEPS, batch, 2]``."""
    rng = np.random.default_rng(7)
    return np.repeat(rng.uniform(-1, 1, (STEPS // HOLD, batch, 2)), HOLD, axis=0)


def simulate(sims: list, actions: np.ndarray) -> np.ndarray:
    """Each robot of ``sims`` driven by its column of ``actions [T, B, 2]``: ``(u, v, r)``
    ``[T, B, 3]``."""
    simulated = []
    for action in actions:
        for sim, a in zip(sims, action, strict=True):
            sim.step(*a)
        simulated.append([sim.body_velocity for sim in sims])
    return np.array(simulated)


def predict(model, state, belief, actions: np.ndarray) -> np.ndarray:
    """``model.prior_step`` from ``(state, belief)`` under ``actions [T, B, 2]``: ``[T, B, 3]``."""
    predicted = []
    with torch.no_grad():
        for action in torch.from_numpy(actions).float():
            _, _, state, belief = model.prior_step(state, belief, action)
            predicted.append(state.numpy())
    return np.array(predicted)


def assert_tracks(simulated: np.ndarray, predicted: np.ndarray, tolerance: float = 0.02) -> None:
    """The robots moved (|u| and |r| above 0.5 somewhere for each) and the prediction stays
    within ``tolerance`` of the simulation in every component at every step."""
    assert np.abs(simulated).max(axis=(0, 1))[[0, 2]].min() > 0.5, "the robots barely moved"
    max_error = np.abs(simulated - predicted).max(axis=(0, 1))
    assert (max_error <= tolerance).all(), f"max |Δu|, |Δv|, |Δr| = {max_error}"


def random_actions(steps: int, seed: int, hold: int = 10) -> torch.Tensor:
    """Piecewise-constant uniform actions ``[steps, 2]`` in [-1, 1], each held ``hold`` steps."""
    generator = torch.Generator().manual_seed(seed)
    pieces = torch.rand(steps // hold + 1, 2, generator=generator) * 2 - 1
    return pieces.repeat_interleave(hold, 0)[:steps]


def collect(robot: str, steps: int, seed: int = 0, hold: int = 10) -> TensorDict:
    """A ``steps``-long rollout ``[steps]`` of the simulator under :func:`random_actions`, with
    resets every 500 steps (the registered episode length)."""
    import envs  # noqa: F401  (registers the ids)

    env = TransformedEnv(make_gym_env(ENV_IDS[robot], {}), InitTracker())
    env.set_seed(seed)
    actions = iter(random_actions(steps, seed, hold))

    def policy(td):
        return td.set("action", next(actions))

    rollout = env.rollout(steps, policy, break_when_any_done=False)
    env.close()
    return rollout


def slices(rollout: TensorDict, batch: int, length: int, seed: int = 0) -> TensorDict:
    """``[batch, length]`` windows of ``rollout`` that do not cross an episode boundary."""
    episode = rollout["is_init"].reshape(-1).long().cumsum(0)
    starts = torch.arange(rollout.shape[0] - length + 1)
    starts = starts[episode[starts] == episode[starts + length - 1]]
    generator = torch.Generator().manual_seed(seed)
    chosen = starts[torch.randperm(len(starts), generator=generator)[:batch]]
    return torch.stack([rollout[s : s + length] for s in chosen.tolist()]).contiguous()


@pytest.fixture(scope="session")
def rollouts() -> dict[str, TensorDict]:
    """600 steps per robot (one episode start inside)."""
    return {robot: collect(robot, 600, seed=1) for robot in ROBOTS}


@pytest.fixture(scope="session")
def sim_batch(rollouts):
    """``sim_batch(robot, batch=4, length=12)``: a fixed batch of real simulator data."""

    def make(robot: str = "heron", batch: int = 4, length: int = 12, seed: int = 0) -> TensorDict:
        return slices(rollouts[robot], batch, length, seed)

    return make


def make_dynamics(slot: str, robot: str, tmp_path) -> torch.nn.Module:
    """A small learned model, the same loaded frozen from a checkpoint, or the analytic one."""
    if slot == "analytic":
        return analytic_dynamics(robot)
    dynamics = LearnedDynamics(**SMALL_DYNAMICS)
    if slot == "learned":
        return dynamics
    path = tmp_path / f"{robot}_dynamics.pt"
    save_dynamics(dynamics, path, robot)
    return load_frozen_dynamics(path, robot=robot)


def make_agent(kind: str, slot: str | None = None, robot: str = "heron", tmp_path=None, **kw):
    """A small agent: ``kind`` in :data:`AGENTS`; ``slot`` for PhysDreamer."""
    sizes = SMALL | kw
    if kind == "physdreamer":
        return PhysDreamerAgent(make_dynamics(slot, robot, tmp_path), **sizes)
    return DreamerAgent(use_proprio=kind == "dreamer_proprio", **sizes)
