"""What the teacher's and the student's runners share: a progress-bar logger over rsl_rl's, the update on all
cores, seeding, and the training loop with resume, atomic checkpoints and a save on Ctrl-C."""

from __future__ import annotations

import contextlib
import io
import random
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from rsl_rl.utils.logger import Logger
from tqdm import tqdm

from dataclasses import asdict

from legged_lbc.learning.checkpoint import (Checkpoint, CheckpointError, latest_checkpoint, make_infos,
                                           remove_partial_writes, save_checkpoint)
from legged_lbc.sim.batched import default_num_threads


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class ProgressLogger(Logger):
    """rsl_rl's Logger writing TensorBoard as usual, but showing a progress bar instead of the text dump."""

    def __init__(self, *args, total: int, on_iteration: Callable[[int, dict], None] | None,
                 postfix: Callable[[dict], dict] | None = None, **kwargs) -> None:
        """`on_iteration(iteration, stats)` is called after each iteration's logging; `postfix(stats)` picks
        the bar's fields (default: steps/s, reward, fall rate, velocity error)."""
        super().__init__(*args, **kwargs)
        self.bar = tqdm(total=total, desc="train", unit="it", dynamic_ncols=True)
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
        steps = self.cfg["num_steps_per_env"] * self.num_envs
        self.last = {"iteration": it, "steps_per_s": steps / (collect_time + learn_time),
                     "losses": dict(kwargs.get("loss_dict", {})),
                     "env_steps_per_s": steps / collect_time, "collect_s": collect_time, "learn_s": learn_time,
                     "mean_reward": float(np.mean(self.rewbuffer)) if self.rewbuffer else float("nan"),
                     **{k: float(np.mean(v)) for k, v in extras.items()}}
        self.bar.n = it + 1
        self.bar.set_postfix(**self.postfix(self.last))
        self.bar.refresh()
        if self.on_iteration is not None:
            self.on_iteration(it, self.last)


def attach_progress_logger(runner, env, cfg_dict: dict, total: int,
                           on_iteration: Callable[[int, dict], None] | None,
                           postfix: Callable[[dict], dict] | None = None) -> None:
    """Replace an rsl_rl runner's logger with a `ProgressLogger`; each iteration also lets the env's terrain
    curriculum update when due."""

    def per_iteration(it: int, stats: dict) -> None:
        env.end_iteration(it)
        if on_iteration is not None:
            on_iteration(it, stats)

    runner.logger = ProgressLogger(log_dir=runner.logger.log_dir, cfg=runner.cfg, env_cfg=cfg_dict,
                                   num_envs=env.num_envs, is_distributed=False, gpu_world_size=1, gpu_global_rank=0,
                                   device="cpu", total=total, on_iteration=per_iteration, postfix=postfix)


def update_on_all_cores(alg) -> None:
    """The env keeps torch on one thread while it steps (its physics threads need the cores); the algorithm's
    update, which runs while the physics is idle, gets all of them."""
    update, cores = alg.update, default_num_threads()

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

    def obs_dims(self) -> dict[str, int]:
        return {k: int(v.shape[-1]) for k, v in self.env.get_observations().items()}

    def checkpoint_infos(self) -> dict:
        """Extra infos of this runner's checkpoints (schema keys)."""
        return {}

    def save(self, path: str, infos: dict | None = None) -> None:
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = make_infos(self.MODEL_KIND, self.obs_dims(), self.env.num_actions, asdict(self.train_cfg),
                                    self.env.curriculum_state(), **self.checkpoint_infos(), **(infos or {}))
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
        return ckpt.infos


def resume_latest(runner, run_dir: Path) -> None:
    """Load the run's latest checkpoint (dropping the temporaries of a killed write first)."""
    for stale in remove_partial_writes(run_dir):
        print(f"removed {stale.name}: a checkpoint write interrupted by a kill")
    ckpt = latest_checkpoint(run_dir)
    runner.load(str(ckpt))
    print(f"resumed from {ckpt} at iteration {runner.current_learning_iteration}")


def learn(runner, env, run_dir: Path, max_iterations: int) -> None:
    """Run the remaining iterations; Ctrl-C (or SIGTERM turned into it) saves a checkpoint first. The env is
    closed and the curriculum plots are written at the end."""
    remaining = max_iterations - runner.current_learning_iteration
    runner.logger.bar.n = runner.current_learning_iteration
    try:
        if remaining > 0:
            runner.learn(remaining)
    except KeyboardInterrupt:
        path = run_dir / f"model_{runner.current_learning_iteration}.pt"
        runner.save(str(path))
        print(f"\ninterrupted: saved {path}")
        raise
    finally:
        runner.logger.bar.close()
        env.save_curriculum_plots(run_dir)   # curriculum_<type>.png (terrain curriculum only)
        env.close()
