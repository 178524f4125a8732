"""The evaluation suite: policies side by side over terrain difficulty, commanded speed, lateral pushes, foot
friction, payload and observation noise, with each evaluation protocol, all on the same seeded episodes.
Writes `report.json`, `report.md` (tables) and one PNG per axis (one line per policy, solid = randomized,
dashed = nominal). The grid is `configs/eval_suite.yaml` (`SuiteConfig`); bad files fail before any simulation."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

from legged_lbc.config import ConfigError, load_config
from legged_lbc.env_config import EnvConfig
from legged_lbc.eval.compare import PROTOCOLS, policy_labels
from legged_lbc.eval.difficulty import SWEEPS
from legged_lbc.eval.evaluation import TERRAIN_COMMAND, evaluate_checkpoint
from legged_lbc.learning.checkpoint import Checkpoint
from legged_lbc.learning.policy import checkpoint_train_config
from legged_lbc.mdp.observation_terms import DEFAULT_NOISE

FLAT_COMMAND = TERRAIN_COMMAND
"""The flat-ground axes (push, friction, payload, noise) walk 0.6 m/s forward."""


@dataclass
class SuiteConfig:
    episodes: int = 16
    seconds: float = 10.0
    seed: int = 123
    protocols: list[str] = field(default_factory=lambda: ["randomized", "nominal"])
    terrains: list[str] = field(default_factory=lambda: list(SWEEPS))
    """Difficulty sweeps (legged_lbc/eval/difficulty.py): hills, steps, stairs_up, stairs_down."""
    terrain_levels: int = 5
    speeds_mps: list[float] = field(default_factory=lambda: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2])
    pushes_n: list[float] = field(default_factory=lambda: [0.0, 50.0, 100.0, 150.0])
    friction: list[float] = field(default_factory=lambda: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2])
    payload_kg: list[float] = field(default_factory=lambda: [0.0, 5.0, 10.0, 15.0])
    noise_scale: list[float] = field(default_factory=lambda: [1.0, 2.0, 3.0])

    def validate(self) -> None:
        bad = [t for t in self.terrains if t not in SWEEPS]
        if bad:
            raise ConfigError(f"suite terrains {bad} are unknown; valid: {list(SWEEPS)}")
        bad = [p for p in self.protocols if p not in PROTOCOLS]
        if bad:
            raise ConfigError(f"suite protocols {bad} are unknown; valid: {list(PROTOCOLS)}")
        checks = {"episodes": self.episodes >= 1, "seconds": self.seconds > 0, "terrain_levels": self.terrain_levels >= 2,
                  "speeds_mps": all(0 < v <= 2.0 for v in self.speeds_mps),
                  "pushes_n": all(0 <= f <= 1000 for f in self.pushes_n),
                  "friction": all(0 < m <= 3.0 for m in self.friction),
                  "payload_kg": all(0 <= m <= 50 for m in self.payload_kg),
                  "noise_scale": all(0 <= k <= 10 for k in self.noise_scale)}
        ranges = {"episodes": ">= 1", "seconds": "> 0", "terrain_levels": ">= 2", "speeds_mps": "in (0, 2] m/s",
                  "pushes_n": "in [0, 1000] N", "friction": "in (0, 3]", "payload_kg": "in [0, 50] kg",
                  "noise_scale": "in [0, 10]"}
        bad = [f"{k} ({ranges[k]})" for k, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(f"suite values out of range: {', '.join(bad)}")


def load_suite(path: str | Path) -> SuiteConfig:
    """The suite grid from YAML (unknown keys and out-of-range values are refused, naming them)."""
    return load_config(SuiteConfig, path)


@dataclass(frozen=True)
class Job:
    """One cell of the grid: an axis value under one protocol."""

    axis: str
    value: float
    protocol: str
    terrain: str = "flat"
    command: tuple[float, float, float] | None = None
    push: float = 0.0
    adjust: Callable[[EnvConfig], None] | None = None


def _friction(mu: float) -> Callable[[EnvConfig], None]:
    def adjust(cfg: EnvConfig) -> None:
        f = cfg.randomization.friction
        f.enabled, f.mean, f.std, f.min, f.per_foot = True, mu, 0.0, 0.0, True
    return adjust


def _payload(kg: float) -> Callable[[EnvConfig], None]:
    def adjust(cfg: EnvConfig) -> None:
        cfg.randomization.added_mass_kg = [kg, kg]
    return adjust


def _noise(scale: float) -> Callable[[EnvConfig], None]:
    def adjust(cfg: EnvConfig) -> None:
        noise = cfg.randomization.observation_noise
        noise.enabled = True
        noise.scales = {k: v * scale for k, v in DEFAULT_NOISE.items()}
    return adjust


def suite_jobs(cfg: SuiteConfig) -> list[Job]:
    jobs = []
    for protocol in cfg.protocols:
        for name in cfg.terrains:
            sweep = SWEEPS[name]
            jobs += [Job(name, v, protocol, terrain=sweep.spec(v)) for v in sweep.values(cfg.terrain_levels)]
        jobs += [Job("speed", v, protocol, command=(v, 0.0, 0.0)) for v in cfg.speeds_mps]
        jobs += [Job("push", f, protocol, command=FLAT_COMMAND, push=f) for f in cfg.pushes_n]
        jobs += [Job("friction", m, protocol, command=FLAT_COMMAND, adjust=_friction(m)) for m in cfg.friction]
        jobs += [Job("payload", m, protocol, command=FLAT_COMMAND, adjust=_payload(m)) for m in cfg.payload_kg]
        jobs += [Job("noise", k, protocol, command=FLAT_COMMAND, adjust=_noise(k)) for k in cfg.noise_scale]
    return jobs


MJCF_AXES = ("hills", "steps", "stairs_up", "stairs_down", "speed", "push")
"""The axes a policy runs in another MuJoCo model (sim-to-sim: nominal dynamics only)."""


def run_suite(cfg: SuiteConfig, policies: list[str], out_dir: str | Path, progress: bool = True,
              mjcf: str | None = None) -> dict:
    """Evaluate every policy on every job; write report.json, report.md and the plots into `out_dir`. With
    `mjcf`, the policies are ONNX files run through the deploy runner in that model (`eval/sim2sim.py`), on the
    terrain, speed and push axes with nominal dynamics."""
    from tqdm import tqdm

    for p in policies:      # bad paths or kinds fail before any simulation
        if mjcf is None:
            Checkpoint.load(p)
        elif not str(p).endswith(".onnx") or not Path(p).is_file():
            raise ConfigError(f"--mjcf runs exported policies: '{p}' is not an existing .onnx file "
                              f"(export it with scripts/export_onnx.py)")
    envs = {p: checkpoint_train_config(p).env for p in policies} if mjcf is None else {}
    if mjcf is not None:
        cfg = replace(cfg, protocols=["nominal"])
    jobs = suite_jobs(cfg)
    if mjcf is not None:
        from legged_lbc.eval.sim2sim import run_sim2sim

        jobs = [j for j in jobs if j.axis in MJCF_AXES]
    rows = []
    bar = tqdm(total=len(jobs) * len(policies), desc="suite", unit="eval", disable=not progress, dynamic_ncols=True)
    for job in jobs:
        for p in policies:
            if mjcf is None:
                r = evaluate_checkpoint(p, envs[p], cfg.episodes, cfg.seconds, cfg.seed, terrain=job.terrain,
                                        command=job.command, push=job.push, nominal=PROTOCOLS[job.protocol],
                                        adjust=job.adjust)
            else:
                r = run_sim2sim(p, mjcf, job.terrain, cfg.episodes, cfg.seconds, cfg.seed, job.command, push=job.push)
            rows.append({"axis": job.axis, "value": job.value, "protocol": job.protocol, "terrain": job.terrain,
                         "policy": p, **r.as_dict()})
            bar.update(1)
            bar.set_postfix(axis=job.axis, value=f"{job.value:g}")
    bar.close()
    report = {"suite": asdict(cfg), "policies": policies, "mjcf": mjcf, "rows": [
        {k: v for k, v in row.items() if k != "model"} for row in rows]}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2))
    (out / "report.md").write_text(report_markdown(report))
    from legged_lbc.eval.suite_plots import plot_report

    plot_report(report, out)
    return report


AXIS_METRIC = {"speed": ("mean_lin_vel_error", "lin vel error [m/s]"), "push": ("survival", "survival rate")}
"""What each axis reports; the others (terrain types, friction, payload, noise) report the success rate."""


def metric(row: dict, axis: str) -> float:
    key = AXIS_METRIC.get(axis, ("success_rate", ""))[0]
    return 1.0 - row["fall_rate"] if key == "survival" else row[key]


def report_markdown(report: dict) -> str:
    """One table per axis: rows the axis values, columns policy × protocol."""
    from legged_lbc.eval.suite_plots import AXIS_LABEL

    policies, rows = report["policies"], report["rows"]
    protocols = report["suite"]["protocols"]
    names = policy_labels(policies)
    text = [f"# Evaluation suite\n\n{report['suite']['episodes']} episodes × {report['suite']['seconds']:g} s, "
            f"seed {report['suite']['seed']}; policies: {', '.join(f'`{p}`' for p in policies)}.\n"]
    for axis in dict.fromkeys(r["axis"] for r in rows):
        label = AXIS_METRIC.get(axis, ("success_rate", "success rate"))[1] or "success rate"
        text.append(f"\n## {axis}: {label} vs {AXIS_LABEL.get(axis, axis)}\n")
        cols = [(p, n, pr) for p, n in zip(policies, names) for pr in protocols]
        text.append("| value | " + " | ".join(f"{n} ({pr})" for _, n, pr in cols) + " |")
        text.append("|---|" + "---|" * len(cols))
        values = list(dict.fromkeys(r["value"] for r in rows if r["axis"] == axis))
        for v in values:
            cells = []
            for p, _, pr in cols:
                hit = [r for r in rows if r["axis"] == axis and r["value"] == v and r["policy"] == p
                       and r["protocol"] == pr]
                cells.append(f"{metric(hit[0], axis):.3f}" if hit else "")
            text.append(f"| {v:g} | " + " | ".join(cells) + " |")
    return "\n".join(text) + "\n"
