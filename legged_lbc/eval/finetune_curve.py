"""`benchmark.py finetune-curve`: a target-world fine-tune's tracking and success against robot time.

A run of `train_student_rl.py` with `target.enabled` (docs/design.md §8.2) spends robot time, the sum over all
simulated robots. This module evaluates the student it started from and the run's checkpoints in that run's own
target world — flat ground with random commands (evaluate.py's walking-criterion protocol, nominal), on several
seeds — and reports success, lin and yaw error against robot time:

- in another MJCF (`target.mjcf`, e.g. Menagerie's ANYmal C) each checkpoint is exported to ONNX and run through
  the deploy runner in that model (`sim2sim.run_sim2sim`), as a deployed student would run there;
- in our model with another drive (`target.mjcf` unset) the checkpoint runs in the run's env (its drive, nominal).

Robot time of checkpoint `model_<i>.pt` is (i + 1) iterations × steps × envs × the policy step, as the run logs it
(`Perf/robot_time_s`) for one process; a run under torchrun spent its ranks' number times that.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import yaml

from legged_lbc.config import ConfigError
from legged_lbc.learning.checkpoint import Checkpoint, run_checkpoints


def run_config(run_dir: str | Path):
    """The run folder's `config.yaml` as a StudentRLTrainConfig (ConfigError if the folder is not a target-world
    fine-tune)."""
    from legged_lbc.config import load_config
    from legged_lbc.learning.student_rl_training import StudentRLTrainConfig

    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise ConfigError(f"'{run_dir}' has no config.yaml: pass the --run-dir of a train_student_rl.py run")
    cfg = load_config(StudentRLTrainConfig, data=yaml.safe_load(path.read_text()))
    if not cfg.target.enabled:
        raise ConfigError(f"'{run_dir}' is not a target-world fine-tune (target.enabled is false in its config.yaml)")
    return cfg


def curve_points(run_dir: str | Path, every: int) -> list[tuple[int, Path]]:
    """(iteration, checkpoint) of the run's checkpoints, every `every`-th one and always the last."""
    paths = run_checkpoints(run_dir)
    if not paths:
        raise ConfigError(f"'{run_dir}' holds no model_<iteration>.pt yet")
    chosen = paths[::every] if paths[-1] in paths[::every] else paths[::every] + [paths[-1]]
    return [(int(p.stem.split("_")[1]), p) for p in chosen]


def _evaluate_flat(policy: Path, cfg, env_cfg, seeds: list[int], episodes: int, seconds: float) -> dict[int, dict]:
    """{seed: metrics} of `policy` on flat ground with random commands in the run's target world."""
    out: dict[int, dict] = {}
    if cfg.target.mjcf:
        from legged_lbc.deploy.export import export_onnx
        from legged_lbc.eval.sim2sim import run_sim2sim
        from legged_lbc.learning.mjcf_world import resolve_mjcf

        with tempfile.TemporaryDirectory() as tmp:
            onnx = Path(tmp) / "policy.onnx"
            export_onnx(policy, onnx)
            for seed in seeds:
                out[seed] = vars(run_sim2sim(onnx, resolve_mjcf(cfg.target.mjcf), "flat", episodes, seconds, seed))
    else:
        from legged_lbc.eval.evaluation import evaluate_checkpoint

        for seed in seeds:
            out[seed] = vars(evaluate_checkpoint(policy, env_cfg, episodes, seconds, seed, "flat", nominal=True))
    keep = ("success_rate", "fall_rate", "mean_lin_vel_error", "mean_yaw_rate_error")
    return {s: {k: float(m[k]) for k in keep} for s, m in out.items()}


def finetune_curve(run_dir: str | Path, every: int = 1, seeds: tuple[int, ...] = (123, 1, 2), episodes: int = 16,
                   seconds: float = 10.0, progress: bool = True) -> dict:
    """Evaluate the run's start student and its checkpoints (see the module docstring); returns the report."""
    from legged_lbc.actuators.base import resolve_path
    from legged_lbc.learning.policy import checkpoint_train_config

    if every < 1 or episodes < 1 or not seconds > 0 or not seeds:
        raise ConfigError("--every and --episodes must be >= 1, --seconds > 0 and --seeds name at least one seed")
    cfg = run_config(run_dir)
    points = curve_points(run_dir, every)
    env_cfg = checkpoint_train_config(points[-1][1]).env   # the target world's env (our model: its drive)
    robot_step_s = cfg.num_steps_per_env * env_cfg.num_envs * env_cfg.policy_dt   # one process's run
    start = Path(resolve_path(cfg.student))
    rows = []
    todo = [(-1, start)] + points
    for k, (it, path) in enumerate(todo):
        per_seed = _evaluate_flat(path, cfg, env_cfg, list(seeds), episodes, seconds)
        info = Checkpoint.load(path).infos if it >= 0 else {}
        row = {"iteration": it, "checkpoint": str(path), "robot_time_s": (it + 1) * robot_step_s,
               "train_wall_s": float(info.get("train_wall_s", 0.0)) if it >= 0 else 0.0,
               "seeds": {str(s): m for s, m in per_seed.items()}}
        for key in ("success_rate", "mean_lin_vel_error", "mean_yaw_rate_error"):
            vals = np.array([m[key] for m in per_seed.values()])
            row[f"{key}_mean"], row[f"{key}_min"], row[f"{key}_max"] = float(vals.mean()), float(vals.min()), float(vals.max())
        rows.append(row)
        if progress:
            print(f"[{k + 1}/{len(todo)}] iteration {it}: robot time {row['robot_time_s'] / 3600:.2f} h, "
                  f"lin {row['mean_lin_vel_error_min']:.3f}-{row['mean_lin_vel_error_max']:.3f}, "
                  f"yaw {row['mean_yaw_rate_error_min']:.3f}-{row['mean_yaw_rate_error_max']:.3f}, "
                  f"success {row['success_rate_min']:.2f}-{row['success_rate_max']:.2f}", flush=True)
    world = cfg.target.mjcf or f"our model, {env_cfg.actuator.type} drive ({env_cfg.actuator.path})"
    return {"run_dir": str(run_dir), "world": world, "start": str(start), "num_envs": env_cfg.num_envs,
            "seeds": list(seeds), "episodes": episodes, "seconds": seconds, "robot_time_per_iteration_s": robot_step_s,
            "protocol": "flat ground, random commands, nominal (the walking criterion's)", "points": rows}


def markdown(report: dict) -> str:
    """One line per evaluated point: robot time, wall time, success and errors (min-max over the seeds)."""
    lines = [f"Target world: {report['world']}; {len(report['seeds'])} seeds x {report['episodes']} episodes x "
             f"{report['seconds']:g} s, {report['protocol']}", "",
             "| iteration | robot time [h] | training wall [min] | success | lin err [m/s] | yaw err [rad/s] |",
             "|---|---|---|---|---|---|"]
    for r in report["points"]:
        lines.append(f"| {'start' if r['iteration'] < 0 else r['iteration']} | {r['robot_time_s'] / 3600:.2f} | "
                     f"{r['train_wall_s'] / 60:.1f} | {r['success_rate_min']:.2f}-{r['success_rate_max']:.2f} | "
                     f"{r['mean_lin_vel_error_min']:.3f}-{r['mean_lin_vel_error_max']:.3f} | "
                     f"{r['mean_yaw_rate_error_min']:.3f}-{r['mean_yaw_rate_error_max']:.3f} |")
    return "\n".join(lines)


def plot(report: dict, path: str | Path) -> Path:
    """Lin and yaw error (mean over seeds, min-max band) and success against robot time."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from legged_lbc.eval.teacher_compare import save_plot

    pts = report["points"]
    t = np.array([p["robot_time_s"] for p in pts]) / 3600.0
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, label, color in (("mean_lin_vel_error", "lin err [m/s]", "tab:blue"),
                              ("mean_yaw_rate_error", "yaw err [rad/s]", "tab:orange")):
        ax.plot(t, [p[f"{key}_mean"] for p in pts], marker="o", color=color, label=label)
        ax.fill_between(t, [p[f"{key}_min"] for p in pts], [p[f"{key}_max"] for p in pts], color=color, alpha=0.2)
    ax.set_xlabel("robot time [h] (sum over simulated robots)")
    ax.set_ylabel("tracking error (flat, random commands)")
    ax.legend()
    ax.grid(alpha=0.3)
    ax2.plot(t, [p["success_rate_mean"] for p in pts], marker="o", color="tab:green")
    ax2.set_ylim(-0.05, 1.05)
    ax2.set_xlabel("robot time [h]")
    ax2.set_ylabel("success")
    ax2.grid(alpha=0.3)
    world = str(report["world"])
    fig.suptitle(f"fine-tune in {Path(world).name if world.endswith('.xml') else world}", fontsize=9)
    return save_plot(fig, path)
