#!/usr/bin/env python
"""Ship a trained teacher or student: copy its weights (no optimizer state; a student without its teacher's
copy) to export/, evaluate it, and write the provenance file next to it.

Example:
  python scripts/export_policy.py --checkpoint runs/x/model_400.pt --out export/anymal_c/teacher_flat.pt \\
      --command-line "python scripts/benchmark.py walk ..." --wall-s 812
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from legged_lbc.learning.checkpoint import Checkpoint, CheckpointError, save_checkpoint
from legged_lbc.eval.evaluation import evaluate_checkpoint
from legged_lbc.learning.policy import checkpoint_train_config
from legged_lbc.provenance import cpu_name, git_commit


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--out", required=True, help="e.g. export/anymal_c/teacher_flat.pt")
    p.add_argument("--command-line", required=True, help="the exact command that trained the checkpoint")
    p.add_argument("--wall-s", type=float, help="training wall time [s] (default: the checkpoint's train_wall_s)")
    p.add_argument("--lineage-wall-s", type=float, help="wall time [s] of the whole lineage, what the run started "
                   "from included (default: the checkpoint's lineage_wall_s, else --wall-s)")
    p.add_argument("--commit", default=None, help="commit the training ran on (default: HEAD)")
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--eval-seed", type=int, default=123)
    p.add_argument("--terrain", action="append", default=[], metavar="SPEC",
                   help="also evaluate on this terrain (repeatable), e.g. stairs:step_height=0.12,step_width=0.3")
    p.add_argument("--nominal", action="store_true", help="also evaluate flat and every --terrain with nominal "
                   "dynamics (evaluate.py --nominal: no domain randomization, tiles at their mean friction)")
    p.add_argument("--note", default="", help="a line of context for the provenance section")
    args = p.parse_args(argv)

    try:
        ckpt = Checkpoint.load(args.checkpoint)
    except CheckpointError as exc:
        p.error(str(exc))
    wall = args.wall_s if args.wall_s is not None else ckpt.train_wall_s
    if wall is None:
        p.error(f"{args.checkpoint} carries no train_wall_s (saved before the schema had it): pass --wall-s")
    lineage = args.lineage_wall_s if args.lineage_wall_s is not None else (
        ckpt.lineage_wall_s if args.wall_s is None and ckpt.lineage_wall_s is not None else wall)
    lr = ckpt.learning_rate   # where the adaptive schedule was: fine-tuning continues from here
    shipped = ckpt.with_infos(train_wall_s=wall, lineage_wall_s=lineage,
                              **({"learning_rate": lr} if lr is not None else {}))
    shipped.pop("optimizer_state_dict", None)
    shipped.pop("teacher_state_dict", None)     # a student runs without its teacher
    out = Path(args.out)
    save_checkpoint(shipped, out)
    cfg = checkpoint_train_config(out)

    def evaluate_on(terrain: str, nominal: bool = False):
        return evaluate_checkpoint(out, cfg.env, args.episodes, args.seconds, args.eval_seed, terrain,
                                   nominal=nominal)

    def reproduce(terrain: str, nominal: bool = False) -> str:
        """The evaluate.py command that measures the same."""
        return (f"python scripts/evaluate.py --policy {out} --terrain {terrain} --episodes {args.episodes} "
                f"--seconds {args.seconds:g} --seed {args.eval_seed}" + (" --nominal" if nominal else ""))

    def terrain_line(spec: str, nominal: bool) -> str:
        r = evaluate_on(spec, nominal)
        line = (f"  - `{spec}`: success {r.success_rate:.3f}, falls {r.fall_rate:.3f}, "
                f"progress {r.mean_progress_m:.2f} m, lin_vel_error {r.mean_lin_vel_error:.3f} "
                f"(`{reproduce(spec, nominal)}`)")
        print(line)
        return line

    result = evaluate_on("flat")
    terrain_lines = [terrain_line(spec, False) for spec in args.terrain]
    nominal_lines = []
    if args.nominal:
        flat = evaluate_on("flat", nominal=True)
        nominal_lines = [f"  - flat: {json.dumps(flat.as_dict())}; walking criterion "
                         f"{'met' if flat.walks() else 'NOT met'} (`{reproduce('flat', True)}`)"]
        nominal_lines += [terrain_line(spec, True) for spec in args.terrain]
    import os

    threads = os.cpu_count()
    ingredients = f"; a weight average of {len(ckpt.ingredients)} checkpoints" if ckpt.ingredients else ""
    metrics = result.as_dict()
    eval_cmd = reproduce("flat")
    section = f"""## {out.name}

- Trained by: `{args.command_line}`
- Commit: `{args.commit or git_commit()}`; seed {cfg.seed}; iteration {ckpt.iteration}
- Training wall time: {wall:.0f} s (lineage, what it started from included: {lineage:.0f} s) on {cpu_name()} ({threads} cores, CPU only, torch {__import__('torch').__version__})
- Robot {cfg.env.robot}, {cfg.env.num_envs} envs, actuator `{cfg.env.actuator.type}`, actions `{cfg.env.actions.type}`
- File size: {out.stat().st_size / 1e6:.2f} MB ({'student weights' if ckpt.kind == 'student' else 'actor + critic weights'}, no optimizer state){ingredients}
- Evaluation (`{eval_cmd}`): {json.dumps(metrics)}
- Walking criterion (mean_lin_vel_error < 0.15, mean_yaw_rate_error < 0.25, fall_rate < 0.02) with the training randomization: {'met' if result.walks() else 'NOT met'}
"""
    if terrain_lines:
        section += "- Terrain evaluations (0.6 m/s forward; success = no fall and progress >= half of speed x time):\n"
        section += "\n".join(terrain_lines) + "\n"
    if nominal_lines:
        section += ("- Nominal dynamics (`--nominal`: no domain randomization, every tile at its type's mean "
                    "friction, 0.7, flat at the model's; the evaluations above keep the training randomization):\n")
        section += "\n".join(nominal_lines) + "\n"
    if args.note:
        section += f"- Note: {args.note}\n"
    prov = out.parent / "PROVENANCE.md"
    text = prov.read_text() if prov.exists() else "# Provenance of the shipped policies\n\n"
    marker = f"## {out.name}\n"
    if marker in text:  # replace this policy's section
        head, rest = text.split(marker, 1)
        tail = rest.split("\n## ", 1)
        text = head + (("## " + tail[1]) if len(tail) > 1 else "")
    prov.write_text(text.rstrip() + "\n\n" + section)
    print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
