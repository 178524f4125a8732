"""Covariate shift, measured: a student's action error against the teacher's labels on the states it visits
when it drives (its own trajectories) and when the teacher drives (the teacher's trajectories). Behaviour
cloning trains on the second distribution only; a large gap between the two is the compounding error
("latching") that on-policy distillation (DAgger) is meant to remove."""

from __future__ import annotations

import numpy as np
import torch

from legged_lbc.env import LeggedEnv
from legged_lbc.eval.evaluation import TERRAIN_COMMAND, eval_env_config
from legged_lbc.learning.policy import checkpoint_train_config, load_policy


def action_error(student_path: str, teacher_path: str, driver: str, terrain: str, episodes: int, seconds: float,
                 seed: int, nominal: bool = False) -> dict:
    """Mean squared action error (student − teacher label) over the live steps of `episodes` episodes on
    `terrain` while `driver` ('student' or 'teacher') acts; also the driver's fall rate."""
    if driver not in ("student", "teacher"):
        raise ValueError(f"driver must be 'student' or 'teacher', got '{driver}'")
    cfg = checkpoint_train_config(student_path).env
    env = LeggedEnv(eval_env_config(cfg, episodes, seconds, seed, terrain=terrain, nominal=nominal))
    try:
        student, teacher = load_policy(student_path, env), load_policy(teacher_path, env)
        if env.terrain_stage.heightfield:
            env.commands.fixed = np.asarray(TERRAIN_COMMAND)
        env.reset_envs(np.arange(env.num_envs))
        obs = env.refresh_observations()
        alive = np.ones(env.num_envs, dtype=bool)
        err_sum, count = 0.0, 0
        for _ in range(int(round(seconds / env.dt))):
            with torch.inference_mode():
                a_s, a_t = student(obs), teacher(obs)
            sq = ((a_s - a_t) ** 2).mean(dim=1).numpy()
            err_sum += float(sq[alive].sum())
            count += int(alive.sum())
            obs, _, dones, extras = env.step(a_s if driver == "student" else a_t)
            alive &= ~(dones.numpy() & ~extras["time_outs"].numpy())
        return {"driver": driver, "terrain": terrain, "action_mse": err_sum / max(count, 1),
                "fall_rate": float(np.mean(~alive)), "episodes": episodes, "seconds": seconds, "nominal": nominal}
    finally:
        env.close()
