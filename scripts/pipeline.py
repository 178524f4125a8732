#!/usr/bin/env python
"""One command from nothing to a deployable student, in one run folder: flat teacher → rough teacher → DAgger
student → ONNX export → evaluation report → verdict → video (`make train` runs this). The verdict
(<run>/report/verdict.md) compares the run's teacher and student with the shipped ones, row by row on the suite's
deciding rows (scripts/compare_reports.py).

A stage whose output exists is skipped; an interrupted training stage resumes from its last checkpoint
(rerun the same command); a failed stage stops the pipeline and names its log (<run>/logs/<stage>.log).
Wall times per stage go to <run>/pipeline.json.

Examples:
  python scripts/pipeline.py --run-dir runs/pipeline                    # the default configs, full scale
  python scripts/pipeline.py --run-dir runs/quick --preset quick        # toy scale: checks an install end to end
  python scripts/pipeline.py --run-dir runs/student --from rough_teacher  # only the student, from the shipped teacher
  python scripts/pipeline.py --run-dir runs/pipeline --nproc 2          # training stages as 2 torchrun processes
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from legged_lbc.config import ConfigError
from legged_lbc.pipeline import FROM_CHOICES, PRESETS, STAGE_NAMES, run_pipeline


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", default="runs/pipeline", help="the run folder (default: runs/pipeline)")
    parser.add_argument("--preset", default="default", help=f"scale of the stages: {list(PRESETS)}")
    parser.add_argument("--from", dest="start_from", help=f"take the shipped artifact for this stage and the ones "
                        f"before it instead of training them: {FROM_CHOICES}")
    parser.add_argument("--stop-after", help=f"stop after this stage: {STAGE_NAMES}")
    parser.add_argument("--nproc", type=int, default=1, help="processes per training stage (torchrun, data-parallel; "
                        "env.num_envs is per process; make train NPROC=K)")
    args = parser.parse_args(argv)
    try:
        status = run_pipeline(Path(args.run_dir), args.preset or "default", args.start_from or None,
                              args.stop_after or None, args.nproc)
    except ConfigError as exc:
        parser.error(str(exc))
    except RuntimeError as exc:
        print(f"pipeline stopped: {exc}", file=sys.stderr)
        return 1
    for name, s in status.items():
        print(f"{name:14s} {s['status']:30s} {s['seconds']:8.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
