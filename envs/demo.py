"""One episode of the scripted shore-following controller: writes the rendered last frame (with
the trail) as a PNG and prints the mean reward components.

    python -m envs.demo --robot heron --out outputs/demo.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

from envs import EPISODE_STEPS, ShoreFollowingController, ShoreFollowingEnv
from envs.shore_following import LAKE_KINDS


def run_episode(
    env: ShoreFollowingEnv, controller: ShoreFollowingController, seed: int, steps: int
) -> dict[str, float]:
    """Run the controller for ``steps`` steps; mean reward components, |error| and collisions."""
    obs, _ = env.reset(seed=seed)
    controller.reset()
    totals = {"reward_distance": 0.0, "reward_velocity": 0.0, "abs_error": 0.0, "collisions": 0.0}
    for _ in range(steps):
        obs, _, _, _, info = env.step(controller.act(obs["laser"], obs["proprio"]))
        totals["reward_distance"] += float(info["reward_distance"])
        totals["reward_velocity"] += float(info["reward_velocity"])
        totals["abs_error"] += abs(float(info["distance"]) - env.target_distance)
        totals["collisions"] += float(info["collision"])
    return {k: v / steps if k != "collisions" else v for k, v in totals.items()}


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=("heron", "husky"), default="heron")
    parser.add_argument("--lake", choices=LAKE_KINDS, default="evaluation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=EPISODE_STEPS)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo.png"))
    args = parser.parse_args(argv)

    env = ShoreFollowingEnv(robot=args.robot, lake=args.lake, render_mode="rgb_array")
    env.reset(seed=args.seed)
    controller = ShoreFollowingController(args.robot, env.lidar.angles, env.target_distance,
                                          env.target_speed)
    stats = run_episode(env, controller, args.seed, args.steps)
    frame = env.render()

    import matplotlib.image

    args.out.parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(args.out, frame)
    print(f"{args.robot} on {env.lake.name}, {args.steps} steps, seed {args.seed}: "
          + ", ".join(f"{k} {v:.3f}" for k, v in stats.items()))
    print(f"wrote {args.out} ({frame.shape[1]}x{frame.shape[0]} px)")
    return stats


if __name__ == "__main__":
    main()
