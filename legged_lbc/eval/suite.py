"""The evaluation suite: policies side by side over terrain difficulty, commanded speed, lateral push impulses,
foot friction, payload, observation noise, latency and drives the policy was not trained on, with each evaluation
protocol, all on the same seeded episodes. Every row reports success (no fall and progress ≥ half the commanded
distance, `eval/evaluation.py`) and tracking error. Writes `report.json`, `report.md` (tables,
`eval/suite_report.py`) and PNGs (`eval/suite_plots.py`: success and tracking per axis, one line per policy,
solid = randomized, dashed = nominal). The grid is `configs/eval_suite.yaml` (`SuiteConfig`); bad files fail
before any simulation."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

from legged_lbc.actuators.base import ActuatorConfig, resolve_path
from legged_lbc.config import ConfigError, load_config
from legged_lbc.env_config import EnvConfig
from legged_lbc.eval.compare import PROTOCOLS
from legged_lbc.eval.difficulty import SWEEPS
from legged_lbc.eval.evaluation import TERRAIN_COMMAND
from legged_lbc.eval.policies import ONNX, evaluate_policy, policy_env_config, policy_kind
from legged_lbc.mdp.latency import fixed_latency
from legged_lbc.mdp.observation_terms import DEFAULT_NOISE

FLAT_COMMAND = TERRAIN_COMMAND
"""The flat-ground axes push, friction, payload and noise walk 0.6 m/s forward; latency and the drives' flat rows
take random commands from the evaluation ranges (the walking criterion's)."""
DRIVE_TASKS = {"drive_flat": ("flat", None),
               "drive_stairs": ("stairs:step_height=0.10,step_width=0.3,direction=up", None)}
"""The unseen-drive axes: flat ground with random commands (tracking) and stairs 0.10 m up."""
OWN_DRIVE = "own"
"""The drive axes' first value: the policy's own training actuator."""
DRIVE_TYPES = ("pd", "sea", "net", "reference_mlp", "reference_lstm")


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
    push_impulses_ns: list[float] = field(default_factory=lambda: [0.0, 50.0, 100.0, 150.0, 200.0, 250.0])
    """Lateral pushes as impulses [N·s]: a force of impulse / push_duration_s held for push_duration_s."""
    push_duration_s: float = 0.5
    friction: list[float] = field(default_factory=lambda: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2])
    payload_kg: list[float] = field(default_factory=lambda: [0.0, 5.0, 10.0, 15.0])
    noise_scale: list[float] = field(default_factory=lambda: [1.0, 2.0, 3.0])
    latency_ms: list[float] = field(default_factory=lambda: [0.0, 10.0, 20.0, 40.0])
    """Sensing-to-actuation latency, half as observation and half as action delay (mdp/latency.py)."""
    drives: list[str] = field(default_factory=list)
    """Actuators in place of the training one, `TYPE:PATH` (e.g. reference_lstm:FILE.pt); [] skips the drive axes."""
    deciding: list[str] = field(default_factory=list)
    """`axis=value` rows that decide comparisons (docs/design.md §9): run with `deciding_episodes` episodes."""
    deciding_episodes: int = 64

    def validate(self) -> None:
        bad = [t for t in self.terrains if t not in SWEEPS]
        if bad:
            raise ConfigError(f"suite terrains {bad} are unknown; valid: {list(SWEEPS)}")
        bad = [p for p in self.protocols if p not in PROTOCOLS]
        if bad:
            raise ConfigError(f"suite protocols {bad} are unknown; valid: {list(PROTOCOLS)}")
        checks = {"episodes": self.episodes >= 1, "seconds": self.seconds > 0, "terrain_levels": self.terrain_levels >= 2,
                  "speeds_mps": all(0 < v <= 2.0 for v in self.speeds_mps),
                  "push_impulses_ns": all(0 <= f <= 500 for f in self.push_impulses_ns),
                  "push_duration_s": 0 < self.push_duration_s <= 5.0,
                  "friction": all(0 < m <= 3.0 for m in self.friction),
                  "payload_kg": all(0 <= m <= 50 for m in self.payload_kg),
                  "noise_scale": all(0 <= k <= 10 for k in self.noise_scale),
                  "latency_ms": all(0 <= v <= 200 for v in self.latency_ms)}
        ranges = {"episodes": ">= 1", "seconds": "> 0", "terrain_levels": ">= 2", "speeds_mps": "in (0, 2] m/s",
                  "push_impulses_ns": "in [0, 500] N·s", "push_duration_s": "in (0, 5] s",
                  "friction": "in (0, 3]", "payload_kg": "in [0, 50] kg", "noise_scale": "in [0, 10]",
                  "latency_ms": "in [0, 200] ms"}
        bad = [f"{k} ({ranges[k]})" for k, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(f"suite values out of range: {', '.join(bad)}")
        for ms in self.latency_ms:
            fixed_latency(ms, 0.005)
        for spec in self.drives:
            drive_config(spec)
        if self.deciding_episodes < 1:
            raise ConfigError(f"suite deciding_episodes must be >= 1, got {self.deciding_episodes}")
        cells = {cell_key(j.axis, j.value) for j in suite_jobs(self)}
        bad = [d for d in self.deciding if cell_key(*d.partition("=")[::2]) not in cells]
        if bad:
            raise ConfigError(f"suite deciding rows {bad} are not cells of the grid (axis=value, e.g. hills=1.0 or "
                              f"push=200)")


def cell_key(axis: str, value: float | str) -> tuple[str, float | str]:
    """(axis, value) with numeric values as floats, so `hills=1.0` names the cell of amplitude 1."""
    try:
        return axis.strip(), float(value)
    except ValueError:
        return axis.strip(), str(value).strip()


def drive_config(spec: str) -> ActuatorConfig:
    """`TYPE:PATH` → the actuator config; an unknown type or a missing file is refused naming it."""
    kind, sep, path = spec.partition(":")
    if not sep or kind not in DRIVE_TYPES:
        raise ConfigError(f"suite drive '{spec}' must be TYPE:PATH with TYPE one of {list(DRIVE_TYPES)}")
    if not Path(resolve_path(path)).is_file():
        raise ConfigError(f"suite drive file '{path}' does not exist (the reference drives live in "
                          f"../shared/reference/actuators/; `drives: []` skips the drive axes)")
    return ActuatorConfig(type=kind, path=path)


def drive_label(spec: str) -> str:
    """A drive's name in tables: its file's stem (`own`: the policy's training actuator)."""
    return spec if spec == OWN_DRIVE else Path(spec.partition(":")[2]).stem


def load_suite(path: str | Path) -> SuiteConfig:
    """The suite grid from YAML (unknown keys and out-of-range values are refused, naming them)."""
    return load_config(SuiteConfig, path)


@dataclass(frozen=True)
class Job:
    """One cell of the grid: an axis value under one protocol."""

    axis: str
    value: float | str
    protocol: str
    terrain: str = "flat"
    command: tuple[float, float, float] | None = None
    push: float = 0.0
    push_duration_s: float = 5.0
    adjust: Callable[[EnvConfig], None] | None = None
    episodes: int | None = None
    """Episodes of this cell (None: the suite's); deciding rows run more."""

    @property
    def changes_env(self) -> bool:
        """True where the job edits the env (an exported policy cannot run it: friction, payload, noise, ...)."""
        return self.adjust is not None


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


def _latency(ms: float) -> Callable[[EnvConfig], None]:
    def adjust(cfg: EnvConfig) -> None:
        cfg.latency = fixed_latency(ms, cfg.sim.timestep)
    return adjust


def _drive(spec: str) -> Callable[[EnvConfig], None] | None:
    if spec == OWN_DRIVE:
        return None
    actuator = drive_config(spec)

    def adjust(cfg: EnvConfig) -> None:
        cfg.actuator = replace(actuator)
    return adjust


def suite_jobs(cfg: SuiteConfig) -> list[Job]:
    jobs = []
    for protocol in cfg.protocols:
        for name in cfg.terrains:
            sweep = SWEEPS[name]
            jobs += [Job(name, v, protocol, terrain=sweep.spec(v)) for v in sweep.values(cfg.terrain_levels)]
        jobs += [Job("speed", v, protocol, command=(v, 0.0, 0.0)) for v in cfg.speeds_mps]
        jobs += [Job("push", j, protocol, command=FLAT_COMMAND, push=j / cfg.push_duration_s,
                     push_duration_s=cfg.push_duration_s) for j in cfg.push_impulses_ns]
        jobs += [Job("friction", m, protocol, command=FLAT_COMMAND, adjust=_friction(m)) for m in cfg.friction]
        jobs += [Job("payload", m, protocol, command=FLAT_COMMAND, adjust=_payload(m)) for m in cfg.payload_kg]
        jobs += [Job("noise", k, protocol, command=FLAT_COMMAND, adjust=_noise(k)) for k in cfg.noise_scale]
        jobs += [Job("latency", ms, protocol, adjust=_latency(ms)) for ms in cfg.latency_ms]   # random commands
        if cfg.drives:
            for axis, (terrain, command) in DRIVE_TASKS.items():
                jobs += [Job(axis, drive_label(d), protocol, terrain=terrain, command=command, adjust=_drive(d))
                         for d in [OWN_DRIVE, *cfg.drives]]
    if cfg.deciding:
        deciding = {cell_key(*d.partition("=")[::2]) for d in cfg.deciding}
        jobs = [replace(j, episodes=cfg.deciding_episodes) if cell_key(j.axis, j.value) in deciding else j
                for j in jobs]
    return jobs


MJCF_AXES = ("hills", "steps", "stairs_up", "stairs_down", "speed", "push")
"""The axes a policy runs in another MuJoCo model (sim-to-sim: nominal dynamics only)."""


def _runs(policy: str, job: Job, mjcf: str | None) -> bool:
    """Whether `policy` runs `job`: an exported policy (here or in another model) only nominal, unchanged envs."""
    onnx = mjcf is not None or policy_kind(policy) == ONNX
    return not onnx or (PROTOCOLS[job.protocol] and not job.changes_env and (mjcf is None or job.axis in MJCF_AXES))


def run_suite(cfg: SuiteConfig, policies: list[str], out_dir: str | Path, progress: bool = True,
              mjcf: str | None = None) -> dict:
    """Evaluate every policy on every job; write report.json, report.md and the plots into `out_dir`. Policies
    are checkpoints, `.onnx` files (through the deploy runner in our model: the nominal rows that do not edit the
    env) or `ftg` (`eval/policies.py`). With `mjcf`, the policies are ONNX files run through the deploy runner in
    that model (`eval/sim2sim.py`), on the terrain, speed and push axes with nominal dynamics."""
    from tqdm import tqdm

    for p in policies:      # bad paths or kinds fail before any simulation
        if mjcf is not None and (not str(p).endswith(".onnx") or not Path(p).is_file()):
            raise ConfigError(f"--mjcf runs exported policies: '{p}' is not an existing .onnx file "
                              f"(export it with scripts/export_onnx.py)")
    envs = {p: policy_env_config(p) for p in policies} if mjcf is None else {}
    if mjcf is not None:
        cfg = replace(cfg, protocols=["nominal"])
    jobs = suite_jobs(cfg)
    if mjcf is not None:
        from legged_lbc.eval.sim2sim import run_sim2sim
    cells = [(job, p) for job in jobs for p in policies if _runs(p, job, mjcf)]
    rows = []
    bar = tqdm(total=len(cells), desc="suite", unit="eval", disable=not progress, dynamic_ncols=True)
    for job, p in cells:
        episodes = job.episodes or cfg.episodes
        if mjcf is None:
            r = evaluate_policy(p, envs[p], episodes, cfg.seconds, cfg.seed, terrain=job.terrain,
                                command=job.command, push=job.push, nominal=PROTOCOLS[job.protocol],
                                adjust=job.adjust, push_duration_s=job.push_duration_s)
        else:
            r = run_sim2sim(p, mjcf, job.terrain, episodes, cfg.seconds, cfg.seed, job.command, push=job.push,
                            push_duration_s=job.push_duration_s)
        rows.append({"axis": job.axis, "value": job.value, "protocol": job.protocol, "terrain": job.terrain,
                     "policy": p, **{k: v for k, v in r.as_dict().items() if k != "model"}})
        bar.update(1)
        bar.set_postfix(axis=job.axis, value=str(job.value))
    bar.close()
    report = {"suite": asdict(cfg), "policies": policies, "mjcf": mjcf, "rows": rows}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2))
    from legged_lbc.eval.suite_plots import plot_report
    from legged_lbc.eval.suite_report import report_markdown

    (out / "report.md").write_text(report_markdown(report))
    plot_report(report, out)
    return report
