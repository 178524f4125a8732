"""Student training: the config, the rsl_rl configuration, and a runner (rsl_rl's `DistillationRunner` with
atomic checkpoints, safe loading, a progress bar and resume) that distills a shipped or trained teacher into
the blind student (`models/student.py`, `distillation.py`). The env is the teacher's training env (terrain
curriculum, domain randomization, actuator model), with the student's history on top."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import torch
from rsl_rl.runners import DistillationRunner

from legged_lbc.config import ConfigError, deep_merge, load_config, read_config_file
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.learning import distributed
from legged_lbc.learning.checkpoint import STUDENT, TEACHER, Checkpoint, CheckpointError
from legged_lbc.learning.distillation import MODES
from legged_lbc.learning.runners import (CheckpointedRunner, attach_progress_logger, learn, resume_latest,
                                         seed_everything, update_on_all_cores)
from legged_lbc.learning.training import TrainConfig, make_rank_env, rsl_rl_config


@dataclass
class StudentModelConfig:
    encoder: str = "tcn"
    """tcn: causal dilated TCN over the window; mlp: an MLP over the flattened window."""
    history: int = 100
    """Past policy steps the student sees (its window is history + 1 frames; 100 = 2 s at 50 Hz; 0 = TCN-1)."""
    channels: int = 34
    kernel_size: int = 5
    latent_activation: str = "none"
    """none or tanh. The shipped teacher's latent is a linear layer's output (6 % of its values beyond ±1)."""
    mlp_hidden_dims: list[int] = field(default_factory=lambda: [256, 128])
    """Hidden layers of the `mlp` encoder."""
    train_head: bool = True
    """Fine-tune the action head copied from the teacher (False: keep it frozen)."""
    head_hidden_dims: list[int] = field(default_factory=lambda: [256, 128, 64])
    """The action head (the teacher's MLP; set from the teacher checkpoint)."""
    activation: str = "elu"
    """The head's activation (the teacher's)."""
    latent_dim: int = 64
    """The latent the encoder matches (the teacher's privileged latent)."""


@dataclass
class DistillationConfig:
    mode: str = "dagger"
    """dagger: the student acts (on-policy); bc: the teacher acts (behaviour cloning)."""
    beta: float = 0.0
    """DAgger's initial share of teacher actions (decays linearly to 0 over beta_decay_iterations)."""
    beta_decay_iterations: int = 0
    action_loss_weight: float = 1.0
    latent_loss_weight: float = 1.0
    learning_rate: float = 5e-4
    num_learning_epochs: int = 4
    num_mini_batches: int = 4
    max_grad_norm: float = 1.0

    def validate(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"algorithm.mode '{self.mode}' is unknown; valid: {list(MODES)}")


@dataclass
class StudentTrainConfig:
    teacher: str = "export/anymal_c/teacher_rough.pt"
    """The teacher checkpoint; its env config is the base of `env`."""
    init_from: str | None = None
    """A student checkpoint whose weights start this student (fine-tuning, e.g. in another randomization): its
    model must match `model`; fresh optimizer and iteration count. None: the head from the teacher, a new encoder."""
    seed: int = 1
    max_iterations: int = 3000
    num_steps_per_env: int = 24
    save_interval: int = 25
    env: EnvConfig = field(default_factory=EnvConfig)
    model: StudentModelConfig = field(default_factory=StudentModelConfig)
    algorithm: DistillationConfig = field(default_factory=DistillationConfig)


def load_student_config(path: str | Path | None, overrides: list[str] | None = None,
                        teacher: str | None = None) -> StudentTrainConfig:
    """The student config: the teacher checkpoint's env config, then the YAML file, then `key=value` overrides;
    `env.student_history` follows `model.history`."""
    from legged_lbc import REPO_ROOT

    data = read_config_file(path) if path else {}
    if teacher:
        data["teacher"] = teacher
    teacher_path = data.get("teacher", StudentTrainConfig.teacher)
    found = teacher_path if Path(teacher_path).exists() else str(REPO_ROOT / teacher_path)
    teacher_cfg = load_config(TrainConfig, data=Checkpoint.load(found).require_kind(TEACHER).config)
    head = {"head_hidden_dims": teacher_cfg.model.hidden_dims, "activation": teacher_cfg.model.activation,
            "latent_dim": teacher_cfg.model.latent_dim}
    data = deep_merge({"env": asdict(teacher_cfg.env), "model": head}, data)
    cfg = load_config(StudentTrainConfig, data={**data, "teacher": teacher_path}, overrides=overrides)
    if cfg.env.student_history not in (None, cfg.model.history):
        raise ConfigError(f"env.student_history ({cfg.env.student_history}) differs from model.history "
                          f"({cfg.model.history}); set model.history only, the env follows it")
    cfg.env.student_history = cfg.model.history
    return cfg


def teacher_path(cfg: StudentTrainConfig) -> Path:
    """The teacher checkpoint (relative paths from the working folder, else from the repository)."""
    from legged_lbc import REPO_ROOT

    return Path(cfg.teacher) if Path(cfg.teacher).exists() else REPO_ROOT / cfg.teacher


def rsl_rl_student_config(cfg: StudentTrainConfig, with_teacher: bool = True) -> dict:
    """The plain-dict configuration of rsl_rl's DistillationRunner (`with_teacher`: also the teacher's model,
    read from the teacher checkpoint; not needed to run a trained student)."""
    m = cfg.model
    enc = ({"channels": m.channels, "kernel_size": m.kernel_size} if m.encoder == "tcn"
           else {"hidden_dims": m.mlp_hidden_dims})
    out = {
        "num_steps_per_env": cfg.num_steps_per_env,
        "save_interval": cfg.save_interval,
        "obs_groups": {"student": ["student"], "teacher": ["policy", "privileged"]},
        "algorithm": {"class_name": "legged_lbc.learning.distillation:StudentDistillation", **asdict(cfg.algorithm)},
        "student": {"class_name": "legged_lbc.learning.models.student:StudentModel", "history": m.history,
                    "encoder": m.encoder, "latent_dim": m.latent_dim, "hidden_dims": m.head_hidden_dims,
                    "activation": m.activation, "encoder_cfg": {**enc, "latent_activation": m.latent_activation},
                    "train_head": m.train_head},
        "logger": "tensorboard",
        "check_for_nan": True,
    }
    if with_teacher:
        teacher_rl = rsl_rl_config(load_config(TrainConfig, data=Checkpoint.load(teacher_path(cfg)).config))
        out["teacher"] = teacher_rl["actor"]
        out["obs_groups"]["teacher"] = teacher_rl["obs_groups"]["actor"]
    return out


def _postfix(s: dict) -> dict:
    losses = s.get("losses", {})
    return {"sps": f"{s['steps_per_s']:.0f}", "act": f"{losses.get('action', float('nan')):.3f}",
            "lat": f"{losses.get('latent', float('nan')):.3f}", "fall": f"{s.get('/episode/fall_rate', float('nan')):.2f}",
            "vel_err": f"{s.get('/tracking/lin_vel_error', float('nan')):.2f}"}


class StudentRunner(CheckpointedRunner, DistillationRunner):
    """DistillationRunner with atomic checkpoints carrying the config, weights-only loading and the teacher check."""

    MODEL_KIND = STUDENT

    def __init__(self, env: LeggedEnv, cfg: StudentTrainConfig, log_dir: str | None,
                 on_iteration: Callable[[int, dict], None] | None = None) -> None:
        self.train_cfg = cfg
        with distributed.quiet_unless_main():
            super().__init__(env, rsl_rl_student_config(cfg), log_dir=log_dir, device=distributed.context().device)
        attach_progress_logger(self, env, asdict(cfg), cfg.max_iterations, on_iteration, postfix=_postfix)
        update_on_all_cores(self.alg)
        self.alg.history_source = lambda: torch.from_numpy(env.observation_history()).to(self.device)

    def checkpoint_infos(self) -> dict:
        return {"teacher": self.train_cfg.teacher}

    def load_teacher(self, path: str) -> None:
        """Load the teacher (a teacher checkpoint whose groups fit this env) and start the student's head and
        normalization from it."""
        ckpt = Checkpoint.load(path).require_kind(TEACHER)
        env_dims = self.obs_dims()
        for group, dim in ckpt.obs_dims.items():
            if group in ("policy", "privileged") and env_dims.get(group) != dim:
                raise CheckpointError(f"teacher '{path}' was trained on observation group '{group}' of size {dim}, "
                                      f"the student config's env gives {env_dims.get(group)}; use the teacher's "
                                      f"env settings (robot, actions) in the student config")
        try:
            self.alg.load(ckpt.data, {"teacher": True}, strict=True)
        except RuntimeError as exc:
            raise CheckpointError(f"teacher '{path}' does not match the teacher model of its config: {exc}") from exc
        self.alg.student.init_from_teacher(self.alg.teacher)
        self.inherit_lineage(ckpt)

    def init_student_from(self, path: str) -> None:
        """Start the student from another student checkpoint's weights (fine-tuning)."""
        from legged_lbc.actuators.base import resolve_path

        ckpt = Checkpoint.load(resolve_path(path)).require_kind(STUDENT)
        try:
            self.alg.student.load_state_dict(ckpt.weights, strict=True)
        except RuntimeError as exc:
            raise CheckpointError(f"init_from '{path}' does not match the student model of this config: {exc}") from exc
        self.inherit_lineage(ckpt)   # its lineage includes its own teacher's

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True,
             map_location: str | None = None) -> dict:
        """Resume: the student, its frozen teacher copy, the optimizer and the iteration count (β's schedule)."""
        infos = super().load(path, load_cfg or {"student": True, "teacher": True, "optimizer": True,
                                                "iteration": True}, strict)
        self.alg.num_updates = self.current_learning_iteration
        return infos


def train_student(cfg: StudentTrainConfig, run_dir: Path, resume: bool = False,
                  on_iteration: Callable[[int, dict], None] | None = None,
                  runner_holder: dict | None = None) -> StudentRunner:
    """Distill `cfg.teacher` into a student in `run_dir` (checkpoints every `save_interval` iterations and on
    Ctrl-C). A fresh run continues the teacher's terrain curriculum; `resume` continues the run's own. Under
    torchrun (`distributed.setup` first) every rank calls this with the same arguments."""
    seed_everything(distributed.rank_seed(cfg.seed, distributed.context().rank))
    cfg.env.seed = cfg.seed
    env = make_rank_env(cfg.env, cfg.seed)
    runner = StudentRunner(env, cfg, str(run_dir), on_iteration=on_iteration)
    if runner_holder is not None:
        runner_holder["runner"] = runner
    if resume:
        resume_latest(runner, run_dir)
    else:
        runner.load_teacher(str(teacher_path(cfg)))
        if cfg.init_from:
            runner.init_student_from(cfg.init_from)
        state = Checkpoint.load(teacher_path(cfg)).curriculum
        if state and env.curriculum_state():
            try:
                env.load_curriculum_state(state, restart_at=0, by_type=True)
            except ConfigError:
                pass
    learn(runner, env, run_dir, cfg.max_iterations)
    return runner
