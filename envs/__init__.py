"""The shore-following simulator (docs/design.md §3), independent of torch.

Importing the package registers ``ShoreFollowing-Heron-v0`` and ``ShoreFollowing-Husky-v0``
(``max_episode_steps=500``) with Gymnasium.
"""

import gymnasium

from envs.controllers import ShoreFollowingController
from envs.lakes import Lake, evaluation_lake, held_out_lake, random_lake, validate_lake
from envs.lidar import Lidar
from envs.params import CONTROL_DT, SUBSTEP_DT, SUBSTEPS, HeronParams, HuskyParams, Perturbation
from envs.render import LakeRenderer
from envs.robots import Heron, Husky, Robot, make_robot
from envs.shore_following import ShoreFollowingEnv, distance_reward, velocity_reward

EPISODE_STEPS = 500
ENV_IDS = {"heron": "ShoreFollowing-Heron-v0", "husky": "ShoreFollowing-Husky-v0"}

for _robot, _env_id in ENV_IDS.items():
    gymnasium.register(
        id=_env_id,
        entry_point="envs.shore_following:ShoreFollowingEnv",
        max_episode_steps=EPISODE_STEPS,
        kwargs={"robot": _robot},
    )

__all__ = [
    "CONTROL_DT",
    "ENV_IDS",
    "EPISODE_STEPS",
    "SUBSTEPS",
    "SUBSTEP_DT",
    "Heron",
    "HeronParams",
    "Husky",
    "HuskyParams",
    "Lake",
    "LakeRenderer",
    "Lidar",
    "Perturbation",
    "Robot",
    "ShoreFollowingController",
    "ShoreFollowingEnv",
    "distance_reward",
    "evaluation_lake",
    "held_out_lake",
    "make_robot",
    "random_lake",
    "validate_lake",
    "velocity_reward",
]
