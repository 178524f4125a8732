#!/usr/bin/env python
"""One policy's evaluation-suite rows against another's, row by row: better / not worse / worse by the comparison
rule (docs/design.md §9: not worse = success ≥ reference − 0.10 and lin error ≤ reference + 0.02 m/s; better =
success ≥ reference + 0.10), on the deciding rows (64 episodes) both reports ran with the same seed.
Exit status 1 when a row is worse (so a script can gate on it).

Examples:
  # a new pipeline's teacher against the shipped one
  python scripts/compare_reports.py --candidate runs/pipeline_default/report/report.json:rough_teacher.pt \\
      --reference export/anymal_c/report/report.json:teacher_rough.pt
  # the student it distilled against it, on the terrain rows where the teacher succeeds in ≥ half the episodes
  python scripts/compare_reports.py --candidate runs/pipeline_default/report/report.json:student.pt \\
      --reference runs/pipeline_default/report/report.json:rough_teacher.pt --terrain-only --min-reference-success 0.5
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from legged_lbc.config import ConfigError
from legged_lbc.eval.suite_verdict import TERRAIN_AXES, compare_sides, load_side, verdict_markdown


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--candidate", required=True, help="REPORT.json:POLICY, POLICY the end of its path in the report")
    p.add_argument("--reference", required=True, help="REPORT.json:POLICY")
    p.add_argument("--all-rows", action="store_true", help="also the 16-episode plot rows (not deciding, §9)")
    p.add_argument("--terrain-only", action="store_true", help=f"only the terrain axes {', '.join(TERRAIN_AXES)}")
    p.add_argument("--min-reference-success", type=float, default=0.0,
                   help="only rows where the reference's success is at least this")
    p.add_argument("--json", help="write the rows and verdicts here")
    p.add_argument("--markdown", help="write the table here")
    args = p.parse_args(argv)
    try:
        cand, ref = load_side(args.candidate), load_side(args.reference)
        rows = compare_sides(cand, ref, deciding_only=not args.all_rows,
                             axes=TERRAIN_AXES if args.terrain_only else None,
                             min_reference_success=args.min_reference_success)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not rows:
        print("error: the reports share no rows on the same episodes (same axis, value, protocol and episode count)",
              file=sys.stderr)
        return 2
    text = verdict_markdown(rows, cand, ref)
    print(text, end="")
    if args.markdown:
        Path(args.markdown).write_text(text)
    if args.json:
        Path(args.json).write_text(json.dumps({"candidate": cand.label, "reference": ref.label, "rows": rows},
                                              indent=1))
    return 1 if any(r["verdict"] == "worse" for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
