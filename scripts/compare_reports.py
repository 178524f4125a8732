#!/usr/bin/env python
"""One policy's evaluation-suite rows against another's, row by row: better / not worse / worse by the comparison
rule (docs/design.md §9: not worse = success ≥ reference − 0.10 and, where both succeed in ≥ 90 % of the episodes,
lin error ≤ reference + 0.02 m/s; better = success ≥ reference + 0.10), on the deciding rows (64 episodes) both
reports ran with the same seed.
Exit status 1 when a row is worse (so a script can gate on it).

--pipeline-run RUN (the pipeline's `verdict` stage) writes RUN/report/verdict.md and verdict.json: the run's rough
teacher and student against the shipped ones (export/anymal_c/report/report.json) and its student against its
teacher on the terrain rows where the teacher succeeds in at least half the episodes; its exit status is 0 unless
the input is bad.

Examples:
  # a new pipeline's teacher against the shipped one
  python scripts/compare_reports.py --candidate runs/pipeline_default/report/report.json:rough_teacher.pt \\
      --reference export/anymal_c/report/report.json:teacher_rough.pt
  # the student it distilled against it, on the terrain rows where the teacher succeeds in ≥ half the episodes
  python scripts/compare_reports.py --candidate runs/pipeline_default/report/report.json:student.pt \\
      --reference runs/pipeline_default/report/report.json:rough_teacher.pt --terrain-only --min-reference-success 0.5
  # all three for a pipeline run
  python scripts/compare_reports.py --pipeline-run runs/pipeline_default
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError
from legged_lbc.files import write_atomic
from legged_lbc.eval.suite_verdict import TERRAIN_AXES, compare_sides, load_side, pipeline_verdict, verdict_markdown

SHIPPED_REPORT = REPO_ROOT / "export" / "anymal_c" / "report" / "report.json"


def pipeline_run(run: Path, shipped: Path) -> int:
    try:
        text, comparisons = pipeline_verdict(run / "report" / "report.json", shipped)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(text, end="")
    write_atomic(run / "report" / "verdict.json", lambda f: f.write(json.dumps(comparisons, indent=1).encode()))
    write_atomic(run / "report" / "verdict.md", lambda f: f.write(text.encode()))   # last: the stage's output
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--candidate", help="REPORT.json:POLICY, POLICY the end of its path in the report")
    p.add_argument("--reference", help="REPORT.json:POLICY")
    p.add_argument("--pipeline-run", metavar="RUN", help="a pipeline run folder: its three standard comparisons")
    p.add_argument("--shipped-report", default=str(SHIPPED_REPORT), help="the shipped policies' suite report "
                   "(--pipeline-run)")
    p.add_argument("--all-rows", action="store_true", help="also the 16-episode plot rows (not deciding, §9)")
    p.add_argument("--terrain-only", action="store_true", help=f"only the terrain axes {', '.join(TERRAIN_AXES)}")
    p.add_argument("--min-reference-success", type=float, default=0.0,
                   help="only rows where the reference's success is at least this")
    p.add_argument("--json", help="write the rows and verdicts here")
    p.add_argument("--markdown", help="write the table here")
    args = p.parse_args(argv)
    if args.pipeline_run:
        if args.candidate or args.reference:
            p.error("--pipeline-run takes no --candidate / --reference")
        return pipeline_run(Path(args.pipeline_run), Path(args.shipped_report))
    if not (args.candidate and args.reference):
        p.error("give --candidate and --reference (or --pipeline-run RUN)")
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
