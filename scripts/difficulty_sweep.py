#!/usr/bin/env python
"""Success rate vs terrain difficulty, per terrain type, up to the top of each parameter's range.

Sweeps (other parameters fixed at the rough-teacher issue's evaluation values; 0.6 m/s forward across the
features; success = no fall and progress >= half of commanded speed x time):
  hills        amplitude 0.2-3.0 m   (roughness 0.03, frequency 0.6)
  steps        height 0.05-0.3 m     (width 0.3)
  stairs_up    step_height 0.02-0.2 m (step_width 0.3, climbing)
  stairs_down  step_height 0.02-0.2 m (step_width 0.3, descending)

Examples:
  python scripts/difficulty_sweep.py --policy export/anymal_c/teacher_rough.pt --json sweep.json --plot sweep.png
  python scripts/difficulty_sweep.py --policy runs/rough/model_2000.pt --sweeps stairs_up,stairs_down --points 4
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import legged_lbc  # noqa: F401  (threading setup before torch)
from legged_lbc.eval.difficulty import SWEEPS, markdown_table, plot_sweeps, run_sweep


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True, help="teacher checkpoint (.pt)")
    parser.add_argument("--sweeps", default=",".join(SWEEPS), help=f"comma-separated subset of {list(SWEEPS)}")
    parser.add_argument("--points", type=int, default=6, help="grid points per sweep (the issue's target is added)")
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--nominal", action="store_true", help="nominal dynamics (evaluate.py --nominal)")
    parser.add_argument("--json", help="write the rows here")
    parser.add_argument("--plot", help="write a PNG of success vs difficulty here")
    args = parser.parse_args(argv)
    names = [s.strip() for s in args.sweeps.split(",") if s.strip()]
    unknown = [n for n in names if n not in SWEEPS]
    if unknown:
        parser.error(f"unknown sweep(s) {unknown}; valid: {list(SWEEPS)}")
    if not Path(args.policy).is_file():
        parser.error(f"--policy {args.policy} does not exist")
    rows = run_sweep(args.policy, names, args.points, args.episodes, args.seconds, args.seed, nominal=args.nominal)
    print(markdown_table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    if args.plot:
        plot_sweeps(rows, args.plot)
        print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
