#!/usr/bin/env python
"""Play a policy headless and write an H.264 MP4 with a camera that tracks the robot.

Examples:
  MUJOCO_GL=egl python scripts/play.py --policy export/anymal_c/teacher_flat.pt --seconds 10 \\
      --video walk.mp4 --command 0.6,0,0
  python scripts/play.py --policy export/anymal_c/teacher_rough.pt --terrain stairs:step_height=0.12 \\
      --video stairs.mp4
  # film episode 34 of `evaluate.py --terrain T --episodes 64 --seed 7` (a failure in its --per-episode CSV)
  python scripts/play.py --policy export/anymal_c/teacher_rough.pt --terrain T --episodes 64 --seed 7 \\
      --episode 34 --video ep34.mp4    # T = hills:amplitude=1.0,roughness=0.03,frequency=0.6
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v2 as imageio  # noqa: E402
import mujoco  # noqa: E402

from legged_lbc.config import ConfigError  # noqa: E402
from legged_lbc.env import LeggedEnv  # noqa: E402
from legged_lbc.eval.evaluation import eval_env_config, evaluate, parse_command  # noqa: E402
from legged_lbc.learning.policy import checkpoint_train_config, load_policy  # noqa: E402
from legged_lbc.mdp.terrain_stage import parse_terrain  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True, help="teacher checkpoint (.pt)")
    parser.add_argument("--terrain", default="flat", help="flat or one terrain spec TYPE[:key=value,...] "
                        "(as in evaluate.py; on terrain the default command is 0.6 m/s forward)")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--video", required=True, help="output .mp4")
    parser.add_argument("--command", help="fixed command vx,vy,wz (default: drawn every 5 s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=1, help="simulate this many episodes, as evaluate.py "
                        "--episodes with the same --seed does (the same rollouts), and film one of them")
    parser.add_argument("--episode", type=int, default=0, help="which of the --episodes to film (0-based, the "
                        "row of evaluate.py --per-episode)")
    parser.add_argument("--nominal", action="store_true", help="nominal dynamics (as evaluate.py --nominal)")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("overrides", nargs="*", help="env config overrides env.key=value (as in evaluate.py)")
    args = parser.parse_args(argv)
    try:
        if args.terrain.strip() != "flat":
            specs, is_curriculum = parse_terrain(args.terrain)
            if is_curriculum or len(specs) != 1:
                raise ConfigError(f"--terrain must be one terrain spec TYPE[:key=value,...], got {args.terrain!r}")
        if not 0 <= args.episode < args.episodes:
            raise ConfigError(f"--episode must be in [0, --episodes) = [0, {args.episodes}), got {args.episode}")
        cfg = checkpoint_train_config(args.policy, args.overrides)
        env = LeggedEnv(eval_env_config(cfg.env, args.episodes, args.seconds, args.seed, terrain=args.terrain,
                                        nominal=args.nominal))
    except (ConfigError, ValueError) as exc:
        parser.error(str(exc))
    policy = load_policy(args.policy, env)
    k = args.episode
    model, data = env.sim.models[k], env.sim.datas[k]
    renderer = mujoco.Renderer(model, args.height, args.width)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = model.body(env.robot.cfg.base_body).id
    cam.distance, cam.elevation, cam.azimuth = 2.5, -20.0, 120.0
    fps = round(1.0 / env.dt)
    writer = imageio.get_writer(args.video, fps=fps, codec="libx264", quality=7, macro_block_size=8)

    shown_tile: list = [None]

    def frame(e: LeggedEnv) -> None:
        e.sim.sync([k])      # the batch state into env k's MjData
        tile = e.terrain_stage.tiles[k] if e.terrain_stage.heightfield else None
        if tile is not shown_tile[0]:   # a new heightfield tile (reset): upload it to the GPU
            mujoco.mjr_uploadHField(model, renderer._mjr_context, e.terrain_stage.hfield_id)
            shown_tile[0] = tile
        renderer.update_scene(data, cam)
        writer.append_data(renderer.render())

    result = evaluate(env, policy, args.seconds, parse_command(args.command), on_step=frame)
    writer.close()
    renderer.close()
    env.close()
    filmed = {name: values[k] for name, values in result.per_episode.items()}
    print(json.dumps({"video": args.video, "episode": k, "filmed_episode": filmed, **result.as_dict()}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
