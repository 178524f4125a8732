#!/usr/bin/env python
"""Evaluate a policy deterministically (no exploration noise) over parallel episodes.

--policy takes a training checkpoint (.pt, teacher or student), an exported .onnx file (run through the
torch-free deploy runner in our own model, nominal dynamics) or 'ftg' (the floor: the motion primitives with
zero residuals, in the rough teacher's env).

Commands are drawn by the seed from the evaluation ranges |vx| <= 1.0, |vy| <= 0.5, |wz| <= 1.0 (a new
one every 5 s), or fixed with --command. Metrics: success_rate (no fall for the whole episode and progress
along the commands of at least half the commanded distance), fall_rate, mean_lin_vel_error (|v_xy - v_cmd| in the base frame, m/s) and mean_yaw_rate_error (rad/s),
both averaged over time and episodes, skipping the first second after each command change.

--terrain TYPE[:key=value,...] fixes the terrain (types in terrains/*.yaml; unset parameters take their
defaults; stairs without a direction: half the episodes up, half down). On such terrain the default command
is 0.6 m/s forward, across the features, and success also needs progress along the commanded direction of
at least half the commanded speed x the time (mean_progress_m is reported). With ωz = 0 commanded, ωz steers
back to the start heading, ωz = heading_gain x heading error (legged_gym's heading command; --no-heading-hold
keeps ωz = 0 except on stairs, which steer to the stair direction as in training). --push N holds a lateral
N-newton force on the base in the middle of the episodes, for --push-duration seconds (default 5). On terrain, slow_rate is the share of episodes
that did not fall but progressed too little; --per-episode FILE.csv writes each episode's success, fall time,
progress and lowest foot friction (which episodes fail, and how).

The episodes keep the policy's training randomization (friction per foot, mass, CoM, motor strength, encoder
offsets, observation noise; no random pushes). --nominal evaluates the nominal robot instead (legged_gym's and
Isaac Lab's play setting): no domain randomization, every terrain tile at its type's mean friction.

Several --policy (teachers and students) and/or several --terrain give one side-by-side table (markdown; --json
writes every cell's metrics), all policies on the same seeded episodes; --both-protocols evaluates each terrain
with the training randomization and nominal.

Examples:
  python scripts/evaluate.py --policy export/anymal_c/teacher_rough.pt --policy export/anymal_c/student.pt \\
      --terrain stairs:step_height=0.12,step_width=0.3 --terrain flat --both-protocols --markdown table.md
  python scripts/evaluate.py --policy export/anymal_c/teacher_flat.pt --terrain flat --episodes 64 --seconds 10
  python scripts/evaluate.py --policy export/anymal_c/student.onnx --policy ftg --terrain flat
  python scripts/evaluate.py --policy export/anymal_c/student.pt --terrain flat --nominal env.latency.action_steps=[2,2]
  python scripts/evaluate.py --policy runs/rough/model_2000.pt --terrain stairs:step_height=0.1,step_width=0.3
  python scripts/evaluate.py --policy runs/rough/model_2000.pt --terrain hills:amplitude=1.0 --push 150
  python scripts/evaluate.py --policy export/anymal_c/teacher_rough.pt --terrain hills:amplitude=1.0 --per-episode h.csv
  python scripts/evaluate.py --policy export/anymal_c/teacher_rough.pt --terrain hills:amplitude=1.0 --nominal
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from legged_lbc.config import ConfigError
from legged_lbc.eval.compare import compare_policies, markdown_table
from legged_lbc.eval.evaluation import PUSH_DURATION_S, parse_command
from legged_lbc.eval.policies import ONNX, check_policies, evaluate_policy, policy_kind
from legged_lbc.learning.checkpoint import CheckpointError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True, action="append",
                        help="a teacher or student checkpoint (.pt), an exported .onnx or 'ftg'; repeat to compare "
                             "several side by side")
    parser.add_argument("--terrain", action="append",
                        help="flat (default, a plane) or a terrain spec TYPE[:key=value,...], "
                             "e.g. stairs:step_height=0.12,step_width=0.3; repeat for several")
    parser.add_argument("--push", type=float, default=0.0, metavar="N",
                        help="lateral force (N) on the base mid-episode")
    parser.add_argument("--push-duration", type=float, default=PUSH_DURATION_S, metavar="S",
                        help=f"how long --push acts (s; default {PUSH_DURATION_S:g})")
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--command", help="fixed command vx,vy,wz")
    parser.add_argument("--no-heading-hold", action="store_true",
                        help="on terrain, do not steer a straight command back to the start heading")
    parser.add_argument("--nominal", action="store_true", help="nominal dynamics: no domain randomization, "
                        "terrain tiles at their mean friction (default: the training randomization, no pushes)")
    parser.add_argument("--both-protocols", action="store_true",
                        help="evaluate each terrain with the training randomization and with --nominal")
    parser.add_argument("--markdown", metavar="MD", help="several policies or terrains: also write the table here")
    parser.add_argument("--suite", metavar="YAML", help="run the evaluation suite (e.g. configs/eval_suite.yaml) for "
                        "every --policy: report.json, report.md and plots in --out")
    parser.add_argument("--out", metavar="DIR", help="output folder of --suite")
    parser.add_argument("--mjcf", metavar="FILE", help="with --suite: run the (.onnx) policies through the deploy "
                        "runner in this MuJoCo model (sim-to-sim; terrain, speed and push axes, nominal dynamics)")
    parser.add_argument("--json", help="also write the metrics here")
    parser.add_argument("--per-episode", metavar="CSV", help="also write one row per episode here")
    parser.add_argument("overrides", nargs="*", help="env config overrides env.key=value")
    args = parser.parse_args(argv)
    if args.suite:
        from legged_lbc.eval.suite import load_suite, run_suite

        if not args.out:
            parser.error("--suite needs --out DIR")
        try:
            suite = load_suite(args.suite)
            for p in args.policy:
                if not args.mjcf:
                    check_policies([p])
                elif not (p.endswith(".onnx") and Path(p).is_file()):
                    raise ConfigError(f"--mjcf runs exported policies: '{p}' is not an existing .onnx file")
            if args.mjcf and not Path(args.mjcf).is_file():
                raise ConfigError(f"--mjcf '{args.mjcf}' does not exist")
        except (ConfigError, CheckpointError, ValueError) as exc:
            parser.error(str(exc))
        run_suite(suite, args.policy, args.out, mjcf=args.mjcf)
        print(f"wrote {args.out}/report.json, report.md and plots")
        return 0
    terrains = args.terrain or ["flat"]
    try:
        for terrain in terrains:
            if terrain.strip() != "flat":
                from legged_lbc.mdp.terrain_stage import parse_terrain

                specs, is_curriculum = parse_terrain(terrain)
                if is_curriculum or len(specs) != 1:
                    raise ConfigError(f"--terrain must be one terrain spec TYPE[:key=value,...], got {terrain!r}")
        command = parse_command(args.command)
        if args.push_duration <= 0:
            raise ConfigError(f"--push-duration must be > 0 s, got {args.push_duration:g}")
        cfgs = check_policies(args.policy, args.overrides)
    except (ConfigError, CheckpointError, ValueError) as exc:
        parser.error(str(exc))
    protocols = ["randomized", "nominal"] if args.both_protocols else ["nominal" if args.nominal else "randomized"]
    if len(args.policy) > 1 or len(terrains) > 1 or args.both_protocols:
        if args.per_episode:
            parser.error("--per-episode takes one policy on one terrain")
        report = compare_policies(args.policy, terrains, protocols, args.episodes, args.seconds, args.seed, command,
                                  args.push, not args.no_heading_hold, args.overrides, args.push_duration,
                                  on_result=lambda t, pr, p, r: print(f"{t} ({pr}) {p}: success {r.success_rate:.3f}",
                                                                      flush=True))
        table = markdown_table(report)
        print(table)
        if args.markdown:
            Path(args.markdown).write_text(table)
        if args.json:
            Path(args.json).write_text(json.dumps(report, indent=2))
        return 0
    if policy_kind(args.policy[0]) == ONNX and not args.nominal:
        print(f"note: {args.policy[0]} runs through the deploy runner with nominal dynamics", file=sys.stderr)
    try:
        outcome = evaluate_policy(args.policy[0], cfgs[0], args.episodes, args.seconds, args.seed, terrains[0],
                                  command, args.push, not args.no_heading_hold, args.nominal,
                                  push_duration_s=args.push_duration)
    except (ConfigError, CheckpointError) as exc:
        parser.error(str(exc))
    result = outcome.as_dict()
    print(json.dumps(result, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    if args.per_episode:
        write_per_episode(outcome.per_episode, Path(args.per_episode))
    return 0


def write_per_episode(per_episode: dict[str, list], path: Path) -> None:
    """One CSV row per episode (an empty fall_time_s: no fall)."""
    columns = ["success", "fall_time_s", "progress_m", "min_foot_friction"]
    columns = [c for c in columns if c in per_episode]
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["episode", *columns])
        for i, row in enumerate(zip(*(per_episode[c] for c in columns))):
            writer.writerow([i, *("" if v is None else (round(v, 4) if isinstance(v, float) else v) for v in row)])


if __name__ == "__main__":
    sys.exit(main())
