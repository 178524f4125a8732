"""The suite's tables: one per axis, rows the axis values, columns policy × protocol, each cell the success rate
and the mean linear-velocity tracking error (m/s)."""

from __future__ import annotations

from legged_lbc.eval.compare import policy_labels

AXIS_LABEL = {"hills": "hills amplitude [m]", "steps": "block height [m]", "stairs_up": "step height up [m]",
              "stairs_down": "step height down [m]", "speed": "commanded forward speed [m/s]",
              "push": "lateral push impulse [N·s]", "friction": "foot friction coefficient",
              "payload": "payload on the base [kg]", "noise": "observation noise [× training amplitude]",
              "latency": "sensing-to-actuation latency [ms]", "drive_flat": "drive (flat, random commands)",
              "drive_stairs": "drive (stairs 0.10 m up)"}


def value_text(value) -> str:
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


def cell(row: dict | None) -> str:
    """'success / lin error' of one evaluation ('' where the policy did not run it)."""
    return "" if row is None else f"{row['success_rate']:.2f} / {row['mean_lin_vel_error']:.3f}"


def report_markdown(report: dict) -> str:
    """One table per axis: rows the axis values, columns policy × protocol."""
    policies, rows = report["policies"], report["rows"]
    protocols = report["suite"]["protocols"] if report.get("mjcf") is None else ["nominal"]
    names = policy_labels(policies)
    suite = report["suite"]
    text = [f"# Evaluation suite\n\n{suite['episodes']} episodes × {suite['seconds']:g} s, seed {suite['seed']}; "
            f"policies: {', '.join(f'`{p}`' for p in policies)}. Each cell: success rate / mean linear-velocity "
            f"tracking error [m/s]; success = no fall and progress along the command ≥ half the commanded "
            f"distance. Pushes act for {suite.get('push_duration_s', 5.0):g} s; an exported (.onnx) policy runs "
            f"the nominal rows that do not edit the env. Rows marked (N ep.) are deciding rows with N episodes.\n"]
    index = {(r["axis"], r["value"], r["policy"], r["protocol"]): r for r in rows}
    cols = [(p, n, pr) for p, n in zip(policies, names) for pr in protocols]
    for axis in dict.fromkeys(r["axis"] for r in rows):
        text.append(f"\n## {axis}: success / lin error vs {AXIS_LABEL.get(axis, axis)}\n")
        text.append("| value | " + " | ".join(f"{n} ({pr})" for _, n, pr in cols) + " |")
        text.append("|---|" + "---|" * len(cols))
        for v in dict.fromkeys(r["value"] for r in rows if r["axis"] == axis):
            cells = [cell(index.get((axis, v, p, pr))) for p, _, pr in cols]
            hit = next((r for r in rows if r["axis"] == axis and r["value"] == v), None)
            mark = f" ({hit['episodes']} ep.)" if hit and hit["episodes"] != suite["episodes"] else ""
            text.append(f"| {value_text(v)}{mark} | " + " | ".join(cells) + " |")
    return "\n".join(text) + "\n"
