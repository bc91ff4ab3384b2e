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
    ``action_noise``: std of Gaussian noise added to the controller's actions (clipped).
    ``hold`` > 1 makes it act at an agent's rate (an action repeat): the action is chosen every
    ``hold`` env steps of the episode and held in between (``segment`` a multiple of it)."""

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
        hold: int = 1,
    ):
        super().__init__()
        from envs.controllers import ShoreFollowingController

        if not 0.0 <= random_segments <= 1.0 or hold < 1 or segment % hold:
            raise ValueError(
                f"need random_segments in [0, 1] and a segment that is a multiple of hold >= 1, "
                f"got {random_segments}, segment {segment}, hold {hold}"
            )
        self._make = partial(ShoreFollowingController, robot, angles, target_speed=target_speed)
        self._controllers: list = []
        self.random_segments, self.segment = random_segments, segment
        self.action_noise, self.hold = action_noise, hold
        self._rng = np.random.default_rng(seed)
        self._steps: list[int] = []  # per env: steps since its episode began
        self._held: list[np.ndarray | None] = []  # per env: its segment's random action
        self._last: list[np.ndarray] = []  # per env: the action being held

    def _decide(self, i: int, laser: np.ndarray, proprio: np.ndarray) -> np.ndarray:
        """Env ``i``'s action at a decision: the controller's, with noise, or the segment's
        held random action."""
        action = self._controllers[i].act(laser, proprio)
        if self.action_noise > 0:
            noise = self._rng.normal(0.0, self.action_noise, 2)
            action = np.clip(action + noise, -1.0, 1.0)
        if self.random_segments > 0:
            if self._steps[i] % self.segment == 0:
                random = self._rng.random() < self.random_segments
                self._held[i] = self._rng.uniform(-1, 1, 2).astype(np.float32) if random else None
            if self._held[i] is not None:
                action = self._held[i]
        return action

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        laser = td["laser"].reshape(-1, td["laser"].shape[-1]).cpu().numpy()
        proprio = td["proprio"].reshape(-1, 3).cpu().numpy()
        is_init = td["is_init"].reshape(-1).cpu().numpy()
        while len(self._controllers) < len(laser):
            self._controllers.append(self._make())
            self._steps.append(0)
            self._held.append(None)
            self._last.append(np.zeros(2, dtype=np.float32))
        for i in range(len(laser)):
            if is_init[i]:
                self._controllers[i].reset()
                self._steps[i] = 0
            if self._steps[i] % self.hold == 0:
                self._last[i] = self._decide(i, laser[i], proprio[i])
            self._steps[i] += 1
        actions = np.stack(self._last[: len(laser)]).astype(np.float32)
        td["action"] = torch.from_numpy(actions).reshape(*td.batch_size, 2).to(td.device)
        return td


def scripted_policy(
    robot: DictConfig,
    random_segments: float = 0.0,
    seed: int = 0,
    action_noise: float = 0.0,
    segment: int = HELD_SEGMENT,
    hold: int = 1,
) -> ScriptedPolicy:
    """The scripted controller of ``robot``, for the simulator's beam layout (with random
    segments and a hold: see :class:`ScriptedPolicy`)."""
    from envs.lidar import beam_angles

    return ScriptedPolicy(
        robot.name,
        beam_angles(robot.n_beams),
        target_speed=robot.target_speed,
        random_segments=random_segments,
        segment=segment,
        seed=seed,
        action_noise=action_noise,
        hold=hold,
    )
