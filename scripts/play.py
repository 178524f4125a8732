#!/usr/bin/env python
"""Play a policy headless and write an H.264 MP4 with a camera that follows the robot.

The video shows the robot's real meshes (where its package ships them; `--primitives` for the collision
shapes), heightfield terrain shaded by height with dark step edges, and the commanded (green) vs measured
(blue) base velocity as arrows and text (`--no-overlay` to hide). It prints the evaluation metrics as JSON,
with `video_stats` (frames, fps, render time per frame). Rendering: legged_lbc/eval/video.py.

A checkpoint (.pt) plays in the training env, as evaluate.py runs it. An exported policy (.onnx) plays through
the deploy runner (legged_lbc/deploy/runner.py), as sim2sim.py runs it: in our own model of the robot, or with
--mjcf FILE in another MuJoCo model of it (e.g. MuJoCo Menagerie's ANYmal C), driven by our actuator model and
shown with its own collision geoms; always nominal dynamics (no randomization; overrides do not apply).

Examples:
  MUJOCO_GL=egl python scripts/play.py --policy export/anymal_c/teacher_flat.pt --seconds 10 \\
      --video walk.mp4 --command 0.6,0,0
  python scripts/play.py --policy export/anymal_c/teacher_rough.pt --terrain stairs:step_height=0.12 \\
      --video stairs.mp4
  # the deployed network in Menagerie's ANYmal C (sim-to-sim), and in our model
  python scripts/play.py --policy export/anymal_c/student.onnx \\
      --mjcf ../shared/reference/menagerie_anymal_c/anymal_c.xml --command 0.6,0,0 --video menagerie.mp4
  python scripts/play.py --policy export/anymal_c/student.onnx --command 0.6,0,0 --video ours.mp4
  # film episode 34 of `evaluate.py --terrain T --episodes 64 --seed 7` (a failure in its --per-episode CSV)
  python scripts/play.py --policy export/anymal_c/teacher_rough.pt --terrain T --episodes 64 --seed 7 \\
      --episode 34 --video ep34.mp4    # T = hills:amplitude=1.0,roughness=0.03,frequency=0.6
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from legged_lbc.config import ConfigError  # noqa: E402
from legged_lbc.env import LeggedEnv  # noqa: E402
from legged_lbc.eval.evaluation import eval_env_config, evaluate, parse_command  # noqa: E402
from legged_lbc.eval.video import EnvRenderer, VideoWriter  # noqa: E402
from legged_lbc.mdp.terrain_stage import parse_terrain  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True, help="teacher or student checkpoint (.pt), or an exported "
                        "policy (.onnx: through the deploy runner)")
    parser.add_argument("--mjcf", help="with an .onnx policy: play in this MuJoCo model of the robot (MJCF file; "
                        "default: our own model)")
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
    parser.add_argument("--fps", type=float, help="video frame rate (default: one frame per policy step, 50 fps); "
                        "lower rates film every k-th step (25: half the rendering time)")
    parser.add_argument("--primitives", action="store_true", help="show the robot's collision primitives "
                        "instead of its meshes")
    parser.add_argument("--no-overlay", action="store_true", help="no velocity arrows and text")
    parser.add_argument("overrides", nargs="*", help="env config overrides env.key=value (as in evaluate.py)")
    args = parser.parse_args(argv)
    try:
        if args.terrain.strip() != "flat":
            specs, is_curriculum = parse_terrain(args.terrain)
            if is_curriculum or len(specs) != 1:
                raise ConfigError(f"--terrain must be one terrain spec TYPE[:key=value,...], got {args.terrain!r}")
        if args.fps is not None and args.fps <= 0:
            raise ConfigError(f"--fps must be positive, got {args.fps}")
        if not 0 <= args.episode < args.episodes:
            raise ConfigError(f"--episode must be in [0, --episodes) = [0, {args.episodes}), got {args.episode}")
        env, policy = _make_env(args)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        parser.error(str(exc))
    k = args.episode
    # Filmed from a render model of env k (robot meshes, shaded terrain, velocity overlay): the env's own
    # models are not touched, so the rollouts are those of evaluate.py.
    policy_fps = 1.0 / env.dt
    stride = max(1, round(policy_fps / args.fps)) if args.fps else 1
    fps = policy_fps / stride
    renderer = EnvRenderer(env, k, args.width, args.height, meshes=not args.primitives, overlay=not args.no_overlay,
                           frame_dt=stride * env.dt)
    writer = VideoWriter(args.video, fps=fps)
    steps, render_s = [0], [0.0]

    def frame(e) -> None:
        steps[0] += 1
        if (steps[0] - 1) % stride:
            return
        t0 = time.perf_counter()
        image = renderer.render()
        render_s[0] += time.perf_counter() - t0
        writer.append(image)

    t_start = time.perf_counter()
    result = evaluate(env, policy, args.seconds, parse_command(args.command), on_step=frame)
    wall = time.perf_counter() - t_start
    writer.close()
    renderer.close()
    env.close()
    n = writer.frames
    video = {"frames": n, "fps": round(fps, 3), "width": args.width, "height": args.height,
             "robot_meshes": renderer.num_mesh_geoms > 0,
             "render_ms_per_frame": round(1e3 * render_s[0] / max(n, 1), 2),
             "frames_per_second": round(n / max(wall, 1e-9), 2)}   # all in: physics, policy, render, encode
    filmed = {name: values[k] for name, values in result.per_episode.items()}
    out = {"video": args.video, "episode": k, "filmed_episode": filmed, "video_stats": video, **result.as_dict()}
    model = getattr(env.robot, "info", None)     # a Sim2SimEnv's model facts (frame fit, timestep, mass, ...)
    if model is not None:
        out["model"] = model
    print(json.dumps(out, indent=2))
    return 0


def _make_env(args):
    """(env, policy): the training env and the checkpoint's policy, or for an .onnx file a `Sim2SimEnv` in our
    model or --mjcf's and the runner."""
    if args.policy.endswith(".onnx"):
        from legged_lbc.eval.sim2sim import OURS, Sim2SimEnv

        if args.overrides:
            raise ConfigError(f"an .onnx policy plays with nominal dynamics and no env config: overrides "
                              f"{args.overrides} are for .pt checkpoints")
        env = Sim2SimEnv(args.policy, args.mjcf or OURS, args.episodes, args.terrain, args.seed)
        return env, env.policy()
    if args.mjcf:
        raise ConfigError("--mjcf needs an exported policy (.onnx): export the checkpoint first with "
                          "scripts/export_onnx.py --policy CKPT --out policy.onnx")
    from legged_lbc.learning.policy import checkpoint_train_config, load_policy

    cfg = checkpoint_train_config(args.policy, args.overrides)
    env = LeggedEnv(eval_env_config(cfg.env, args.episodes, args.seconds, args.seed, terrain=args.terrain,
                                    nominal=args.nominal))
    return env, load_policy(args.policy, env)


if __name__ == "__main__":
    sys.exit(main())
