"""Rollout throughput of policies with their inference included (`scripts/benchmark.py rollout`): each policy
drives its own env (its checkpoint's training env, e.g. the rough curriculum, at `num_envs`), and timed rounds
alternate between the policies so machine noise hits them alike. Optionally also the seconds per training
iteration (PPO for a teacher, distillation for a student) of each, alternating too."""

from __future__ import annotations

import time

import numpy as np
import torch

from legged_lbc.env import LeggedEnv
from legged_lbc.learning.checkpoint import STUDENT, Checkpoint
from legged_lbc.learning.policy import checkpoint_train_config, load_policy


def _env_for(path: str, num_envs: int, threads: int) -> LeggedEnv:
    cfg = checkpoint_train_config(path, [f"env.num_envs={num_envs}", f"env.num_threads={threads}"])
    return LeggedEnv(cfg.env)


def rollout_steps_per_s(paths: list[str], num_envs: int = 256, steps: int = 100, rounds: int = 5,
                        warmup: int = 50, threads: int = 0) -> dict:
    """Median env steps/s (policy inference included) per policy over alternating rounds."""
    envs = {p: _env_for(p, num_envs, threads) for p in paths}
    policies = {p: load_policy(p, envs[p]) for p in paths}
    obs = {p: envs[p].get_observations() for p in paths}
    per_round: dict[str, list[float]] = {p: [] for p in paths}
    with torch.inference_mode():
        for p in paths:
            for _ in range(warmup):
                obs[p], *_ = envs[p].step(policies[p](obs[p]))
        for _ in range(rounds):
            for p in paths:
                t0 = time.perf_counter()
                for _ in range(steps):
                    obs[p], *_ = envs[p].step(policies[p](obs[p]))
                per_round[p].append(num_envs * steps / (time.perf_counter() - t0))
    for env in envs.values():
        env.close()
    med = {p: float(np.median(v)) for p, v in per_round.items()}
    out = {"rollout_steps_per_s": med, "per_round": per_round, "num_envs": num_envs, "steps": steps,
           "rounds": rounds}
    if len(paths) > 1:
        out["ratio_to_first"] = {p: med[p] / med[paths[0]] for p in paths[1:]}
    return out


def seconds_per_iteration(paths: list[str], iterations: int = 5, num_envs: int = 256) -> dict:
    """Median wall seconds of one training iteration (rollout + update) for each checkpoint's own training:
    PPO fine-tuning for a teacher, distillation for a student (from its teacher), alternating."""
    from legged_lbc.learning.student_training import StudentRunner, teacher_path
    from legged_lbc.learning.training import TeacherRunner

    runners = {}
    for p in paths:
        cfg = checkpoint_train_config(p, [f"env.num_envs={num_envs}"])
        env = LeggedEnv(cfg.env)
        ckpt = Checkpoint.load(p)
        if ckpt.kind == STUDENT:      # its teacher from the config (shipped students carry no teacher copy)
            runner = StudentRunner(env, cfg, None)
            runner.load_teacher(str(teacher_path(cfg)))
            runner.alg.student.load_state_dict(ckpt.weights)
        else:
            runner = TeacherRunner(env, cfg, None)
            runner.load(p, load_cfg={"actor": True, "critic": True, "optimizer": False, "iteration": False})
        runners[p] = runner
    times: dict[str, list[float]] = {p: [] for p in paths}
    for _ in range(iterations):
        for p, runner in runners.items():
            t0 = time.perf_counter()
            runner.learn(1)
            times[p].append(time.perf_counter() - t0)
    for runner in runners.values():
        runner.logger.bar.close()
        runner.env.close()
    return {"seconds_per_iteration": {p: float(np.median(v[1:] or v)) for p, v in times.items()},
            "iterations_timed": iterations}
