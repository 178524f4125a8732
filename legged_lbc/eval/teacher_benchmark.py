"""`benchmark.py teacher`: a benchmark of the result, not of the step. Train the rough teacher (by default
`configs/teacher_rough.yaml` fine-tuned from the flat teacher) under a wall-time limit, evaluate the acceptance
rows every K iterations and at the last one (the time limit or `--max-env-steps`; evaluation excluded from the
training clock), and once all hold confirm them with more episodes on another seed; report the training wall
time and env steps at which they held, and plot each row's success against training wall time. A run that ends
without acceptance takes one last step: the config's soup (the rough config's greedy soup of its own checkpoints,
legged_lbc/eval/run_soup.py; `--soup N`: the uniform average of its last N instead), checked and confirmed the same
way (`teacher-soup` does that step for a finished run folder).

Env steps are num_steps_per_env × num_envs per iteration, summed over the run's iterations and recorded per
iteration (a branch resumed with another batch size counts each part at its own); mirrored samples (`ppo.symmetry`)
never count."""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from legged_lbc.config import ConfigError, load_config
from legged_lbc.env_config import EnvConfig
from legged_lbc.eval.acceptance import WALKS, AcceptanceRow, evaluate_rows, select_rows
from legged_lbc.eval.run_soup import greedy_run_soup
from legged_lbc.eval.teacher_compare import save_plot
from legged_lbc.files import write_atomic
from legged_lbc.learning import distributed
from legged_lbc.learning.checkpoint import Checkpoint, CheckpointError, latest_checkpoint, run_checkpoints
from legged_lbc.learning.soup import SOUP, GreedySoupConfig, soup_run
from legged_lbc.learning.training import TeacherRunner, TrainConfig, train
from legged_lbc.provenance import cpu_name, git_commit

class _Stop(Exception):
    """Raised from the iteration callback: the rows held (confirmed) or the time limit was reached."""


BENCH_STATE = "benchmark_state.json"
"""In the run folder: the benchmark's clock per iteration and its checks so far (what `--resume` continues)."""


def _write_state(run_dir: Path | None, state: dict) -> None:
    if run_dir is not None:
        write_atomic(run_dir / BENCH_STATE, lambda f: f.write(json.dumps(state).encode()))


def load_state(run_dir: str | Path) -> dict:
    """The state `--resume` continues (ConfigError naming what is missing). A state written before env steps were
    recorded per iteration gets them at the batch of the run's last checkpoint (the batch that state was written
    with), so a resume with another batch counts each part at its own."""
    path = Path(run_dir) / BENCH_STATE
    if not path.is_file():
        raise ConfigError(f"--resume: '{run_dir}' holds no {BENCH_STATE}; resume a run folder that "
                          f"`benchmark.py teacher --run-dir` wrote")
    state = json.loads(path.read_text())
    if "env_steps" not in state:
        batch = 0
        if state["clock"]:
            cfg = Checkpoint.load(latest_checkpoint(run_dir)).config
            batch = int(cfg["num_steps_per_env"]) * int(cfg["env"]["num_envs"])
        state["env_steps"] = {k: (int(k) + 1 - state["first_it"]) * batch for k in state["clock"]}
    return state


def soup_step(run_dir: str | Path, env_cfg: EnvConfig, rows: tuple[AcceptanceRow, ...], last: int, upto: int | None,
              episodes: int, confirm_episodes: int, seconds: float, eval_seed: int, confirm_seed: int,
              greedy: GreedySoupConfig | None = None) -> dict:
    """The benchmark's last step: average the run's last `last` checkpoints up to iteration `upto` into
    `run_dir/soup.pt` (Wortsman et al. 2022; docs/design.md §7) — or, with `greedy`, make the run's greedy soup
    there (legged_lbc/eval/run_soup.py) — check the rows on the evaluation seed and, if they all hold, confirm them
    on the confirmation seed. ConfigError if the run has fewer checkpoints. The soup's making (the greedy's scoring
    included) is the recipe's and stays on the training clock; `eval_s` is the checks'."""
    greedy_report = None
    try:   # on the training clock: it is part of the recipe
        if greedy is not None:
            greedy_report = greedy_run_soup(run_dir, env_cfg, greedy, rows, upto=upto)
            paths = [Path(p) for p in greedy_report["ingredients"]]
        else:
            paths = soup_run(run_dir, last, upto)
    except CheckpointError as exc:
        raise ConfigError(str(exc)) from None
    soup_path = Path(run_dir) / SOUP
    t0 = time.perf_counter()
    out = {"ingredients": [p.name for p in paths], "checkpoint": str(soup_path), "confirmation": None,
           "greedy": greedy_report, "results": evaluate_rows(str(soup_path), env_cfg, rows, episodes, seconds, eval_seed)}
    out["all_hold"] = all(r["holds"] for r in out["results"])
    if out["all_hold"]:
        results = evaluate_rows(str(soup_path), env_cfg, rows, confirm_episodes, seconds, confirm_seed)
        out["confirmation"] = {"all_hold": all(r["holds"] for r in results), "results": results}
    out["held"] = bool(out["confirmation"] and out["confirmation"]["all_hold"])
    out["eval_s"] = time.perf_counter() - t0
    summary = ", ".join(f"{r['row']} {r['protocol'][:3]} {r['success_rate']:.2f}" for r in out["results"])
    print(f"[teacher] soup of {paths[0].name}..{paths[-1].name} ({len(paths)}): {summary}; "
          f"{'held' if out['held'] else 'did not hold'}", flush=True)
    return out


def bench_teacher(args: argparse.Namespace) -> dict:
    """Train, check, confirm; the result as a JSON-able dict (see the module docstring). With `args.resume` the
    run in `args.run_dir` continues from its last checkpoint: its training clock resumes at the time that
    checkpoint had cost, and the time spent after it before the interruption is reported as `lost_train_s`."""
    cfg = load_config(TrainConfig, args.config, ["max_iterations=1000000"] + list(args.overrides))
    soup_n = cfg.soup_last if getattr(args, "soup", None) is None else args.soup
    greedy = cfg.soup_greedy if cfg.soup_greedy.enabled and getattr(args, "soup", None) is None else None
    cfg.soup_last = 0   # the benchmark takes the soup step itself, with its checks
    rows = select_rows(args.rows)
    commit = git_commit()   # the code this process runs (HEAD may move while it trains)
    limit_s = args.time_limit_h * 3600.0
    steps_per_it = cfg.num_steps_per_env * cfg.env.num_envs
    max_env_steps = getattr(args, "max_env_steps", None)
    max_steps = max_env_steps or float("inf")
    holder: dict = {}
    run_path = Path(args.run_dir) if args.run_dir else None
    resume = getattr(args, "resume", False)
    state = load_state(run_path) if resume else {"first_it": None, "clock": {}, "env_steps": {}, "evaluations": [],
                                                  "confirmations": [], "lost_train_s": 0.0, "segments": 0}
    clock = {"start": time.perf_counter(), "eval_s": 0.0, "base_s": 0.0, "base_steps": 0, "segment_start": None}
    train_stats: list[dict] = []
    evaluations: list[dict] = []
    confirmations: list[dict] = []
    out: dict = {"held": False, "wall_s_to_accept": None, "env_steps_to_accept": None, "iteration_to_accept": None}

    def checks(runner: TeacherRunner, episodes: int, seed: int) -> tuple[list[dict], float]:
        t0 = time.perf_counter()
        results = evaluate_rows(runner.get_inference_policy(), cfg.env, rows, episodes, args.seconds, seed)
        runner.alg.train_mode()
        dt = time.perf_counter() - t0
        clock["eval_s"] += dt
        return results, dt

    def start_segment(it: int) -> None:
        """The first iteration of this process: a fresh run, or a resume at iteration `it`."""
        clock["segment_start"] = it
        if state["first_it"] is None:
            state["first_it"] = it
        done = [int(k) for k in state["clock"] if int(k) < it]
        clock["base_s"] = state["clock"][str(max(done))] if done else 0.0
        clock["base_steps"] = state["env_steps"][str(max(done))] if done else 0
        last = max((float(v) for v in state["clock"].values()), default=0.0)
        state["lost_train_s"] += max(0.0, last - clock["base_s"])
        state["clock"] = {k: v for k, v in state["clock"].items() if int(k) < it}
        state["env_steps"] = {k: v for k, v in state["env_steps"].items() if int(k) < it}
        evaluations.extend(e for e in state["evaluations"] if e["iteration"] < it)
        confirmations.extend(c for c in state["confirmations"] if c["iteration"] < it)
        state["segments"] += 1

    def save_state() -> None:
        state.update(evaluations=evaluations, confirmations=confirmations)
        _write_state(run_path, state)

    def on_iteration(it: int, stats: dict) -> None:
        runner: TeacherRunner = holder["runner"]
        runner.logger.bar.total = None   # runs to acceptance or the time limit: no fixed total
        if clock["segment_start"] is None:
            start_segment(it)
        train_stats.append(stats)
        train_s = clock["base_s"] + time.perf_counter() - clock["start"] - clock["eval_s"]
        state["clock"][str(it)] = train_s
        steps = clock["base_steps"] + (it + 1 - clock["segment_start"]) * steps_per_it
        state["env_steps"][str(it)] = steps
        done_its = it + 1 - state["first_it"]
        at_limit = train_s >= limit_s or steps >= max_steps
        if done_its % args.eval_every and not at_limit:
            if done_its % 5 == 0:
                save_state()
            return
        entry = {"iteration": it, "train_wall_s": train_s, "env_steps": steps,
                 "wall_s": time.perf_counter() - clock["start"]}
        entry["results"], entry["eval_s"] = checks(runner, args.episodes, args.eval_seed)
        entry["all_hold"] = all(r["holds"] for r in entry["results"])
        evaluations.append(entry)
        save_state()
        summary = ", ".join(f"{r['row']} {r['protocol'][:3]} {r['success_rate']:.2f}" for r in entry["results"])
        print(f"\n[teacher] it {it} train {train_s:.0f}s: {summary}", flush=True)
        if entry["all_hold"]:
            results, dt = checks(runner, args.confirm_episodes, args.confirm_seed)
            held = all(r["holds"] for r in results)
            confirmations.append({"iteration": it, "train_wall_s": train_s, "eval_s": dt, "all_hold": held,
                                  "results": results})
            save_state()
            print(f"[teacher] confirmation at {args.confirm_episodes} episodes, seed {args.confirm_seed}: "
                  f"{'held' if held else 'failed'}", flush=True)
            if held:
                out.update(held=True, accepted_by="checkpoint", wall_s_to_accept=train_s,
                           env_steps_to_accept=entry["env_steps"], iteration_to_accept=it)
                if args.run_dir:
                    runner.save(str(Path(args.run_dir) / "model_accepted.pt"))
                    out["checkpoint"] = str(Path(args.run_dir) / "model_accepted.pt")
                raise _Stop
        if at_limit:
            raise _Stop

    distributed.STOP.install(distributed.context())   # SIGTERM as Ctrl-C: learn() saves a checkpoint first
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(args.run_dir or tmp)
        try:
            train(cfg, run_dir, resume=resume, on_iteration=on_iteration, runner_holder=holder,
                  init_from=None if resume else args.init_from)
        except _Stop:
            pass
        except KeyboardInterrupt:   # report the checks so far (no soup step); --resume continues the run
            out["interrupted"] = True
            save_state()
        last_it = max((int(k) for k in state["clock"]), default=-1)
        if greedy and not run_checkpoints(run_dir, last_it):
            print(f"[teacher] no checkpoint up to iteration {last_it} to make the greedy soup of; none made", flush=True)
            greedy = None
        if (soup_n or greedy) and not out["held"] and not out.get("interrupted"):
            out["soup"] = soup_step(run_dir, cfg.env, rows, soup_n, last_it, args.episodes, args.confirm_episodes,
                                    args.seconds, args.eval_seed, args.confirm_seed, greedy)
            clock["eval_s"] += out["soup"]["eval_s"]
            if not args.run_dir:
                out["soup"]["checkpoint"] = None   # it was in the temporary run folder
            if out["soup"]["held"]:
                train_s = clock["base_s"] + time.perf_counter() - clock["start"] - clock["eval_s"]
                out.update(held=True, accepted_by="soup", wall_s_to_accept=train_s,
                           env_steps_to_accept=state["env_steps"][str(last_it)], iteration_to_accept=last_it,
                           checkpoint=out["soup"]["checkpoint"] if args.run_dir else None)
    wall_s = time.perf_counter() - clock["start"]
    per_it = train_stats[1:] or train_stats   # the first iteration includes start-up
    train_s = clock["base_s"] + wall_s - clock["eval_s"]
    iterations = len(state["clock"])
    env_steps = state["env_steps"][str(max(int(k) for k in state["clock"]))] if state["clock"] else 0
    out.update({
        "time_limit_s": limit_s, "max_env_steps": max_env_steps, "iterations": iterations,
        "env_steps": env_steps,
        "train_wall_s": train_s, "lost_train_s": state["lost_train_s"], "segments": state["segments"],
        "eval_s_total": sum(e["eval_s"] for e in evaluations + confirmations + [out.get("soup") or {"eval_s": 0.0}]),
        "wall_s": wall_s,
        "env_steps_per_s": env_steps / max(train_s, 1e-9),
        "env_steps_per_s_during_collection": float(np.mean([s["env_steps_per_s"] for s in per_it])) if per_it else None,
        "cpu": cpu_name(), "commit": commit, "config": str(args.config), "overrides": list(args.overrides),
        "init_from": str(args.init_from) if args.init_from else None, "seed": cfg.seed,
        "num_envs": cfg.env.num_envs, "num_steps_per_env": cfg.num_steps_per_env, "symmetry": cfg.ppo.symmetry,
        "episodes": args.episodes, "confirm_episodes": args.confirm_episodes, "seconds": args.seconds,
        "eval_seed": args.eval_seed, "confirm_seed": args.confirm_seed, "eval_every": args.eval_every,
        "rows": [asdict(r) for r in rows], "evaluations": evaluations, "confirmations": confirmations,
    })
    if args.plot:
        out["plot"] = str(plot_success(out, args.plot))
    held = (f"held at {out['wall_s_to_accept']:.0f} s of training, {out['env_steps_to_accept']} env steps"
            if out["held"] else f"did not hold within {limit_s:.0f} s")
    print(f"[teacher] acceptance rows {held} ({out['env_steps_per_s']:.0f} env steps/s, {out['cpu']})", flush=True)
    return out


def plot_success(report: dict, path: str | Path) -> Path:
    """Success of each (row, protocol) against training wall time [h]; thresholds dashed, confirmations marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    evals = report["evaluations"]
    hours = [e["train_wall_s"] / 3600.0 for e in evals]
    keys = [(r["row"], r["protocol"]) for r in evals[0]["results"]] if evals else []
    for k, (row, protocol) in enumerate(keys):
        color = f"C{k % 10}"
        ys = [e["results"][k]["success_rate"] for e in evals]
        ax.plot(hours, ys, "o-", color=color, ms=3, label=f"{row} ({protocol})")
        threshold = evals[0]["results"][k]["threshold"]
        if threshold != WALKS:
            ax.axhline(float(threshold), color=color, ls=":", lw=0.8)
    for c in report["confirmations"]:
        ax.axvline(c["train_wall_s"] / 3600.0, color="green" if c["all_hold"] else "grey", ls="--", lw=1)
    ax.set_xlabel("training wall time [h] (evaluation excluded)")
    ax.set_ylabel(f"success ({report['episodes']} episodes, seed {report['eval_seed']})")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"teacher benchmark: {report['num_envs']} envs, symmetry {report['symmetry']}, {report['cpu']}",
                 fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    return save_plot(fig, path)
