#!/usr/bin/env python
"""A student's action error against the teacher's labels on its own trajectories vs on the teacher's: the
covariate shift (latching) that behaviour cloning suffers and DAgger removes.

Examples:
  python scripts/covariate_shift.py --student runs/student_bc/model_600.pt --student export/anymal_c/student.pt \\
      --terrain hills:amplitude=1.0,roughness=0.03,frequency=0.6 --terrain flat --episodes 32 --json shift.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError
from legged_lbc.eval.imitation import action_error
from legged_lbc.eval.policies import FTG
from legged_lbc.learning.checkpoint import STUDENT, TEACHER, Checkpoint, CheckpointError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--student", action="append", required=True, help="student checkpoint (repeatable)")
    parser.add_argument("--teacher", default=str(REPO_ROOT / "export/anymal_c/teacher_rough.pt"),
                        help="the teacher whose actions are the labels (default: the shipped rough teacher)")
    parser.add_argument("--terrain", action="append", help="flat or a terrain spec (repeatable; default flat)")
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--nominal", action="store_true", help="nominal dynamics (as evaluate.py --nominal)")
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args(argv)
    try:
        for s in args.student:
            if s == FTG:
                raise CheckpointError("--student ftg: 'ftg' is the motion primitives alone, with no network to "
                                      "compare with the teacher; --student takes a student checkpoint (.pt)")
            Checkpoint.load(s).require_kind(STUDENT)
        Checkpoint.load(args.teacher).require_kind(TEACHER)
    except CheckpointError as exc:
        parser.error(str(exc))
    rows = []
    print("| student | terrain | MSE, student drives | MSE, teacher drives | ratio |\n|---|---|---|---|---|")
    for s in args.student:
        for terrain in args.terrain or ["flat"]:
            try:
                own, teacher = (action_error(s, args.teacher, d, terrain, args.episodes, args.seconds, args.seed,
                                             args.nominal) for d in ("student", "teacher"))
            except ConfigError as exc:
                parser.error(str(exc))
            rows.append({"student": s, "terrain": terrain, "own": own, "teacher": teacher})
            print(f"| {Path(s).name} | `{terrain}` | {own['action_mse']:.4f} | {teacher['action_mse']:.4f} | "
                  f"{own['action_mse'] / max(teacher['action_mse'], 1e-12):.2f} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
