#!/usr/bin/env python
"""Sim-to-sim: run an exported ONNX policy through the deploy runner in ANOTHER MuJoCo model of the robot and
report evaluate.py's metrics (legged_lbc/eval/sim2sim.py).

The other model keeps its own bodies, inertias, joint damping and friction, collision geoms, foot contacts,
solver options and timestep (--timestep overrides it); its joints are mapped to the policy's by name (a model
lacking some is refused, naming them), its base frame is fitted to ours from the hip joints, and its actuators
become torque motors driven by OUR actuator model (the one the policy's metadata names: ideal PD, the actuator
net, the SEA drive). Nothing is randomized (evaluate.py --nominal's protocol; the runner adds no noise).

Protocols (evaluate.py's own code): flat ground, commands drawn by the seed from |vx| <= 1, |vy| <= 0.5,
|wz| <= 1 (a new one every 5 s, errors skip 1 s after each change), or fixed with --command; fall = base contact
or tilt > 1 rad. --terrain TYPE[:key=value,...]: our heightfield tiles (one per robot, as the env has them),
0.6 m/s forward, success = no fall and progress >= half the commanded speed x time.

--mjcf ours runs the same pipeline in our own model of the robot (the env's, which it reproduces to float32
rounding); repeat --mjcf for a side-by-side comparison on the same seeded episodes. Teachers (e.g.
export/anymal_c/teacher_rough.onnx) get their privileged group computed from the other model's state.

Examples:
  python scripts/sim2sim.py --policy export/anymal_c/student.onnx \\
      --mjcf ../shared/reference/menagerie_anymal_c/anymal_c.xml --episodes 8 --seconds 10 --json s2s.json
  python scripts/sim2sim.py --policy export/anymal_c/teacher_rough.onnx --mjcf ours \\
      --mjcf ../shared/reference/menagerie_anymal_c/anymal_c.xml --terrain stairs:step_height=0.12,step_width=0.3
  python scripts/sim2sim.py --policy student.onnx --mjcf robot.xml --command 0.6,0,0 --seconds 5
  # an ablation: Menagerie with MuJoCo's default torsional and rolling foot friction, no joint damping
  python scripts/sim2sim.py --policy export/anymal_c/student.onnx --mjcf MENAGERIE.xml --episodes 16 \\
      --edit foot.friction=0.8,0.005,0.0001 --edit joint.damping=0 --edit joint.frictionloss=0
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from legged_lbc.config import ConfigError
from legged_lbc.deploy.contract import ContractError
from legged_lbc.eval.evaluation import parse_command
from legged_lbc.eval.sim2sim import OURS, run_sim2sim
from legged_lbc.eval.sim2sim_edits import parse_edits
from legged_lbc.eval.sim2sim_spec import Sim2SimError
from legged_lbc.mdp.terrain_stage import parse_terrain


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True, help="exported policy (.onnx, scripts/export_onnx.py)")
    parser.add_argument("--mjcf", action="append", help="MJCF file of the robot, or 'ours' (our own model); "
                        "repeat to compare (default: ours)")
    parser.add_argument("--terrain", default="flat", help="flat or one terrain spec TYPE[:key=value,...]")
    parser.add_argument("--episodes", type=int, default=8, help="robots simulated side by side, one episode each")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--command", help="fixed command vx,vy,wz (default: drawn every 5 s; terrain: 0.6,0,0)")
    parser.add_argument("--no-heading-hold", action="store_true", help="on terrain, keep wz = 0 instead of "
                        "steering back to the start heading (stairs always steer)")
    parser.add_argument("--timestep", type=float, help="physics timestep of the other model (default: its own)")
    parser.add_argument("--edit", action="append", default=[], metavar="KEY=VALUE",
                        help="change the models' physics for an ablation (repeatable; every --mjcf gets them): "
                        "foot.friction=S,T,R, foot.solimp=5 numbers|default, joint.damping=X, joint.frictionloss=X, "
                        "joint.armature=X, option.cone=pyramidal|elliptic, option.impratio=X")
    parser.add_argument("--threads", type=int, help="physics threads (default: one per core)")
    parser.add_argument("--per-episode", action="store_true", help="include each episode's outcome in the JSON")
    parser.add_argument("--json", help="also write the metrics here")
    args = parser.parse_args(argv)
    try:
        if Path(args.policy).suffix != ".onnx":
            raise ConfigError(f"--policy must be an exported .onnx file (scripts/export_onnx.py), got {args.policy}")
        if args.terrain.strip() != "flat":
            specs, curriculum = parse_terrain(args.terrain)
            if curriculum or len(specs) != 1:
                raise ConfigError(f"--terrain must be flat or one terrain spec, got {args.terrain!r}")
        if args.episodes < 1 or args.seconds <= 0:
            raise ConfigError("--episodes must be >= 1 and --seconds > 0")
        command = parse_command(args.command)
        edits = parse_edits(args.edit)
    except (ConfigError, ValueError) as exc:
        parser.error(str(exc))
    runs = []
    for mjcf in args.mjcf or [OURS]:
        t0 = time.perf_counter()
        try:
            r = run_sim2sim(args.policy, mjcf, args.terrain, args.episodes, args.seconds, args.seed, command,
                            hold_heading=not args.no_heading_hold, timestep=args.timestep, num_threads=args.threads,
                            edits=edits)
        except (Sim2SimError, ContractError, ConfigError, FileNotFoundError) as exc:
            parser.error(str(exc))
        out = r.as_dict()
        out["wall_s"] = round(time.perf_counter() - t0, 2)
        if args.per_episode:
            out["per_episode"] = r.per_episode
        runs.append(out)
    report = runs[0] if len(runs) == 1 else {"runs": runs}
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
