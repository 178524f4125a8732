"""`benchmark.py walk`: train a flat-ground teacher with a fixed seed, from scratch or fine-tuned from a checkpoint
(`--init-from`, e.g. a teacher trained with another drive), and report the wall time at which the walking criterion
is first met (evaluation time excluded from the training clock)."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from legged_lbc.config import load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.eval.evaluation import WALK_CRITERION, eval_env_config, evaluate
from legged_lbc.learning.training import TeacherRunner, TrainConfig, train


class _Walked(Exception):
    """Raised from the iteration callback to stop training once the criterion holds."""


def bench_walk(args: argparse.Namespace) -> dict:
    cfg = load_config(TrainConfig, args.config, ["max_iterations=100000"] + list(args.overrides))
    limit_s = args.time_limit_min * 60.0
    start = time.perf_counter()
    eval_s = 0.0
    history: list[dict] = []
    train_stats: list[dict] = []
    holder: dict = {}
    out: dict = {"wall_s_to_walk": None, "criterion": WALK_CRITERION}

    def on_iteration(it: int, stats: dict) -> None:
        nonlocal eval_s
        holder["runner"].logger.bar.total = None   # runs until the criterion or the time limit: no fixed total
        train_stats.append(stats)
        train_clock = time.perf_counter() - start - eval_s
        if (it + 1) % args.eval_every and train_clock < limit_s:
            return
        runner: TeacherRunner = holder["runner"]
        t0 = time.perf_counter()
        actor = runner.get_inference_policy()
        env = LeggedEnv(eval_env_config(cfg.env, 64, 10.0, 0))
        result = evaluate(env, actor, 10.0)
        env.close()
        runner.alg.train_mode()
        eval_s += time.perf_counter() - t0
        history.append({"iteration": it, "train_wall_s": train_clock, **result.as_dict()})
        print(f"\n[walk] it {it} train {train_clock:.0f}s: lin {result.mean_lin_vel_error:.3f} "
              f"yaw {result.mean_yaw_rate_error:.3f} fall {result.fall_rate:.3f}", flush=True)
        if result.walks():
            out["wall_s_to_walk"] = train_clock
            out["iteration"] = it
            if getattr(args, "run_dir", None):
                runner.save(str(run_dir / "model_walk.pt"))  # the policy that met the criterion
                out["checkpoint"] = str(run_dir / "model_walk.pt")
            raise _Walked
        if train_clock >= limit_s:
            raise _Walked

    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(getattr(args, "run_dir", None) or tmp)
        try:
            train(cfg, run_dir, on_iteration=on_iteration, runner_holder=holder,
                  init_from=getattr(args, "init_from", None))
        except _Walked:
            pass
    per_it = train_stats[1:] or train_stats  # the first iteration includes start-up
    out.update({
        "walked": out["wall_s_to_walk"] is not None,
        "time_limit_s": limit_s,
        "iterations": len(train_stats),
        "env_steps_per_s_during_training": float(np.mean([s["env_steps_per_s"] for s in per_it])),
        "collect_s_per_iteration": float(np.mean([s["collect_s"] for s in per_it])),
        "learn_s_per_iteration": float(np.mean([s["learn_s"] for s in per_it])),
        "eval_s_total": eval_s,
        "seed": cfg.seed,
        "init_from": getattr(args, "init_from", None),
        "num_envs": cfg.env.num_envs,
        "evaluations": history,
    })
    return out
