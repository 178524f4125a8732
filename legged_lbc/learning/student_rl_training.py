"""Student RL training: the config, the rsl_rl configuration, and a runner (rsl_rl's `OnPolicyRunner` with atomic
checkpoints, safe loading, a progress bar and resume) that fine-tunes a distilled student by PPO with the
teacher's critic (`student_rl.py`). It starts from a student checkpoint's weights (DAgger; the Gaussian head's
std at `algorithm.init_std`) and the teacher's critic; the env is the student's training env (the teacher's
rewards, terrain curriculum and randomization), with the config's `env:` keys on top.

Its checkpoints are of the `student` kind: `student_state_dict` is the student (plus its std, which evaluation
and export drop: they act with the mean), `infos.config` the student's view of this config (a
StudentTrainConfig: env and model), so evaluate.py, export_onnx.py and the suite take them unchanged; the full
RL config is the run folder's config.yaml.

With `target.enabled` the run fine-tunes in the target world (`target_world.py`): rewards a robot can compute,
a critic on the student's own history, no teacher, a budget in robot time; with `target.mjcf` in another MuJoCo
model of the robot (`mjcf_world.py`)."""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import torch
from rsl_rl.runners import OnPolicyRunner

from legged_lbc.actuators.base import resolve_path
from legged_lbc.config import ConfigError, deep_merge, load_config, read_config_file
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.learning import distributed
from legged_lbc.learning.checkpoint import STUDENT, TEACHER, Checkpoint, CheckpointError
from legged_lbc.learning.runners import (CheckpointedRunner, attach_progress_logger, learn, resume_latest,
                                         seed_everything, update_on_all_cores)
from legged_lbc.learning.student_rl import CRITIC_MODES
from legged_lbc.learning.target_world import (TargetWorldConfig, check_world, history_critic_config, iterations_for,
                                              target_env_class)
from legged_lbc.learning.student_training import StudentModelConfig, StudentTrainConfig, rsl_rl_student_config
from legged_lbc.learning.training import TrainConfig, make_rank_env, rsl_rl_config


@dataclass
class StudentRLAlgorithmConfig:
    critic_mode: str = "frozen"
    """frozen: the teacher's critic as V* (variant b, with lam 0); finetune: it keeps learning (variant c, lam 0.95)."""
    lam: float = 0.0
    """GAE λ of the actor's advantages: 0 = the one-step r + γV(s') − V(s) (AggreVaTe-style)."""
    gamma: float = 0.99
    init_std: float = 0.2
    """The Gaussian head's initial std (learned, in log space; a DAgger checkpoint has none)."""
    learning_rate: float = 1e-4
    """The actor's initial learning rate (adaptive: KL target `desired_kl`)."""
    critic_learning_rate: float = 3e-4
    desired_kl: float = 0.01
    schedule: str = "adaptive"
    clip_param: float = 0.2
    entropy_coef: float = 0.0
    value_loss_coef: float = 1.0
    num_learning_epochs: int = 4
    num_mini_batches: int = 4
    """Minibatches of whole envs (each a sequence pass over its window and rollout)."""
    max_grad_norm: float = 1.0
    warmup_ev: float = 0.5
    """The critic warms up (critic-only iterations) until its explained variance on a fresh roll-in reaches this."""
    warmup_max_iterations: int = 20
    """At most this many warm-up iterations (0: no check, the actor learns from the first iteration)."""
    warmup_lam: float = 0.95
    """λ of the warm-up's value targets and of the explained-variance check."""
    imitation_weight: float = 1.0
    """Weight of ‖μ − ā‖² toward the teacher's actions at the first actor update."""
    imitation_anneal_iterations: int = 100
    """Actor updates over which the imitation weight falls linearly to 0 (≤ 0: constant)."""
    anchor_weight: float = 0.0
    """Weight of ‖μ − μ₀‖² toward the actions of the student the run started from (`student`, frozen), constant;
    0: off. In the target world, where no teacher exists, it keeps what the rewards cannot see."""

    def validate(self) -> None:
        if self.critic_mode not in CRITIC_MODES:
            raise ConfigError(f"algorithm.critic_mode '{self.critic_mode}' is unknown; valid: {list(CRITIC_MODES)}")
        if self.init_std <= 0:
            raise ConfigError(f"algorithm.init_std must be > 0, got {self.init_std}")
        if self.anchor_weight < 0:
            raise ConfigError(f"algorithm.anchor_weight must be >= 0 (0: off), got {self.anchor_weight}")


@dataclass
class StudentRLTrainConfig:
    teacher: str = "export/anymal_c/teacher_rough.pt"
    """The teacher checkpoint: its critic (with its observation normalizer) and its actions for the imitation term."""
    student: str = "export/anymal_c/student.pt"
    """The student checkpoint whose weights start the actor (e.g. a DAgger student; weights only)."""
    seed: int = 1
    max_iterations: int = 200
    num_steps_per_env: int = 24
    save_interval: int = 25
    env: EnvConfig = field(default_factory=EnvConfig)
    model: StudentModelConfig = field(default_factory=StudentModelConfig)
    algorithm: StudentRLAlgorithmConfig = field(default_factory=StudentRLAlgorithmConfig)
    target: TargetWorldConfig = field(default_factory=TargetWorldConfig)

    def validate(self) -> None:
        if self.target.enabled and self.algorithm.critic_mode != "finetune":
            raise ConfigError("target.enabled: the critic on the student's history starts untrained; set "
                              "algorithm.critic_mode=finetune")
        if self.max_iterations < 1:
            raise ConfigError(f"max_iterations (the iteration budget) must be >= 1, got {self.max_iterations}")
        if self.save_interval < 1:
            raise ConfigError(f"save_interval must be >= 1, got {self.save_interval}")


def load_student_rl_config(path: str | Path | None, overrides: list[str] | None = None, student: str | None = None,
                           teacher: str | None = None) -> StudentRLTrainConfig:
    """The config: the student checkpoint's env and model, then the YAML file, then `key=value` overrides."""
    data = read_config_file(path) if path else {}
    data.update({k: v for k, v in (("student", student), ("teacher", teacher)) if v})
    student_path = data.get("student", StudentRLTrainConfig.student)
    base = load_config(StudentTrainConfig, data=Checkpoint.load(resolve_path(student_path)).require_kind(STUDENT).config)
    data = deep_merge({"env": asdict(base.env), "model": asdict(base.model)}, data)
    cfg = load_config(StudentRLTrainConfig, data=data, overrides=overrides)
    if cfg.target.enabled:
        check_world(cfg.env, cfg.target)
    if cfg.env.student_history != cfg.model.history:
        raise ConfigError(f"env.student_history ({cfg.env.student_history}) differs from model.history "
                          f"({cfg.model.history}) of student '{student_path}'")
    return cfg


def student_view(cfg: StudentRLTrainConfig) -> StudentTrainConfig:
    """The StudentTrainConfig a checkpoint carries (what evaluation and export read: env, model, teacher)."""
    return StudentTrainConfig(teacher=cfg.teacher, seed=cfg.seed, max_iterations=cfg.max_iterations,
                              num_steps_per_env=cfg.num_steps_per_env, save_interval=cfg.save_interval,
                              env=cfg.env, model=cfg.model)


def rsl_rl_student_rl_config(cfg: StudentRLTrainConfig) -> dict:
    """The plain-dict configuration of the runner: the student actor with a Gaussian head, the teacher's critic
    and actor (both from the teacher checkpoint's config)."""
    alg = asdict(cfg.algorithm)
    init_std = alg.pop("init_std")
    actor = rsl_rl_student_config(student_view(cfg), with_teacher=False)["student"]
    actor["distribution_cfg"] = {"class_name": "GaussianDistribution", "init_std": init_std, "std_type": "log"}
    if cfg.target.enabled:   # no teacher: a critic on the student's own history
        return {"num_steps_per_env": cfg.num_steps_per_env, "save_interval": cfg.save_interval,
                "obs_groups": {"actor": ["student"], "critic": ["student"]},
                "algorithm": {"class_name": "legged_lbc.learning.student_rl:StudentPPO", **alg},
                "actor": actor, "critic": history_critic_config(actor, cfg.target),
                "logger": "tensorboard", "check_for_nan": True}
    teacher_rl = rsl_rl_config(load_config(TrainConfig, data=Checkpoint.load(resolve_path(cfg.teacher)).config))
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "save_interval": cfg.save_interval,
        "obs_groups": {"actor": ["student"], "critic": teacher_rl["obs_groups"]["critic"],
                       "teacher": teacher_rl["obs_groups"]["actor"]},
        "algorithm": {"class_name": "legged_lbc.learning.student_rl:StudentPPO", **alg},
        "actor": actor,
        "critic": teacher_rl["critic"],
        "teacher": teacher_rl["actor"],
        "logger": "tensorboard",
        "check_for_nan": True,
    }


def _postfix(s: dict) -> dict:
    losses = s.get("losses", {})
    return {"sps": f"{s['steps_per_s']:.0f}", "ev": f"{losses.get('critic_explained_variance', float('nan')):.2f}",
            "warmup": int(losses.get("critic_warmup", 0)), "imit": f"{losses.get('imitation_weight', 0.0):.2f}",
            "rew": f"{s['mean_reward']:.2f}", "fall": f"{s.get('/episode/fall_rate', float('nan')):.2f}"}


class StudentRLRunner(CheckpointedRunner, OnPolicyRunner):
    """OnPolicyRunner over `StudentPPO`, writing student checkpoints."""

    MODEL_KIND = STUDENT

    def __init__(self, env: LeggedEnv, cfg: StudentRLTrainConfig, log_dir: str | None,
                 on_iteration: Callable[[int, dict], None] | None = None) -> None:
        self.rl_cfg, self.train_cfg = cfg, student_view(cfg)
        super().__init__(env, rsl_rl_student_rl_config(cfg), log_dir=log_dir, device=distributed.context().device)
        attach_progress_logger(self, env, asdict(cfg), cfg.max_iterations, on_iteration, postfix=_postfix)
        update_on_all_cores(self.alg)
        self.alg.history_source = lambda: torch.from_numpy(env.observation_history()).to(self.device)

    def checkpoint_infos(self) -> dict:
        return {} if self.rl_cfg.target.enabled else {"teacher": self.rl_cfg.teacher}

    def load_teacher(self, path: str) -> None:
        """The teacher's actor (imitation targets) and critic; refused without a critic or for other observations."""
        ckpt = Checkpoint.load(path).require_kind(TEACHER)
        if "critic_state_dict" not in ckpt.data:
            raise CheckpointError(f"teacher '{path}' carries no critic (critic_state_dict): student RL needs the "
                                  f"teacher's value function; use a checkpoint written by train_teacher.py")
        env_dims = self.obs_dims()
        for group in sorted(set(self.alg.critic.obs_groups) | set(self.alg.teacher.obs_groups)):
            dim = ckpt.obs_dims.get(group)
            if dim is not None and env_dims.get(group) != dim:
                role = "critic" if group in self.alg.critic.obs_groups else "actor"
                raise CheckpointError(f"teacher '{path}' has its {role} on observation group '{group}' of size {dim}, "
                                      f"this env gives {env_dims.get(group)}; use the teacher's env settings")
        try:
            self.alg.load({"critic_state_dict": ckpt.data["critic_state_dict"],
                           "teacher_state_dict": ckpt.data["actor_state_dict"]},
                          {"critic": True, "teacher": True}, strict=True)
        except RuntimeError as exc:
            raise CheckpointError(f"teacher '{path}' does not match the teacher model of its config: {exc}") from exc

    def init_student(self, path: str) -> None:
        """Start the actor from a student checkpoint's weights (its std: the checkpoint's, else `init_std`)."""
        ckpt = Checkpoint.load(path).require_kind(STUDENT)
        ckpt.check_obs_dims(self.obs_dims())
        try:
            self.alg.load({"student_state_dict": ckpt.weights}, {"student": True}, strict=True)
        except RuntimeError as exc:
            raise CheckpointError(f"student '{path}' does not match the student model of this config: {exc}") from exc
        self.set_anchor(ckpt.weights)
        critic = self.alg.critic
        if self.alg.sequence_critic:   # the history critic: the actor's normalization and encoder, a fresh head
            critic.obs_normalizer.load_state_dict(self.alg.actor.obs_normalizer.state_dict())
            critic.encoder.load_state_dict(self.alg.actor.encoder.state_dict())

    def set_anchor(self, weights: dict) -> None:
        """With `anchor_weight` > 0: a frozen copy of the actor holding the start student's `weights` (also on
        resume) for the anchor term."""
        if self.alg.anchor_weight <= 0.0:
            return
        anchor = copy.deepcopy(self.alg._raw_actor)
        anchor.load_state_dict(weights, strict=True)
        self.alg.anchor = anchor.eval().requires_grad_(False)


def report_critic_check(it: int, stats: dict) -> None:
    """Print the critic check's explained variance while it warms up, and when the actor starts learning."""
    losses = stats.get("losses", {})
    if "critic_explained_variance" in losses and (losses.get("critic_warmup") or it == 0):
        phase = "warm-up (critic only)" if losses.get("critic_warmup") else "actor and critic"
        print(f"\ncritic check: iteration {it}, explained variance {losses['critic_explained_variance']:.3f} "
              f"on this roll-in, {phase}", flush=True)


def train_student_rl(cfg: StudentRLTrainConfig, run_dir: Path, resume: bool = False,
                     on_iteration: Callable[[int, dict], None] | None = None,
                     runner_holder: dict | None = None) -> StudentRLRunner:
    """Fine-tune `cfg.student` by RL with `cfg.teacher`'s critic in `run_dir` (checkpoints every `save_interval`
    iterations and on Ctrl-C / SIGTERM / time limit); `resume` continues the run's last checkpoint."""
    seed_everything(distributed.rank_seed(cfg.seed, distributed.context().rank))
    cfg.env.seed = cfg.seed
    ctx = distributed.context()
    env = make_rank_env(cfg.env, cfg.seed, target_env_class(cfg.target))   # the target world's env, if enabled
    robot_step_s = cfg.num_steps_per_env * env.num_envs * ctx.world_size * env.dt
    if cfg.target.robot_time_s is not None:
        cfg.max_iterations = iterations_for(cfg.target.robot_time_s, cfg.num_steps_per_env, env.num_envs,
                                            ctx.world_size, env.dt)

    def per_iteration(it: int, stats: dict) -> None:
        stats["robot_time_s"] = (it + 1) * robot_step_s   # robot time: the sum over all simulated robots
        writer = getattr(runner.logger, "writer", None)
        if writer is not None:
            writer.add_scalar("Perf/robot_time_s", stats["robot_time_s"], it)
        if ctx.is_main:
            report_critic_check(it, stats)
        if on_iteration is not None:
            on_iteration(it, stats)

    runner = StudentRLRunner(env, cfg, str(run_dir), on_iteration=per_iteration)
    if runner_holder is not None:
        runner_holder["runner"] = runner
    if resume:
        resume_latest(runner, run_dir)
        runner.set_anchor(Checkpoint.load(resolve_path(cfg.student)).require_kind(STUDENT).weights)
    else:
        if not cfg.target.enabled:
            runner.load_teacher(resolve_path(cfg.teacher))
        runner.init_student(resolve_path(cfg.student))
        state = Checkpoint.load(resolve_path(cfg.student)).curriculum or Checkpoint.load(resolve_path(cfg.teacher)).curriculum
        if state and env.curriculum_state():
            try:
                env.load_curriculum_state(state, restart_at=0, by_type=True)
            except ConfigError:
                pass
    learn(runner, env, run_dir, cfg.max_iterations)
    return runner
