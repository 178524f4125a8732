"""The whole pipeline in one run folder: flat teacher (ideal PD joints, then fine-tuned onto the actuator net)
→ rough teacher (the greedy soup of its run's checkpoints, and its ONNX export) → DAgger student → ONNX export → evaluation report → its verdict against
the shipped policies → video (`scripts/pipeline.py`, `make train`).

Each stage is a script run in a subprocess with its log in `<run>/logs/<stage>.log`. A stage whose output
exists is skipped; an interrupted training stage resumes from its last checkpoint; a failed stage stops the
pipeline naming its log. `FROM=<stage>` takes that stage's output (and the ones before it) from the shipped
artifacts in `export/anymal_c/` instead of training them. Presets scale the stages (`quick`: toy scale, to
check an install or a change end to end in minutes; its policies need not walk). `<run>/pipeline.json` holds
each stage's status and wall time, and the run's provenance (commit, CPU, preset, processes).

The flat teacher is bootstrapped with ideal PD joints on elliptic friction cones (through the actuator net from
scratch it does not learn to track: docs/design.md §6; from a PD teacher trained on pyramidal cones the rough
teacher did worse on hills and stairs down: §7) and then fine-tuned on flat ground through the net, so the rough
stage starts from a teacher that walks on the drive it trains with (docs/design.md §7: started from the PD
teacher, the rough stage spent its first 0.6 h relearning to walk).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError

SHIPPED = REPO_ROOT / "export" / "anymal_c"


@dataclass(frozen=True)
class Stage:
    name: str
    output: str
    """File in the run folder that marks the stage as done."""
    shipped: str | None = None
    """The shipped artifact `FROM=` uses instead (under export/anymal_c/); a stage before FROM without one is
    skipped (the PD bootstrap of the shipped flat teacher, which is on the actuator net)."""


STAGES = (
    Stage("flat_teacher_pd", "flat_teacher_pd.pt"),
    Stage("flat_teacher", "flat_teacher.pt", "teacher_flat.pt"),
    Stage("rough_teacher", "rough_teacher.pt", "teacher_rough.pt"),
    Stage("teacher_onnx", "teacher_rough.onnx", "teacher_rough.onnx"),
    Stage("student", "student.pt", "student.pt"),
    Stage("onnx", "student.onnx"),
    Stage("report", "report/report.md"),
    Stage("verdict", "report/verdict.md"),
    Stage("video", "student.mp4"),
)
STAGE_NAMES = [s.name for s in STAGES]
TRAINING_STAGES = ("flat_teacher_pd", "flat_teacher", "rough_teacher", "student")
FROM_CHOICES = [s.name for s in STAGES if s.shipped and s.name in TRAINING_STAGES]
ACTUATOR_NET = ["env.actuator.type=net", "env.actuator.path=export/anymal_c/actuators/sea_fit.pt"]
DRIVE_CURRICULUM = ["env.actuator.pd_blend_iterations=400"]
"""The PD teacher meets the net through a PD share falling to 0 over 400 iterations: switched at once, it falls on
the net and one run of the stage settled into stepping in place (docs/design.md §6)."""
PD_BOOTSTRAP_CONTACTS = ["env.sim.cone=elliptic", "env.sim.impratio=100"]
"""The PD bootstrap on elliptic friction cones at impratio 100, the contacts the shipped `teacher_flat.pt` was trained
on; the stages after it keep the pyramidal cones at 10 that make rough terrain cheap (docs/design.md §2). From this
stage on pyramidal cones the rough teacher did worse at iteration 3000 on hills 1.0 and stairs down (two seeds) than
from it on elliptic cones (one draw; docs/design.md §7, "The PD teacher's contacts")."""
TEACHER_STAGES = {   # stage → (config, the stage output it starts from, overrides)
    "flat_teacher_pd": ("teacher_flat.yaml", None, PD_BOOTSTRAP_CONTACTS),
    "flat_teacher": ("teacher_flat.yaml", "flat_teacher_pd.pt", ACTUATOR_NET + DRIVE_CURRICULUM),
    "rough_teacher": ("teacher_rough.yaml", "flat_teacher.pt", []),
}


@dataclass
class Preset:
    flat_teacher_pd: list[str] = field(default_factory=list)
    flat_teacher: list[str] = field(default_factory=list)
    rough_teacher: list[str] = field(default_factory=list)
    student: list[str] = field(default_factory=list)
    suite: str = "configs/eval_suite.yaml"
    video: list[str] = field(default_factory=lambda: ["--seconds", "10"])


PRESETS = {
    "default": Preset(),
    "quick": Preset(
        flat_teacher_pd=["env.num_envs=32", "max_iterations=6", "save_interval=2", "num_steps_per_env=12"],
        flat_teacher=["env.num_envs=32", "max_iterations=4", "save_interval=2", "num_steps_per_env=12"],
        rough_teacher=["env.num_envs=32", "max_iterations=6", "save_interval=2", "num_steps_per_env=12",
                       "soup_greedy.episodes=2", "soup_greedy.seconds=1"],
        student=["env.num_envs=32", "max_iterations=6", "save_interval=2", "num_steps_per_env=12"],
        suite="configs/eval_suite_quick.yaml", video=["--seconds", "5"]),
}


def _py(script: str, *args: str) -> list[str]:
    return [sys.executable, str(REPO_ROOT / "scripts" / script), *args]


def _train(script: str, nproc: int, *args: str) -> list[str]:
    """A training script, under torchrun with `nproc` processes on this machine when nproc > 1."""
    if nproc <= 1:
        return _py(script, *args)
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(nproc),
            str(REPO_ROOT / "scripts" / script), *args]


def _latest(run_dir: Path) -> Path | None:
    from legged_lbc.learning.checkpoint import CheckpointError, latest_checkpoint

    try:
        return latest_checkpoint(run_dir)
    except CheckpointError:
        return None


def stage_command(stage: str, run: Path, preset: Preset, nproc: int = 1) -> list[str]:
    """The command that (re)runs `stage` in `run`; training stages resume where their folder has checkpoints
    and run as `nproc` data-parallel processes (torchrun; env.num_envs per process) when nproc > 1."""
    train_dir = run / stage
    if stage in TEACHER_STAGES:
        cfg, start, overrides = TEACHER_STAGES[stage]
        if _latest(train_dir) is not None:
            return _train("train_teacher.py", nproc, "--resume", str(train_dir), *overrides, *getattr(preset, stage))
        init = [] if start is None else ["--init-from", str(run / start)]
        return _train("train_teacher.py", nproc, "--config", str(REPO_ROOT / "configs" / cfg), "--run-dir",
                      str(train_dir), *init, *overrides, *getattr(preset, stage))
    if stage == "teacher_onnx":
        return _py("export_onnx.py", "--policy", str(run / "rough_teacher.pt"), "--out", str(run / "teacher_rough.onnx"))
    if stage == "student":
        if _latest(train_dir) is not None:
            return _train("train_student.py", nproc, "--resume", str(train_dir), *preset.student)
        return _train("train_student.py", nproc, "--teacher", str(run / "rough_teacher.pt"), "--config",
                      str(REPO_ROOT / "configs" / "student_rough.yaml"), "--run-dir", str(train_dir), *preset.student)
    if stage == "onnx":
        return _py("export_onnx.py", "--policy", str(run / "student.pt"), "--out", str(run / "student.onnx"))
    if stage == "report":
        return _py("evaluate.py", "--suite", str(REPO_ROOT / preset.suite), "--policy", str(run / "rough_teacher.pt"),
                   "--policy", str(run / "student.pt"), "--out", str(run / "report"))
    if stage == "verdict":   # the run's teacher and student against the shipped ones (docs/design.md §9)
        return _py("compare_reports.py", "--pipeline-run", str(run))
    if stage == "video":
        return _py("play.py", "--policy", str(run / "student.onnx"), "--terrain", "stairs:step_height=0.1,step_width=0.3",
                   "--video", str(run / "student.mp4"), *preset.video)
    raise ConfigError(f"unknown stage '{stage}'; stages: {STAGE_NAMES}")


def _finish_training(stage: str, run: Path) -> None:
    """Copy the training's output to the stage's output (atomically): its `soup.pt` where the config ends with a
    soup (`soup_last`, `soup_greedy`: the rough teacher's), else its last checkpoint."""
    from legged_lbc.learning.checkpoint import Checkpoint, save_checkpoint
    from legged_lbc.learning.soup import SOUP

    soup = run / stage / SOUP
    last = soup if soup.is_file() else _latest(run / stage)
    if last is None:
        raise RuntimeError(f"stage {stage}: the training wrote no checkpoint (see {run / 'logs' / (stage + '.log')})")
    data = {k: v for k, v in Checkpoint.load(last).data.items() if k not in ("optimizer_state_dict", "teacher_state_dict")}
    save_checkpoint(data, run / f"{stage}.pt")


def _write_status(path: Path, provenance: dict, stages: dict) -> None:
    from legged_lbc.files import write_atomic

    text = json.dumps({"provenance": provenance, "stages": stages}, indent=2).encode()
    write_atomic(path, lambda f: f.write(text))


def read_status(run: Path) -> tuple[dict, dict]:
    """(provenance, {stage: status}) of the run folder's pipeline.json (empty if it has none)."""
    path = run / "pipeline.json"
    if not path.exists():
        return {}, {}
    data = json.loads(path.read_text())
    if "stages" not in data:   # written before pipeline.json carried provenance: the stages alone
        return {}, data
    return data.get("provenance", {}), data["stages"]


def run_pipeline(run: Path, preset_name: str = "default", start_from: str | None = None,
                 stop_after: str | None = None, nproc: int = 1) -> dict:
    """Run (or continue) the pipeline in `run`; returns {stage: {"status", "seconds", "log"}} (also written to
    `<run>/pipeline.json` with the run's provenance: the commit and CPU of each session that ran a stage, the
    preset and processes). `nproc` > 1: the training stages as that many torchrun processes."""
    if preset_name not in PRESETS:
        raise ConfigError(f"unknown PRESET '{preset_name}'; valid: {list(PRESETS)}")
    if start_from is not None and start_from not in FROM_CHOICES:
        raise ConfigError(f"unknown FROM '{start_from}'; valid: {FROM_CHOICES} (the stages with a shipped artifact)")
    if stop_after is not None and stop_after not in STAGE_NAMES:
        raise ConfigError(f"unknown stop stage '{stop_after}'; valid: {STAGE_NAMES}")
    from legged_lbc.sim.batched import default_num_threads

    if not 1 <= nproc <= default_num_threads():
        raise ConfigError(f"NPROC {nproc} does not fit this machine: 1 to {default_num_threads()} processes (one per core)")
    preset = PRESETS[preset_name]
    run.mkdir(parents=True, exist_ok=True)
    (run / "logs").mkdir(exist_ok=True)
    status_path = run / "pipeline.json"
    from legged_lbc.provenance import cpu_name, git_commit

    provenance, status = read_status(run)
    session = {"commit": git_commit(), "cpu": cpu_name(), "preset": preset_name, "nproc": nproc,
               "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    provenance.setdefault("sessions", []).append(session)
    if start_from is not None:   # the shipped artifacts up to and including FROM stand in for training
        for s in STAGES[:STAGE_NAMES.index(start_from) + 1]:
            if s.shipped is None:
                status.setdefault(s.name, {"status": f"skipped (FROM={start_from})", "seconds": 0.0})
            elif not (run / s.output).exists():
                shutil.copyfile(SHIPPED / s.shipped, run / s.output)
                status[s.name] = {"status": f"shipped ({s.shipped})", "seconds": 0.0}
    for s in STAGES:
        if status.get(s.name, {}).get("status", "").startswith("skipped"):
            print(f"[{s.name}] {status[s.name]['status']}", flush=True)
        elif (run / s.output).exists():
            status.setdefault(s.name, {"status": "done", "seconds": 0.0})
            print(f"[{s.name}] done: {run / s.output}", flush=True)
        else:
            log = run / "logs" / f"{s.name}.log"
            cmd = stage_command(s.name, run, preset, nproc)
            print(f"[{s.name}] running (log: {log})", flush=True)
            t0 = time.time()
            with log.open("a") as f:
                f.write(f"$ {' '.join(cmd)}\n")
                f.flush()
                code = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=REPO_ROOT).returncode
            seconds = status.get(s.name, {}).get("seconds", 0.0) + time.time() - t0
            if code != 0:
                status[s.name] = {"status": f"failed (exit {code})", "seconds": seconds, "log": str(log)}
                _write_status(status_path, provenance, status)
                raise RuntimeError(f"stage '{s.name}' failed (exit {code}); see its log {log}")
            if s.name in TRAINING_STAGES:
                _finish_training(s.name, run)
            status[s.name] = {"status": "done", "seconds": seconds, "log": str(log), "commit": session["commit"],
                              "cpu": session["cpu"]}
            _write_status(status_path, provenance, status)
            print(f"[{s.name}] done in {seconds:.0f} s", flush=True)
        if s.name == stop_after:
            break
    _write_status(status_path, provenance, status)
    return status
