"""Success rate against terrain difficulty: each terrain type's difficulty parameter swept from the easy end
to the top of its range (the other parameters at the values the rough-teacher issue evaluates), one
deterministic evaluation per point (`evaluation.evaluate`, 0.6 m/s forward across the features)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from legged_lbc.terrain.spec import TerrainSpec


@dataclass(frozen=True)
class Sweep:
    """One curve: `type` with `param` varied, `fixed` other parameters."""

    name: str
    type: str
    param: str
    fixed: str
    target: float
    """The value the issue's acceptance figure uses (always among the points)."""

    def spec(self, value: float) -> str:
        return f"{self.type}:{self.fixed},{self.param}={value:g}" if self.fixed else f"{self.type}:{self.param}={value:g}"

    def values(self, points: int) -> list[float]:
        """`points` values from the low end to the top of the parameter's range on its grid, plus the target."""
        p = TerrainSpec.parse(self.type).type.params[self.param]
        grid = p.grid_values()
        idx = np.unique(np.round(np.linspace(0, len(grid) - 1, max(points, 2))).astype(int))
        vals = {float(grid[i]) for i in idx} | {self.target}
        return sorted(vals)


SWEEPS = {
    "hills": Sweep("hills", "hills", "amplitude", "roughness=0.03,frequency=0.6", 1.0),
    "steps": Sweep("steps", "steps", "height", "width=0.3", 0.10),
    "stairs_up": Sweep("stairs_up", "stairs", "step_height", "step_width=0.3,direction=up", 0.12),
    "stairs_down": Sweep("stairs_down", "stairs", "step_height", "step_width=0.3,direction=down", 0.12),
}


def run_sweep(policy_path: str, names: list[str], points: int, episodes: int, seconds: float, seed: int,
              progress: bool = True, nominal: bool = False) -> list[dict]:
    """Rows {sweep, terrain, param, value, success_rate, fall_rate, mean_progress_m} for every point;
    `nominal`: without domain randomization (`evaluation.eval_env_config`)."""
    from tqdm import tqdm

    from legged_lbc.eval.evaluation import evaluate_checkpoint
    from legged_lbc.learning.policy import checkpoint_train_config

    base = checkpoint_train_config(policy_path).env
    jobs = [(SWEEPS[n], v) for n in names for v in SWEEPS[n].values(points)]
    rows = []
    for sweep, value in tqdm(jobs, desc="sweep", unit="point", disable=not progress, dynamic_ncols=True):
        spec = sweep.spec(value)
        result = evaluate_checkpoint(policy_path, base, episodes, seconds, seed, terrain=spec, nominal=nominal)
        rows.append({"sweep": sweep.name, "terrain": spec, "param": sweep.param, "value": value,
                     "success_rate": result.success_rate, "fall_rate": result.fall_rate,
                     "mean_progress_m": result.mean_progress_m})
    return rows


def markdown_table(rows: list[dict]) -> str:
    """One line per sweep point."""
    lines = ["| sweep | parameter | value | success | falls | progress [m] |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['sweep']} | {r['param']} | {r['value']:g} | {r['success_rate']:.2f} | "
                     f"{r['fall_rate']:.2f} | {r['mean_progress_m']:.2f} |")
    return "\n".join(lines)


def plot_sweeps(rows: list[dict], path: str | Path) -> None:
    """PNG: success rate vs the difficulty parameter, one panel per terrain type."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["sweep"] for r in rows))
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names):
        pts = [r for r in rows if r["sweep"] == name]
        ax.plot([r["value"] for r in pts], [r["success_rate"] for r in pts], "o-", color="tab:blue")
        ax.axvline(SWEEPS[name].target, color="tab:red", ls="--", lw=1, label="issue target")
        ax.axhline(0.9, color="grey", ls=":", lw=1)
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(name)
        ax.set_xlabel(pts[0]["param"] + (" [m]" if pts[0]["param"] != "frequency" else ""))
    axes[0, 0].set_ylabel("success rate")
    axes[0, 0].legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
