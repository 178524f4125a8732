"""What the teacher's and the student's runners share: a progress-bar logger over rsl_rl's, the update on all
of a rank's cores, seeding, rsl_rl's multi-process set-up on CPU or GPU (`learning/distributed.py`), and the
training loop with resume, atomic checkpoints and a save on Ctrl-C / SIGTERM / time limit (rank 0 saves)."""

from __future__ import annotations

import contextlib
import io
import random
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
import torch
from rsl_rl.utils.logger import Logger
from tqdm import tqdm

from dataclasses import asdict

from legged_lbc.config import ConfigError
from legged_lbc.learning import distributed
from legged_lbc.learning.checkpoint import (Checkpoint, CheckpointError, latest_checkpoint, make_infos,
                                           remove_partial_writes, save_checkpoint)

if TYPE_CHECKING:
    from rsl_rl.algorithms import PPO
    from rsl_rl.runners import OnPolicyRunner

    from legged_lbc.env import LeggedEnv
    from legged_lbc.env_config import EnvConfig


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class ProgressLogger(Logger):
    """rsl_rl's Logger writing TensorBoard as usual, but showing a progress bar instead of the text dump."""

    def __init__(self, *args, total: int, on_iteration: Callable[[int, dict], None] | None,
                 postfix: Callable[[dict], dict] | None = None, **kwargs) -> None:
        """`on_iteration(iteration, stats)` is called after each iteration's logging (on every rank);
        `postfix(stats)` picks the bar's fields (default: steps/s, reward, fall rate, velocity error). Under
        torchrun only rank 0 writes TensorBoard and shows the bar; steps/s count the envs of all ranks."""
        super().__init__(*args, **kwargs)
        self.bar = tqdm(total=total, desc="train", unit="it", dynamic_ncols=True, disable=self.disable_logs)
        self.timer: distributed.CollectiveTimer | None = None
        self.on_iteration = on_iteration
        self.postfix = postfix or (lambda s: {
            "sps": f"{s['steps_per_s']:.0f}", "rew": f"{s['mean_reward']:.2f}",
            "fall": f"{s.get('/episode/fall_rate', float('nan')):.2f}",
            "vel_err": f"{s.get('/tracking/lin_vel_error', float('nan')):.2f}"})
        self.last: dict = {}
        self.git_status_repos = []

    def log(self, it: int, start_it: int, total_it: int, collect_time: float, learn_time: float, **kwargs) -> None:
        extras = {}
        for ep in self.ep_extras:
            for k, v in ep.items():
                extras.setdefault(k, []).append(float(v))
        with contextlib.redirect_stdout(io.StringIO()):
            super().log(it, start_it, total_it, collect_time, learn_time, **kwargs)
        steps = self.cfg["num_steps_per_env"] * self.num_envs * self.gpu_world_size
        self.last = {"iteration": it, "steps_per_s": steps / (collect_time + learn_time),
                     "losses": dict(kwargs.get("loss_dict", {})),
                     "env_steps_per_s": steps / collect_time, "collect_s": collect_time, "learn_s": learn_time,
                     "allreduce_s": self.timer.take() if self.timer is not None else 0.0,
                     "mean_reward": float(np.mean(self.rewbuffer)) if self.rewbuffer else float("nan"),
                     **{k: float(np.mean(v)) for k, v in extras.items()}}
        self.bar.n = it + 1
        self.bar.set_postfix(refresh=False, **self.postfix(self.last))   # one write per iteration: refresh() below
        self.bar.refresh()
        if self.on_iteration is not None:
            self.on_iteration(it, self.last)


def attach_progress_logger(runner: OnPolicyRunner, env: LeggedEnv, cfg_dict: dict, total: int,
                           on_iteration: Callable[[int, dict], None] | None,
                           postfix: Callable[[dict], dict] | None = None) -> None:
    """Replace an rsl_rl runner's logger with a `ProgressLogger`. Each iteration also lets the env's terrain
    curriculum update when due (one curriculum for all ranks), then checks for an agreed stop
    (`distributed.STOP`; raises `distributed.TrainingStopped`)."""
    ctx = distributed.context()

    def per_iteration(it: int, stats: dict) -> None:
        distributed.end_iteration(env, it, ctx)
        env.actuator.at_iteration(it + 1)
        if on_iteration is not None:
            on_iteration(it, stats)
        stop = distributed.STOP.agreed(ctx)
        if stop is not None:
            raise stop

    runner.logger = ProgressLogger(log_dir=runner.logger.log_dir, cfg=runner.cfg, env_cfg=cfg_dict,
                                   num_envs=env.num_envs, is_distributed=runner.is_distributed,
                                   gpu_world_size=runner.gpu_world_size, gpu_global_rank=runner.gpu_global_rank,
                                   device=runner.device, total=total, on_iteration=per_iteration, postfix=postfix)
    if runner.is_distributed:
        runner.logger.timer = distributed.CollectiveTimer(runner.alg)


def update_on_all_cores(alg: PPO) -> None:
    """The env keeps torch on one thread while it steps (its physics threads need the cores); the algorithm's
    update, which runs while the physics is idle, gets all of the rank's cores (`DistContext.threads`)."""
    update, cores = alg.update, distributed.context().threads

    def update_with_all_cores() -> dict:
        torch.set_num_threads(cores)
        try:
            return update()
        finally:
            torch.set_num_threads(1)

    alg.update = update_with_all_cores


class CheckpointedRunner:
    """Mixin for rsl_rl's runners: atomic checkpoints that carry the training config and the schema's infos
    (`learning/checkpoint.py`), and loading that checks the model kind and the observation sizes first."""

    MODEL_KIND: str
    train_cfg: object

    def _configure_multi_gpu(self) -> None:
        """rsl_rl's multi-process set-up on the process group of `distributed.setup`: gloo with a CPU learner,
        NCCL with the learner on cuda:{local_rank} (rsl_rl's own refuses any device but CUDA)."""
        ctx = distributed.context()
        self.gpu_world_size, self.is_distributed = ctx.world_size, ctx.enabled
        self.gpu_local_rank, self.gpu_global_rank = ctx.local_rank, ctx.rank
        self.cfg["multi_gpu"] = ctx.multi_gpu_cfg()
        if ctx.enabled and self.device != ctx.device:
            raise ValueError(f"learner device '{self.device}' does not match this rank's '{ctx.device}'")

    def obs_dims(self) -> dict[str, int]:
        return {k: int(v.shape[-1]) for k, v in self.env.get_observations().items()}

    def checkpoint_infos(self) -> dict:
        """Extra infos of this runner's checkpoints (schema keys)."""
        return {}

    _wall_before = 0.0      # train_wall_s of the checkpoint this run resumed from
    _lineage_base = 0.0     # lineage_wall_s of what the run started from
    _wall_start: float | None = None

    def start_wall_clock(self) -> None:
        """Training starts now (`learn`): checkpoints count train_wall_s from here on."""
        self._wall_start = time.monotonic()

    def inherit_lineage(self, ckpt: Checkpoint) -> None:
        """The run starts from `ckpt` (init weights, a student's teacher): its lineage adds to this run's."""
        self._lineage_base = ckpt.lineage_wall_s or 0.0

    def wall_infos(self) -> dict:
        """train_wall_s and lineage_wall_s up to now."""
        run = self._wall_before + (0.0 if self._wall_start is None else time.monotonic() - self._wall_start)
        return {"train_wall_s": run, "lineage_wall_s": self._lineage_base + run}

    def save(self, path: str, infos: dict | None = None) -> None:
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = make_infos(self.MODEL_KIND, self.obs_dims(), self.env.num_actions, asdict(self.train_cfg),
                                    self.env.curriculum_state(), **self.checkpoint_infos(), **self.wall_infos(),
                                    **(infos or {}))
        save_checkpoint(saved, path)

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True,
             map_location: str | None = None) -> dict:
        """Load a checkpoint of this runner's kind; a resume (the iteration is loaded) continues the iteration
        count and the terrain curriculum."""
        ckpt = Checkpoint.load(path).require_kind(self.MODEL_KIND)
        ckpt.check_obs_dims(self.obs_dims())
        try:
            resumed = self.alg.load(ckpt.data, load_cfg, strict)
        except RuntimeError as exc:
            raise CheckpointError(f"checkpoint '{path}' does not match the model of this config: {exc}") from exc
        if resumed:
            self.current_learning_iteration = ckpt.iteration + 1
            if ckpt.curriculum:
                self.env.load_curriculum_state(ckpt.curriculum)
            self._wall_before = ckpt.train_wall_s or 0.0
            self._lineage_base = (ckpt.lineage_wall_s or 0.0) - self._wall_before
        else:
            self.inherit_lineage(ckpt)
        return ckpt.infos


def run_training(ctx: distributed.DistContext, run_dir: Path, cfg: object, resume: bool, time_limit_min: float | None,
                 train_fn: Callable[[], object]) -> int:
    """The end of a training script, on every rank: rank 0 makes the run folder (and its config.yaml on a fresh
    run) and names it; the stop request (SIGTERM, Ctrl-C, time limit) is installed; `train_fn()` runs. Returns
    the exit code: 0, 130 after an interruption (rank 0; the other ranks ended cleanly), 2 after a config or
    checkpoint error (printed as one line)."""
    import sys

    import yaml

    if ctx.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            (run_dir / "config.yaml").write_text(yaml.safe_dump(asdict(cfg), sort_keys=False))
        print(f"run dir: {run_dir}" + (f" ({ctx.world_size} processes, {ctx.backend})" if ctx.enabled else ""))
    distributed.STOP.install(ctx, None if time_limit_min is None else 60.0 * time_limit_min)
    finished = False
    try:
        train_fn()
        finished = True
    except KeyboardInterrupt:   # torchrun's exit code: rank 0 reports the interruption
        return 130 if ctx.is_main else 0
    except (ConfigError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        distributed.close(synchronize=finished)
    return 0


def check_resume(run_dir: Path, env_cfg: EnvConfig) -> None:
    """Before any env is built: the run folder has a checkpoint to resume from and its terrain curriculum fits
    `env_cfg` (`CheckpointError` / `ConfigError` with one line otherwise)."""
    from legged_lbc.mdp.terrain_stage import check_curriculum_state
    from legged_lbc.terrain import load_curriculum_config

    ckpt = Checkpoint.load(latest_checkpoint(run_dir))
    if ckpt.curriculum:
        overrides = [f"{k}={v}" for k, v in env_cfg.curriculum.items()]
        check_curriculum_state(env_cfg.terrain, load_curriculum_config(overrides=overrides), ckpt.curriculum)


def resume_latest(runner: OnPolicyRunner, run_dir: Path) -> None:
    """Load the run's latest checkpoint (dropping the temporaries of a killed write first); under torchrun
    rank 0 picks it and every rank loads it (the run folder must be on a filesystem all nodes share)."""
    ctx = distributed.context()
    if ctx.is_main:
        for stale in remove_partial_writes(run_dir):
            print(f"removed {stale.name}: a checkpoint write interrupted by a kill")
    ckpt = distributed.broadcast_object(str(latest_checkpoint(run_dir)) if ctx.is_main else None, ctx)
    runner.load(ckpt)
    if ctx.is_main:
        print(f"resumed from {ckpt} at iteration {runner.current_learning_iteration}")


def learn(runner: OnPolicyRunner, env: LeggedEnv, run_dir: Path, max_iterations: int) -> None:
    """Run the remaining iterations. Ctrl-C or SIGTERM (in a single process at once, under torchrun at the end
    of the iteration all ranks agree on) saves a checkpoint first and raises KeyboardInterrupt; the time limit
    saves one and returns. Only rank 0 saves. The env and the TensorBoard writer are closed and the curriculum plots
    written at the end (an open writer's thread flushes later, re-creating its event file in a run folder that is
    being removed)."""
    ctx = distributed.context()
    main = ctx.is_main
    distributed.broadcast_curriculum(env, runner.train_cfg.seed, ctx)
    remaining = max_iterations - runner.current_learning_iteration
    env.actuator.at_iteration(runner.current_learning_iteration)   # the drive curriculum's share (if any)
    runner.logger.bar.n = runner.current_learning_iteration
    runner.start_wall_clock()
    try:
        if remaining > 0:
            runner.learn(remaining)
    except (KeyboardInterrupt, distributed.TrainingStopped) as exc:
        path = run_dir / f"model_{runner.current_learning_iteration}.pt"
        if main:
            runner.save(str(path))
            reason = exc.reason if isinstance(exc, distributed.TrainingStopped) else "interrupted"
            print(f"\n{reason}: saved {path}", flush=True)
        if isinstance(exc, distributed.TrainingStopped):
            distributed.barrier(ctx)   # no rank leaves before rank 0 has saved (torchrun would kill it)
        if not isinstance(exc, distributed.TrainingStopped) or exc.interrupted:
            raise KeyboardInterrupt from None
    finally:
        runner.logger.bar.close()
        if getattr(runner.logger, "writer", None) is not None:
            runner.logger.writer.close()
        if main:
            env.save_curriculum_plots(run_dir)   # curriculum_<type>.png (terrain curriculum only)
        env.close()
