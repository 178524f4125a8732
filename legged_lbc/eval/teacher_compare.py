"""`benchmark.py teacher-compare`: teacher benchmark runs side by side at equal wall time and at equal env steps.

Each run is a report of `benchmark.py teacher` (`--json`) or a run folder of one still going (its
`benchmark_state.json`). A run may carry a lineage: training that preceded it and belongs to its cost (e.g. the
flat teacher's fine-tune onto the actuator net before the rough stage), added to its clock and env steps. At
each compared time a run shows its last check at or before that time; a run that has not reached it shows
nothing there."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from legged_lbc.config import ConfigError


AT_SLACK = 0.01
"""A check up to 1 % past a comparison point counts as at it: a run's last check, at its time limit, lands on the
first iteration after the limit (e.g. 1441 s for a 1440 s budget)."""


@dataclass(frozen=True)
class BenchmarkRun:
    label: str
    evaluations: list[dict]
    lineage_s: float = 0.0
    lineage_steps: float = 0.0

    def hours(self, e: dict) -> float:
        return (e["train_wall_s"] + self.lineage_s) / 3600.0

    def steps(self, e: dict) -> float:
        return e["env_steps"] + self.lineage_steps

    def at(self, key, limit: float) -> dict | None:
        """The last check whose `key` (hours or steps) is ≤ limit (up to AT_SLACK past it), or None (the run has
        not got there)."""
        done = [e for e in self.evaluations if key(e) <= limit * (1.0 + AT_SLACK) + 1e-9]
        return done[-1] if done and key(self.evaluations[-1]) >= limit - 1e-9 else None


def load_run(label: str, path: str | Path, lineage_s: float = 0.0, lineage_steps: float = 0.0) -> BenchmarkRun:
    """A report JSON of `benchmark.py teacher`, or the run folder of one in progress."""
    p = Path(path)
    source = p / "benchmark_state.json" if p.is_dir() else p
    if not source.is_file():
        raise ConfigError(f"run '{label}': {path} is neither a teacher benchmark report (.json) nor a run folder "
                          "with benchmark_state.json")
    try:
        data = json.loads(source.read_text())
        evaluations = data["evaluations"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise ConfigError(f"run '{label}': {source} is not a teacher benchmark report (no 'evaluations')") from None
    if not evaluations:
        raise ConfigError(f"run '{label}': {source} has no checks yet")
    return BenchmarkRun(label, evaluations, lineage_s, lineage_steps)


def _cell(e: dict | None, k: int) -> str:
    if e is None:
        return "—"
    r = e["results"][k]
    if r["threshold"] == "walks":
        return ("walks" if r["holds"] else "no") + f" ({r['metrics']['mean_lin_vel_error']:.3f})"
    return f"{r['success_rate']:.2f}" + ("✓" if r["holds"] else "")


def compare_table(runs: list[BenchmarkRun], at_hours: list[float], at_steps: list[float]) -> str:
    """Markdown: one column per (run, time or env-step mark), one line per (row, protocol); ✓ where it holds."""
    marks = [(f"{h:g} h", lambda r: r.hours, h) for h in at_hours]
    marks += [(f"{s / 1e6:g} M steps", lambda r: r.steps, s) for s in at_steps]
    keys = [(x["row"], x["protocol"]) for x in runs[0].evaluations[0]["results"]]
    header = ["row (protocol)"] + [f"{r.label} @ {name}" for name, _, _ in marks for r in runs]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    picked = [[r.at(key(r), limit) for r in runs] for _, key, limit in marks]
    for k, (row, protocol) in enumerate(keys):
        lines.append(f"| {row} ({protocol}) | " + " | ".join(_cell(e, k) for col in picked for e in col) + " |")
    lines.append("| env steps [M] / wall [h] | " + " | ".join(
        "—" if e is None else f"{r.steps(e) / 1e6:.1f} / {r.hours(e):.2f}"
        for col in picked for r, e in zip(runs, col)) + " |")
    return "\n".join(lines)


PLOT_X = {"hours": "training wall time [h], lineage included", "steps": "env steps [M], lineage included"}
"""The x axes `plot_compare` draws: wall time compares runs of one session of a machine, env steps any runs."""


def plot_compare(runs: list[BenchmarkRun], path: str | Path, x: str = "hours") -> Path:
    """One panel per (row, protocol): success against wall time [h] or env steps [M] (`x`, a key of PLOT_X), one
    line per run; thresholds dotted."""
    if x not in PLOT_X:
        raise ConfigError(f"plot x axis {x!r} unknown; valid: {', '.join(PLOT_X)}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = runs[0].evaluations[0]["results"]
    cols = 3
    rows = (len(results) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.8 * rows), squeeze=False, sharex=True)
    for k, res in enumerate(results):
        ax = axes[k // cols][k % cols]
        for i, run in enumerate(runs):
            xs = [run.hours(e) if x == "hours" else run.steps(e) / 1e6 for e in run.evaluations]
            if res["threshold"] == "walks":
                ys = [e["results"][k]["metrics"]["mean_lin_vel_error"] for e in run.evaluations]
            else:
                ys = [e["results"][k]["success_rate"] for e in run.evaluations]
            ax.plot(xs, ys, "o-", ms=2.5, color=f"C{i}", label=run.label)
        if res["threshold"] == "walks":
            ax.set_ylabel("lin vel error [m/s]", fontsize=8)
        else:
            ax.axhline(float(res["threshold"]), color="k", ls=":", lw=0.8)
            ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{res['row']} ({res['protocol']})", fontsize=9)
        ax.tick_params(labelsize=7)
    for k in range(len(results), rows * cols):
        axes[k // cols][k % cols].axis("off")
    for ax in axes[-1]:
        ax.set_xlabel(PLOT_X[x], fontsize=8)
    axes[0][0].legend(fontsize=7)
    return save_plot(fig, path)


def save_plot(fig, path: str | Path) -> Path:
    """Write a teacher benchmark figure as PNG (folders created) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
