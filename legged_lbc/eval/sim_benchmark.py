"""`benchmark.py sim`: environment policy steps/s against the physics limit, in one process or several.

The physics limit is one bare `mujoco.rollout` call replaying the controls the env applied (torques recorded
every physics step) from the same initial states on the same threads: MuJoCo alone, without the Python around
it, the per-step thread hand-offs or the actuator callback. Env and limit rounds alternate, so machine noise
hits both alike; the median round is reported.

With `processes` K > 1 the envs are split over K processes of one physics thread each (as K ranks of
data-parallel training would run them, envs keyed by their global index: `mdp/env_random.py`), which run their
rounds in lockstep (a barrier before each timed phase): env steps/s are the total over the slowest process's
time, the limit the same for the K concurrent replays — the machine's physics limit on K cores."""

from __future__ import annotations

import multiprocessing as mp
import time
from dataclasses import asdict

import numpy as np
import torch

from legged_lbc.config import load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.learning.training import TrainConfig
from legged_lbc.mdp.env_random import global_env_offset


def _policy_fn(env: LeggedEnv, policy_path: str | None):
    if policy_path is None:
        return lambda obs: torch.zeros(env.num_envs, env.num_actions)  # FTG stepping in place
    from legged_lbc.learning.policy import load_policy

    return load_policy(policy_path, env)


def _config(opts: dict, num_envs: int, threads: int) -> TrainConfig:
    overrides = [f"env.num_envs={num_envs}", f"env.num_threads={threads}"] + list(opts["overrides"])
    if opts["terrain"] != "flat":
        overrides.append(f"env.terrain={opts['terrain']}")
    return load_config(TrainConfig, opts["config"], overrides)


def _timed_rounds(env: LeggedEnv, opts: dict, sync=lambda: None) -> list[tuple[float, float, float, float]]:
    """Per round: the env's time for `steps` policy steps (inference excluded), the bare replay's time, the
    share of envs whose replay ended where the env did (envs reset during the round differ), and the part of
    the env's time spent inside its rollout calls (physics, step callback, thread hand-offs; the rest is the
    Python around them)."""
    act = _policy_fn(env, opts["policy"])
    obs = env.get_observations()
    for _ in range(opts["warmup"]):
        obs, *_ = env.step(act(obs))
    sim, rounds = env.sim, []
    for _ in range(opts["rounds"]):
        initial, initial_ws = sim.state.copy(), sim.warmstart.copy()
        sim.record, sim.record_s, rollout_start = [], 0.0, sim.rollout_s
        env_time = 0.0
        sync()
        with torch.inference_mode():
            for _ in range(opts["steps"]):
                a = act(obs)
                t0 = time.perf_counter()
                obs, *_ = env.step(a)
                env_time += time.perf_counter() - t0
        env_time -= sim.record_s   # the recording exists for the replay only
        rollout_time = sim.rollout_s - rollout_start
        controls = np.stack(sim.record)  # (steps × substeps, N, nu + 6 nbody)
        sim.record = None
        sync()
        t0 = time.perf_counter()
        final = sim.replay(initial, initial_ws, controls)
        limit_time = time.perf_counter() - t0
        gap = np.abs(final[:, 1:1 + sim.model.nq] - sim.qpos).max(axis=1)
        rounds.append((env_time, limit_time, float(np.mean(gap < 1e-6)), rollout_time))
    return rounds


def _worker(rank: int, opts: dict, num_envs: int, barrier, queue) -> None:
    try:
        with global_env_offset(rank * num_envs):
            env = LeggedEnv(_config(opts, num_envs, 1).env)
        queue.put((rank, _timed_rounds(env, opts, sync=lambda: barrier.wait(timeout=600))))
        env.close()
    except Exception as exc:   # reported by the parent as one line
        barrier.abort()
        queue.put((rank, f"{type(exc).__name__}: {exc}"))


def _alternating(opts: dict) -> tuple[list, list, list[TrainConfig], int]:
    """One process, the base config and the variant (`opts['variant']` overrides on top) built side by side,
    their rounds alternating: per-round timings of each."""
    cfgs = [_config(o, opts["num_envs"], opts["threads"])
            for o in (opts, {**opts, "overrides": [*opts["overrides"], *opts["variant"]]})]
    envs = [LeggedEnv(c.env) for c in cfgs]
    rounds: list[list] = [[], []]
    for r in range(opts["rounds"]):
        for k, env in enumerate(envs):
            rounds[k] += _timed_rounds(env, {**opts, "rounds": 1, "warmup": opts["warmup"] if r == 0 else 0})
    threads = envs[0].sim.num_threads
    for env in envs:
        env.close()
    return rounds[0], rounds[1], cfgs, threads


def _summary(per_round: list, opts: dict, k: int, cfg: TrainConfig, threads: int) -> dict:
    n_steps = opts["num_envs"] // k * k * opts["steps"]
    ratios = [lim / e for e, lim, _, _ in per_round]
    i = int(np.argsort(ratios)[len(ratios) // 2])  # the median round
    env_time, limit_time, identical, rollout_time = per_round[i]
    return {
        "env_steps_per_s": n_steps / env_time,
        "physics_limit_steps_per_s": n_steps / limit_time,
        "ratio": ratios[i],
        "num_envs": opts["num_envs"] // k * k,
        "processes": k,
        "threads": threads,
        "substeps": cfg.env.decimation,
        "policy_steps": opts["steps"],
        "terrain": opts["terrain"],
        "sim": asdict(cfg.env.sim),
        "ratio_per_round": ratios,
        # where the env's time goes (median round, per policy step): the physics limit, what the rollout calls
        # add to it (step callback such as the actuator net, per-call hand-offs), and the Python around them
        "ms_per_step": {"physics_limit": 1e3 * limit_time / opts["steps"],
                        "rollout_calls_over_limit": 1e3 * (rollout_time - limit_time) / opts["steps"],
                        "python": 1e3 * (env_time - rollout_time) / opts["steps"]},
        "replay_match_share": identical,
        "note": "median of alternating rounds; replay_match_share: envs whose bare replay ended within 1e-6 "
                "of the env run (envs reset during the round differ)",
    }


def bench_sim(opts: dict) -> dict:
    """`opts`: num_envs, threads, terrain, steps, rounds, warmup, policy, config, overrides, processes, and
    optionally variant (overrides of a second env timed in alternating rounds beside the first: its speed-ups)."""
    k = int(opts.get("processes", 1))
    if opts.get("variant"):
        base, variant, (cfg, variant_cfg), threads = _alternating(opts)
        out = _summary(base, opts, 1, cfg, threads)
        out["variant"] = {"overrides": list(opts["variant"]), **_summary(variant, opts, 1, variant_cfg, threads)}
        out["variant_speedup"] = {
            "env_steps_per_s": out["variant"]["env_steps_per_s"] / out["env_steps_per_s"],
            "physics_limit_steps_per_s": out["variant"]["physics_limit_steps_per_s"] / out["physics_limit_steps_per_s"]}
        return out
    if k == 1:
        cfg = _config(opts, opts["num_envs"], opts["threads"])
        env = LeggedEnv(cfg.env)
        per_round, threads = _timed_rounds(env, opts), env.sim.num_threads
        env.close()
    else:
        ctx = mp.get_context("spawn")
        barrier, queue = ctx.Barrier(k), ctx.Queue()
        workers = [ctx.Process(target=_worker, args=(r, opts, opts["num_envs"] // k, barrier, queue)) for r in range(k)]
        for w in workers:
            w.start()
        results = dict(queue.get() for _ in workers)
        for w in workers:
            w.join()
        failed = [f"process {r}: {v}" for r, v in sorted(results.items()) if isinstance(v, str)]
        if failed:
            raise RuntimeError("; ".join(failed))
        # lockstep rounds: each phase lasts as long as its slowest process
        per_round = [(max(results[r][i][0] for r in range(k)), max(results[r][i][1] for r in range(k)),
                      float(np.mean([results[r][i][2] for r in range(k)])),
                      float(np.mean([results[r][i][3] for r in range(k)]))) for i in range(opts["rounds"])]
        cfg, threads = _config(opts, opts["num_envs"], 1), 1
    return _summary(per_round, opts, k, cfg, threads)
