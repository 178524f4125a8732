"""Teacher training: the config, the rsl_rl runner configuration, and a runner with atomic checkpoints,
safe loading, a progress bar and per-iteration callbacks (rsl_rl's PPO and loop are used unchanged)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

from rsl_rl.modules import EmpiricalNormalization
from rsl_rl.runners import OnPolicyRunner

from legged_lbc.learning import distributed
from legged_lbc.learning.checkpoint import TEACHER, Checkpoint
from legged_lbc.learning.runners import (CheckpointedRunner, attach_progress_logger, learn, resume_latest,
                                         seed_everything, update_on_all_cores)
from legged_lbc.learning.soup import SOUP, GreedySoupConfig, soup_run
from legged_lbc.learning.symmetry import SymmetryAugmentation, check_mode
from legged_lbc.config import ConfigError
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.mdp.env_random import global_env_offset


@dataclass
class PPOConfig:
    learning_rate: float = 1e-3
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    entropy_coef: float = 0.005
    value_loss_coef: float = 1.0
    desired_kl: float = 0.01
    schedule: str = "adaptive"
    max_grad_norm: float = 1.0
    symmetry: str | bool = "off"
    """Mirror copies for rsl_rl's symmetry extension (legged_lbc/learning/symmetry.py): off; lr (left–right: each
    minibatch x2); lr_fb (also front–back and both: x4; refused on directional terrain such as stairs). YAML reads a
    bare `off` as false: both mean off. Off, the algorithm config is exactly what it is without these keys."""
    symmetry_augmentation: bool = True
    """With a symmetry mode: append the mirrored samples to every minibatch (data augmentation)."""
    mirror_loss_coeff: float = 0.0
    """With a symmetry mode: weight of rsl_rl's mirror loss, MSE(π(mirror o), mirror π(o)); 0: logged only."""

    def validate(self) -> None:
        self.symmetry = check_mode(self.symmetry)
        if self.mirror_loss_coeff < 0:
            raise ConfigError(f"ppo.mirror_loss_coeff must be >= 0, got {self.mirror_loss_coeff}")


@dataclass
class TeacherModelConfig:
    hidden_dims: list[int] = field(default_factory=lambda: [256, 128, 64])
    activation: str = "elu"
    latent_dim: int = 64
    critic_hidden_dims: list[int] = field(default_factory=lambda: [256, 128, 64])
    init_std: float = 0.5
    obs_normalization: bool = True


@dataclass
class TrainConfig:
    """Under torchrun (README "Distributed training") every key means what it means in one process, per rank:
    `env.num_envs` envs per rank (the total is world size x it), `ppo.num_mini_batches` per rank, the learning
    rate unchanged (the adaptive schedule is synced over the ranks), `seed` rank 0's (the others derive theirs);
    the curriculum's cadence counts the episodes of all ranks."""

    seed: int = 1
    max_iterations: int = 300
    num_steps_per_env: int = 24
    save_interval: int = 10
    soup_last: int = 0
    """When the run ends (its last iteration or its time limit), average its last N checkpoints into
    `soup.pt` in the run folder, the run's output (Wortsman et al. 2022; docs/design.md §7); 0: off."""
    soup_greedy: GreedySoupConfig = field(default_factory=GreedySoupConfig)
    """When the run ends: `soup.pt`, the greedy soup of its own checkpoints scored on the acceptance rows
    (scripts/train_teacher.py runs it after training; legged_lbc/eval/run_soup.py)."""
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    model: TeacherModelConfig = field(default_factory=TeacherModelConfig)

    def validate(self) -> None:
        if self.save_interval < 1:
            raise ConfigError(f"save_interval must be >= 1, got {self.save_interval}")
        if self.soup_last < 0 or self.soup_last == 1:
            raise ConfigError(f"soup_last must be 0 (off) or >= 2 checkpoints, got {self.soup_last}")
        if self.soup_last and self.soup_greedy.enabled:
            raise ConfigError("soup_last and soup_greedy.enabled both write the run's soup.pt; set one of them")


def rsl_rl_config(cfg: TrainConfig) -> dict:
    """The plain-dict configuration rsl_rl's OnPolicyRunner expects."""
    m = cfg.model
    dist = {"class_name": "GaussianDistribution", "init_std": m.init_std}
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "save_interval": cfg.save_interval,
        "obs_groups": {"actor": ["policy", "privileged"], "critic": ["critic"]},
        "algorithm": algorithm_config(cfg.ppo),
        "actor": {"class_name": "legged_lbc.learning.models.teacher:TeacherModel", "hidden_dims": m.hidden_dims,
                  "activation": m.activation, "latent_dim": m.latent_dim,
                  "obs_normalization": m.obs_normalization, "distribution_cfg": dist},
        "critic": {"class_name": "MLPModel", "hidden_dims": m.critic_hidden_dims, "activation": m.activation,
                   "obs_normalization": m.obs_normalization},
        "logger": "tensorboard",
        "check_for_nan": True,
    }


def algorithm_config(ppo: PPOConfig) -> dict:
    """rsl_rl's PPO keyword arguments; with `ppo.symmetry` on also `symmetry_cfg` (mirrored samples are never
    counted as env steps: rsl_rl counts num_steps_per_env x num_envs)."""
    alg = asdict(ppo)
    mode = check_mode(alg.pop("symmetry"))
    augment, coeff = alg.pop("symmetry_augmentation"), alg.pop("mirror_loss_coeff")
    alg = {"class_name": "PPO", **alg}
    if mode != "off":
        alg["symmetry_cfg"] = {"use_data_augmentation": augment, "use_mirror_loss": coeff > 0,
                               "mirror_loss_coeff": coeff, "data_augmentation_func": SymmetryAugmentation(mode)}
    return alg


FINETUNE_LEARNING_RATE = 5e-5
"""Initial learning rate when fine-tuning from a checkpoint without optimizer state: where the adaptive
schedule settles on a trained teacher (4e-5 to 1.3e-4 with 256 envs x 24 steps, measured)."""


class TeacherRunner(CheckpointedRunner, OnPolicyRunner):
    """OnPolicyRunner with atomic checkpoints that carry the config, and weights-only loading."""

    MODEL_KIND = TEACHER

    def __init__(self, env: LeggedEnv, cfg: TrainConfig, log_dir: str | None,
                 on_iteration: Callable[[int, dict], None] | None = None) -> None:
        self.train_cfg = cfg
        rl_cfg = rsl_rl_config(cfg)
        symmetry = rl_cfg["algorithm"].get("symmetry_cfg")
        if symmetry is not None:   # refuse a mirror that does not fit this env before anything is built
            symmetry["data_augmentation_func"].bind(env)
        with distributed.quiet_unless_main():
            super().__init__(env, rl_cfg, log_dir=log_dir, device=distributed.context().device)
        attach_progress_logger(self, env, asdict(cfg), cfg.max_iterations, on_iteration)
        update_on_all_cores(self.alg)

    def continue_curriculum(self, path: str) -> bool:
        """Fine-tuning: take over the checkpoint's terrain curriculum if it ran the same terrain types, in any
        mix (e.g. continuing a shipped rough teacher with more stairs envs); False (fresh curriculum) otherwise."""
        state = Checkpoint.load(path).curriculum
        if not state or not self.env.curriculum_state():
            return False
        try:
            self.env.load_curriculum_state(state, restart_at=self.current_learning_iteration, by_type=True)
        except ConfigError:
            return False
        return True

    def continue_learning_rate(self, path: str) -> None:
        """Start from the learning rate the checkpoint's adaptive schedule had reached, not the config's
        initial one: a fresh Adam step at 1e-3 on a trained teacher gave a KL of 3-9 (the schedule's target is
        0.01) and undid the flat gait in one iteration (measured). Exported checkpoints carry no optimizer:
        then the learning rate export_policy.py recorded, else FINETUNE_LEARNING_RATE."""
        lr = Checkpoint.load(path).learning_rate or FINETUNE_LEARNING_RATE
        self.alg.learning_rate = min(lr, self.alg.learning_rate)
        for group in self.alg.optimizer.param_groups:
            group["lr"] = self.alg.learning_rate

    def adapt_normalizers(self, samples: int) -> None:
        """Prepare loaded observation normalizers for a new environment (fine-tuning):

        - features that never varied in the old one (std < 1e-3: a flat teacher's terrain normals, thigh
          contacts, friction, external force) get identity statistics; rsl_rl divides by std + 0.01, so a
          friction of 0.6 instead of the constant 0.8 would enter as -20 (measured: the flat teacher then
          stood still on a flat heightfield, progress 0.35 m in 10 s; with this, 2.7 m);
        - the history is cut to `samples`, so the statistics follow the new data within a few iterations
          instead of after as many samples as the old run saw.
        """
        for model in (self.alg.actor, self.alg.critic):
            norm = getattr(model, "obs_normalizer", None)
            if isinstance(norm, EmpiricalNormalization):
                const = norm._std < 1e-3
                norm._mean[const], norm._var[const], norm._std[const] = 0.0, 1.0, 1.0
                norm.count.fill_(min(int(norm.count), samples))


def make_env(cfg: TrainConfig) -> LeggedEnv:
    """The training environment, seeded from the train config; under torchrun this rank's share: envs
    `rank × N .. (rank + 1) × N - 1` of one process's K × N (random streams and terrain types keyed by the global
    env index, mdp/env_random.py), the rank's threads (unless env.num_threads is set)."""
    cfg.env.seed = cfg.seed
    return make_rank_env(cfg.env, cfg.seed)


def make_rank_env(env_cfg: EnvConfig, seed: int, env_class: type[LeggedEnv] = LeggedEnv) -> LeggedEnv:
    """This rank's envs of `env_cfg` (see `make_env`; in a single process the config's own env), of `env_class`
    (a `LeggedEnv` subclass, e.g. the target world's rewards)."""
    ctx = distributed.context()
    rank_cfg = replace(env_cfg, seed=seed, num_threads=env_cfg.num_threads or ctx.threads)
    with global_env_offset(ctx.rank * env_cfg.num_envs):
        return env_class(rank_cfg)


def train(cfg: TrainConfig, run_dir: Path, resume: bool = False,
          on_iteration: Callable[[int, dict], None] | None = None,
          runner_holder: dict | None = None, init_from: str | Path | None = None) -> TeacherRunner:
    """Train a teacher into `run_dir` (checkpoints every `save_interval` iterations, and on Ctrl-C; with a
    terrain curriculum also `curriculum_<type>.png`, the particle history per type).
    `runner_holder["runner"]` is set to the runner before training starts (for callbacks). Under torchrun
    (`distributed.setup` first) every rank calls this with the same arguments."""
    seed_everything(distributed.rank_seed(cfg.seed, distributed.context().rank))
    env = make_env(cfg)
    runner = TeacherRunner(env, cfg, str(run_dir), on_iteration=on_iteration)
    if runner_holder is not None:
        runner_holder["runner"] = runner
    if resume:
        resume_latest(runner, run_dir)
    elif init_from is not None:  # fine-tune: weights only, fresh optimizer and iteration count
        runner.load(str(init_from), load_cfg={"actor": True, "critic": True, "optimizer": False, "iteration": False})
        runner.adapt_normalizers(cfg.num_steps_per_env * env.num_envs * distributed.context().world_size)
        runner.continue_learning_rate(str(init_from))
        kept = runner.continue_curriculum(str(init_from))
        if distributed.context().is_main:
            print(f"initialised from {init_from} (learning rate {runner.alg.learning_rate:.2g}; "
                  f"{'its' if kept else 'a fresh'} terrain curriculum)")
    learn(runner, env, run_dir, cfg.max_iterations)
    if cfg.soup_last and distributed.context().is_main:
        finish_with_soup(run_dir, cfg.soup_last)
    return runner


def finish_with_soup(run_dir: Path, last: int) -> Path:
    """The run's last step: `run_dir/soup.pt`, the uniform average of its last `last` checkpoints (fewer, at least
    two, if a short run saved fewer)."""
    paths = soup_run(run_dir, last, at_least=2)
    print(f"soup of {len(paths)} checkpoints ({paths[0].name}..{paths[-1].name}): {Path(run_dir) / SOUP}", flush=True)
    return Path(run_dir) / SOUP
