"""The simulator as a TorchRL environment: ``GymEnv`` on a registered ``ShoreFollowing`` id,
with the reward components read from ``info`` and the agent's recurrent keys primed."""

from __future__ import annotations

from functools import partial

import numpy as np
import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, EnvBase, InitTracker, SerialEnv, Transform, TransformedEnv
from torchrl.envs.gym_like import default_info_dict_reader
from torchrl.envs.libs.gym import GymEnv

from physdreamer.config import HELD_SEGMENT

INFO_SPEC = Composite(
    reward_distance=Unbounded(()),
    reward_velocity=Unbounded(()),
    distance=Unbounded(()),
    collision=Unbounded(()),
    pose=Unbounded((3,)),
    shape=(),
)


def env_kwargs(robot: DictConfig, perturbation: DictConfig, lake: str = "random") -> dict:
    """Constructor kwargs of ``envs.ShoreFollowingEnv`` from the robot and perturbation groups."""
    kwargs = {k: v for k, v in perturbation.items() if k != "name"}
    return dict(n_beams=robot.n_beams, target_speed=robot.target_speed, lake=lake, **kwargs)


def make_gym_env(env_id: str, kwargs: dict) -> GymEnv:
    """One simulator wrapped by TorchRL, the reward components read from ``info``."""
    import envs  # noqa: F401  (registers the ids; also needed in spawned workers)

    env = GymEnv(env_id, **kwargs)
    env.set_info_dict_reader(default_info_dict_reader(list(INFO_SPEC.keys()), spec=INFO_SPEC))
    return env


def make_env(
    robot: DictConfig,
    perturbation: DictConfig,
    *,
    lake: str = "random",
    seed: int = 0,
    num_envs: int = 1,
    transforms: tuple[Transform, ...] = (),
    device: torch.device | str = "cpu",
    **overrides,
) -> EnvBase:
    """``TransformedEnv(GymEnv | SerialEnv(num_envs), InitTracker + transforms)``, seeded.

    ``transforms`` usually holds the agent's ``primer()`` so its recurrent keys reset with the env;
    ``overrides`` are further ``ShoreFollowingEnv`` kwargs (e.g. ``spawn_lateral=0.0``).
    """
    kwargs = env_kwargs(robot, perturbation, lake) | overrides
    factory = partial(make_gym_env, robot.env_id, kwargs)
    base = factory() if num_envs == 1 else SerialEnv(num_envs, factory)
    env = TransformedEnv(base, Compose(InitTracker(), *transforms), device=device)
    env.set_seed(seed)
    return env


class ScriptedPolicy(TensorDictModuleBase):
    """The simulator's scripted shore-following controller as a TorchRL policy: reads
    ``laser``, ``proprio`` and ``is_init`` (resets its integrator), writes ``action``.
    A reference line in plots and a data-collection policy for dynamics pretraining.

    ``random_segments`` > 0 makes it a data-collection mix: the episode is cut into segments
    of ``segment`` steps, and each segment, with that probability, holds one uniform random
    action instead of following the controller, so the data cover the whole action space
    (spins, stops, reversing, full thrust) and the transitions back to cruising.
    ``action_noise``: std of Gaussian noise added to the controller's actions (clipped)."""

    in_keys = ["laser", "proprio", "is_init"]
    out_keys = ["action"]

    def __init__(
        self,
        robot: str,
        angles: np.ndarray,
        target_speed: float | None = None,
        random_segments: float = 0.0,
        segment: int = HELD_SEGMENT,
        seed: int = 0,
        action_noise: float = 0.0,
    ):
        super().__init__()
        from envs.controllers import ShoreFollowingController

        if not 0.0 <= random_segments <= 1.0 or segment < 1:
            raise ValueError(f"need random_segments in [0, 1], segment >= 1: {random_segments}")
        self._make = partial(ShoreFollowingController, robot, angles, target_speed=target_speed)
        self._controllers: list = []
        self.random_segments, self.segment = random_segments, segment
        self.action_noise = action_noise
        self._rng = np.random.default_rng(seed)
        self._steps: list[int] = []
        self._held: list[np.ndarray | None] = []

    def _random_override(self, i: int, is_init: bool) -> np.ndarray | None:
        """The held random action of env ``i`` for this step, or None (follow the controller)."""
        if is_init:
            self._steps[i] = 0
        if self._steps[i] % self.segment == 0:
            random = self._rng.random() < self.random_segments
            self._held[i] = self._rng.uniform(-1, 1, 2).astype(np.float32) if random else None
        self._steps[i] += 1
        return self._held[i]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        laser = td["laser"].reshape(-1, td["laser"].shape[-1]).cpu().numpy()
        proprio = td["proprio"].reshape(-1, 3).cpu().numpy()
        is_init = td["is_init"].reshape(-1).cpu().numpy()
        while len(self._controllers) < len(laser):
            self._controllers.append(self._make())
            self._steps.append(0)
            self._held.append(None)
        actions = np.empty((len(laser), 2), dtype=np.float32)
        for i, controller in enumerate(self._controllers[: len(laser)]):
            if is_init[i]:
                controller.reset()
            actions[i] = controller.act(laser[i], proprio[i])
            if self.action_noise > 0:
                noise = self._rng.normal(0.0, self.action_noise, 2)
                actions[i] = np.clip(actions[i] + noise, -1.0, 1.0)
            if self.random_segments > 0:
                held = self._random_override(i, bool(is_init[i]))
                if held is not None:
                    actions[i] = held
        td["action"] = torch.from_numpy(actions).reshape(*td.batch_size, 2).to(td.device)
        return td


def scripted_policy(
    robot: DictConfig,
    random_segments: float = 0.0,
    seed: int = 0,
    action_noise: float = 0.0,
    segment: int = HELD_SEGMENT,
) -> ScriptedPolicy:
    """The scripted controller of ``robot``, for the simulator's beam layout (with random
    segments: see :class:`ScriptedPolicy`)."""
    from envs.lidar import beam_angles

    return ScriptedPolicy(
        robot.name,
        beam_angles(robot.n_beams),
        target_speed=robot.target_speed,
        random_segments=random_segments,
        segment=segment,
        seed=seed,
        action_noise=action_noise,
    )
