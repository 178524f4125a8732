"""One policy's suite rows against another's, row by row, by the comparison rule of docs/design.md §9: on the
same seeded episodes, "not worse" = success ≥ the reference's − 0.10 and, where both succeed in ≥ 90 % of the
episodes, lin tracking error ≤ the reference's + 0.02 m/s; "better" = success ≥ the reference's + 0.10. Either side
may come from its own report (a new pipeline's output against the shipped set) or both from one (the student
against its teacher)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from legged_lbc.config import ConfigError
from legged_lbc.eval.difficulty import SWEEPS

SUCCESS_MARGIN = 0.10
"""Success-rate margin of "not worse" and "better" (docs/design.md §9)."""
TRACKING_MARGIN = 0.02
"""Lin tracking-error margin of "not worse" [m/s] (docs/design.md §9)."""
TRACKING_MIN_SUCCESS = 0.9
"""Tracking is judged where both policies succeed in at least this share of the episodes: where they fall or stall,
the error measures the failure, which success already counts."""
TERRAIN_AXES = tuple(SWEEPS)
"""The suite's terrain-difficulty axes (hills, steps, stairs_up, stairs_down)."""


@dataclass(frozen=True)
class Side:
    """One policy's rows in one suite report: the parsed report.json, the policy's path as the report names it,
    and 'REPORT:POLICY' for tables and errors."""
    report: dict
    policy: str
    label: str


def load_side(spec: str) -> Side:
    """'REPORT.json:POLICY' (POLICY: the end of the policy path as the report names it, e.g. 'student.pt')."""
    path, sep, policy = spec.rpartition(":")
    if not sep or not path or not policy:
        raise ConfigError(f"'{spec}' is not REPORT.json:POLICY (e.g. export/anymal_c/report/report.json:student.pt)")
    if not Path(path).is_file():
        raise ConfigError(f"no suite report at '{path}' (evaluate.py --suite ... --out DIR writes DIR/report.json)")
    try:
        report = json.loads(Path(path).read_text())
        policies = report["policies"]
        report["rows"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ConfigError(f"'{path}' is not a suite report (report.json from evaluate.py --suite): {e}") from None
    matches = [p for p in policies if p == policy or p.endswith("/" + policy)]
    if len(matches) != 1:
        raise ConfigError(f"policy '{policy}' names {len(matches)} of the report's policies {policies}; "
                          f"give a longer end of the path")
    return Side(report, matches[0], f"{path}:{policy}")


def _rows(side: Side) -> dict:
    return {(r["axis"], r["value"], r["protocol"]): r for r in side.report["rows"] if r["policy"] == side.policy}


def row_verdict(cand: dict, ref: dict) -> str:
    """'better', 'not worse' or 'worse' (success; tracking where both mostly succeed)."""
    ds = cand["success_rate"] - ref["success_rate"]
    tracked = min(cand["success_rate"], ref["success_rate"]) >= TRACKING_MIN_SUCCESS
    if ds < -SUCCESS_MARGIN - 1e-9 or (
            tracked and cand["mean_lin_vel_error"] > ref["mean_lin_vel_error"] + TRACKING_MARGIN + 1e-9):
        return "worse"
    return "better" if ds >= SUCCESS_MARGIN - 1e-9 else "not worse"


def compare_sides(candidate: Side, reference: Side, deciding_only: bool = True, axes: tuple[str, ...] | None = None,
                  min_reference_success: float = 0.0) -> list[dict]:
    """Every row both sides ran on the same episodes (same seed and count; deciding rows only by default, those
    with more episodes than the suite's plot rows), optionally only `axes` and rows where the reference's success
    is ≥ `min_reference_success`."""
    seeds = candidate.report["suite"]["seed"], reference.report["suite"]["seed"]
    if seeds[0] != seeds[1]:
        raise ConfigError(f"{reference.label}: suite seed {seeds[1]} differs from {candidate.label}'s {seeds[0]}: "
                          f"the rows are not paired")
    ref_rows, out = _rows(reference), []
    for key, c in _rows(candidate).items():
        r = ref_rows.get(key)
        if r is None or r["episodes"] != c["episodes"] or (axes and key[0] not in axes):
            continue
        if deciding_only and c["episodes"] <= candidate.report["suite"]["episodes"]:
            continue
        if r["success_rate"] < min_reference_success:
            continue
        out.append({"axis": key[0], "value": key[1], "protocol": key[2], "episodes": c["episodes"],
                    "candidate_success": c["success_rate"], "reference_success": r["success_rate"],
                    "candidate_lin_error": c["mean_lin_vel_error"], "reference_lin_error": r["mean_lin_vel_error"],
                    "verdict": row_verdict(c, r)})
    return out


def verdict_markdown(rows: list[dict], candidate: Side, reference: Side) -> str:
    """A table of the rows and a one-line summary naming the worse ones."""
    text = [f"candidate `{candidate.label}` against reference `{reference.label}` (success / lin error [m/s]; "
            f"not worse: success ≥ ref − {SUCCESS_MARGIN:.2f} and, where both succeed in ≥ {TRACKING_MIN_SUCCESS:.0%}, "
            f"error ≤ ref + {TRACKING_MARGIN:.2f}; "
            f"better: success ≥ ref + {SUCCESS_MARGIN:.2f})\n",
            "| row | protocol | episodes | candidate | reference | verdict |", "|---|---|---|---|---|---|"]
    for r in rows:
        v = f"{r['value']:g}" if isinstance(r["value"], (int, float)) else str(r["value"])
        text.append(f"| {r['axis']} {v} | {r['protocol']} | {r['episodes']} | {r['candidate_success']:.2f} / "
                    f"{r['candidate_lin_error']:.3f} | {r['reference_success']:.2f} / {r['reference_lin_error']:.3f} "
                    f"| {r['verdict']} |")
    worse = [f"{r['axis']} {r['value']} ({r['protocol']})" for r in rows if r["verdict"] == "worse"]
    better = sum(r["verdict"] == "better" for r in rows)
    text.append(f"\n{len(rows)} rows: {better} better, {len(rows) - better - len(worse)} not worse, {len(worse)} worse"
                + (f": {', '.join(worse)}" if worse else ""))
    return "\n".join(text) + "\n"


PIPELINE_COMPARISONS = (   # (title, candidate, reference, terrain rows only, min reference success)
    ("the pipeline's rough teacher against the shipped teacher", ("run", "rough_teacher.pt"),
     ("shipped", "teacher_rough.pt"), False, 0.0),
    ("the pipeline's student against the shipped student", ("run", "student.pt"), ("shipped", "student.pt"), False, 0.0),
    ("the pipeline's student against its own teacher, on the terrain rows where the teacher succeeds in at least "
     "half the episodes", ("run", "student.pt"), ("run", "rough_teacher.pt"), True, 0.5),
)


def pipeline_verdict(run_report: Path, shipped_report: Path) -> tuple[str, list[dict]]:
    """A pipeline run's teacher and student against the shipped ones and the student against its teacher: the
    markdown and, per comparison, its rows (none where the reports share no deciding rows, e.g. the quick preset's
    suite)."""
    reports = {"run": run_report, "shipped": shipped_report}
    text, out = [f"# {run_report.parent.parent.name} against the shipped policies\n"], []
    for title, cand, ref, terrain, min_ref in PIPELINE_COMPARISONS:
        c, r = load_side(f"{reports[cand[0]]}:{cand[1]}"), load_side(f"{reports[ref[0]]}:{ref[1]}")
        try:
            rows = compare_sides(c, r, axes=TERRAIN_AXES if terrain else None, min_reference_success=min_ref)
        except ConfigError as e:
            rows, why = [], str(e)
        else:
            why = "no deciding rows on the same episodes in both reports"
        text.append(f"\n## {title}\n\n" + (verdict_markdown(rows, c, r) if rows else f"{why}\n"))
        out.append({"comparison": title, "candidate": c.label, "reference": r.label, "rows": rows})
    return "".join(text), out
