#!/usr/bin/env python
"""Benchmarks, measured side by side in one run.

  sim        environment policy steps/s vs the physics limit (one bare mujoco.rollout call replaying the same
             controls from the same initial states on the same threads) and their ratio; --processes K splits
             the envs over K lockstep processes of one physics thread each (the layout of K ranks);
             --variant KEY=VALUE times a second env with that override in alternating rounds (its speed-up).
  walk       train a flat-ground teacher from scratch and report the wall time to the walking criterion.
  rollout    env steps/s of each --policy driving its own training env (the rough curriculum for the rough teacher
             and the student), policy inference included, rounds alternating between the policies;
             --train-iterations N also times N training iterations of each (PPO / distillation).
  distributed  teacher training as 1 process x 2 threads vs 2 ranks x 1 thread (torchrun, gloo) on the same total
             env count, alternating: env steps/s, s/iteration, gradient all-reduce and all collectives per iteration.
  teacher    fine-tune the rough teacher under a wall-time limit, evaluating the acceptance rows every K iterations
             (evaluation excluded from the clock; confirmed at 64 episodes on another seed once all hold): the wall
             time and env steps at which they held, steps/s, the CPU, a success-vs-wall-time plot; a run that did
             not hold ends with the config's soup (the rough config's greedy soup; --soup N: its last N averaged).
  teacher-soup  the teacher benchmark's last step for a run folder: the uniform average of its last N checkpoints
             (up to an iteration), or with --greedy the greedy soup of its checkpoints scored on the acceptance rows
             (legged_lbc/eval/run_soup.py), checked on the rows and confirmed like a checkpoint of the run.
  teacher-compare  teacher benchmark runs side by side at equal wall time and equal env steps (a markdown table
             of every acceptance row, ✓ where it holds, and one plot panel per row); a run's --lineage (training
             before it, e.g. the flat teacher's fine-tune onto the actuator net) counts toward its clock and steps.
  finetune-curve  a target-world fine-tune (train_student_rl.py with target.enabled) against robot time: the student
             it started from and the run's checkpoints on flat ground with random commands in the run's own world
             (another MJCF through the deploy runner, or our model with the run's drive), several seeds; a table,
             a JSON report and a plot of success and lin / yaw error vs robot time.
  symmetry   how far a teacher is from a mirror-symmetric policy on a short rollout of its own training env:
             |pi(mirror o) - mirror pi(o)| / |pi(o)| per mirror (legged_lbc/learning/symmetry.py).
  inference  per-step latency of an exported ONNX policy on one thread: the network alone (onnxruntime), the
             deploy runner's whole step (observation + history + network + FTG + IK) and PyTorch's forward
             pass of the same checkpoint; median and 99th percentile.

Examples:
  python scripts/benchmark.py sim --num-envs 256 --json bench.json
  python scripts/benchmark.py sim --num-envs 256 --processes 2 --terrain rough --config configs/teacher_rough.yaml
  python scripts/benchmark.py sim --terrain rough --config configs/teacher_rough.yaml --variant env.sim.body_condim=1
  python scripts/benchmark.py walk --time-limit-min 20 --json walk.json
  python scripts/benchmark.py teacher --init-from export/anymal_c/teacher_flat.pt --time-limit-h 6 \\
      --run-dir runs/bench_teacher --soup 8 --json teacher.json --plot teacher.png
  python scripts/benchmark.py teacher-soup --run-dir runs/bench_teacher --last 8 --upto 3075 --json soup.json
  python scripts/benchmark.py teacher-soup --run-dir runs/bench_teacher --greedy --window 1000 --every 100
  python scripts/benchmark.py teacher-compare --run base=runs/bt_base.json --run c1=runs/bt_c1 \\
      --lineage c1=943,6.1e6 --at-h 1,2 --at-steps 15e6,25e6 --plot compare.png
  python scripts/benchmark.py finetune-curve --run-dir runs/student_rl_menagerie --every 2 --plot curve.png
  python scripts/benchmark.py symmetry --policy export/anymal_c/teacher_flat.pt --json symmetry.json
  python scripts/benchmark.py distributed --num-envs 256 --iterations 8 --rounds 2 --json dist.json
  python scripts/benchmark.py inference --policy export/anymal_c/teacher_rough.onnx --json inference.json
  python scripts/benchmark.py rollout --policy export/anymal_c/teacher_rough.pt --policy export/anymal_c/student.pt \\
      --train-iterations 5 --json rollout.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from legged_lbc import REPO_ROOT  # first: it sets up threading before torch loads (see legged_lbc/__init__.py)

import numpy as np  # noqa: E402
import torch  # noqa: E402
from legged_lbc.env import LeggedEnv
from legged_lbc.provenance import cpu_name
from legged_lbc.eval.teacher_compare import PLOT_X


def bench_symmetry(args: argparse.Namespace) -> dict:
    """Relative asymmetry of a teacher, averaged over the steps of a rollout with its own (deterministic) actions."""
    from legged_lbc.learning.policy import checkpoint_train_config, load_policy
    from legged_lbc.learning.symmetry import SymmetryAugmentation, policy_asymmetry

    cfg = checkpoint_train_config(args.policy, [f"env.num_envs={args.num_envs}", f"env.seed={args.seed}"]
                                  + args.overrides).env
    env = LeggedEnv(cfg)
    policy = load_policy(args.policy, env)
    mirror = SymmetryAugmentation(args.mode).bind(env)
    obs, samples = env.get_observations(), []
    with torch.inference_mode():
        for t in range(args.warmup + args.steps):
            if t >= args.warmup and (t - args.warmup) % args.every == 0:
                samples.append(policy_asymmetry(policy, obs, mirror))
            obs, *_ = env.step(policy(obs))
    env.close()
    out = {k: float(np.mean([s[k] for s in samples])) for k in samples[0]}
    out.update({"policy": str(args.policy), "mode": args.mode, "terrain": cfg.terrain, "num_envs": cfg.num_envs,
                "steps": args.steps, "samples": len(samples), "cpu": cpu_name(),
                "note": "|pi(M o) - M pi(o)| / |pi(o)| over envs, averaged over the sampled steps (0: symmetric); "
                        "_frequency / _residual: the FTG action's 4 frequency offsets and 12 foot residuals"})
    return out


def _labelled(values: list[str], flag: str, parser: argparse.ArgumentParser) -> dict[str, str]:
    out = {}
    for v in values:
        label, sep, rest = v.partition("=")
        if not sep or not label or not rest:
            parser.error(f"{flag} '{v}': expected LABEL=VALUE")
        if label in out:
            parser.error(f"{flag} '{v}': label '{label}' is given twice; give each run its own label")
        out[label] = rest
    return out


def _floats(text: str, flag: str, parser: argparse.ArgumentParser) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        parser.error(f"{flag} '{text}': expected comma-separated numbers")


def teacher_compare(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from legged_lbc.eval.teacher_compare import compare_table, load_run, plot_compare

    paths = _labelled(args.run, "--run", parser)
    lineage = _labelled(args.lineage, "--lineage", parser)
    unknown = sorted(set(lineage) - set(paths))
    if unknown:
        parser.error(f"--lineage for unknown run label(s) {unknown}; runs: {sorted(paths)}")
    runs = []
    for label, path in paths.items():
        cost = _floats(lineage.get(label, "0,0"), "--lineage", parser)
        if len(cost) != 2 or min(cost) < 0:
            parser.error(f"--lineage {label}: expected SECONDS,ENV_STEPS (both >= 0)")
        runs.append(load_run(label, path, *cost))   # a ConfigError: main's one error line
    table = compare_table(runs, _floats(args.at_h, "--at-h", parser), _floats(args.at_steps, "--at-steps", parser))
    print(table)
    if args.out:
        Path(args.out).write_text(table + "\n")
    if args.plot:
        print(f"plot: {plot_compare(runs, args.plot, args.plot_x)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("sim", help="environment throughput vs the physics limit")
    p.add_argument("--num-envs", type=int, default=256)
    p.add_argument("--threads", type=int, default=0, help="physics threads (0 = one per core)")
    p.add_argument("--processes", type=int, default=1, help="split the envs over this many processes of one "
                   "physics thread each, in lockstep (as data-parallel ranks run them)")
    p.add_argument("--terrain", default="flat", help="flat (plane), rough (a mix: hills, steps, stairs from their "
                   "curricula), or any env.terrain string, e.g. stairs:step_height=0.12")
    p.add_argument("--steps", type=int, default=100, help="policy steps timed per round")
    p.add_argument("--rounds", type=int, default=5, help="alternating env / physics-limit rounds (median reported)")
    p.add_argument("--warmup", type=int, default=50, help="policy steps before timing (robots settle)")
    p.add_argument("--policy", help="policy checkpoint to drive the robots (default: zero actions, FTG trot)")
    p.add_argument("--config", default=str(REPO_ROOT / "configs" / "teacher_flat.yaml"))
    p.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE",
                   help="also time a second env with this override on top (repeatable; e.g. env.sim.body_condim=1), "
                        "in rounds alternating with the first: its speed-up side by side")
    p.add_argument("--json", help="also write the result here")
    p.add_argument("overrides", nargs="*", help="config overrides key.sub=value")
    w = sub.add_parser("walk", help="wall time to the walking criterion, training from scratch (or --init-from)")
    w.add_argument("--time-limit-min", type=float, default=20.0)
    w.add_argument("--config", default=str(REPO_ROOT / "configs" / "teacher_flat.yaml"))
    w.add_argument("--eval-every", type=int, default=10, help="iterations between walking checks")
    w.add_argument("--init-from", metavar="CKPT", help="fine-tune this teacher checkpoint (default: from scratch)")
    w.add_argument("--run-dir", help="keep the run's checkpoints and TensorBoard logs here (default: a temp dir)")
    w.add_argument("--json", help="also write the result here")
    w.add_argument("overrides", nargs="*", help="config overrides key.sub=value")
    t = sub.add_parser("teacher", help="rough teacher: wall time and env steps to the acceptance rows")
    t.add_argument("--time-limit-h", type=float, required=True, help="training wall-time budget [h] (> 0)")
    t.add_argument("--init-from", default=str(REPO_ROOT / "export" / "anymal_c" / "teacher_flat.pt"),
                   help="checkpoint to fine-tune from (default: the shipped flat teacher); 'none': from scratch")
    t.add_argument("--config", default=str(REPO_ROOT / "configs" / "teacher_rough.yaml"))
    t.add_argument("--max-env-steps", type=float, help="also stop once the run's own env steps reach this (> 0; "
                   "e.g. 18.9e6 for a 25 M budget from a start that cost 6.1 M), after a check there")
    t.add_argument("--eval-every", type=int, default=50, help="iterations between acceptance checks")
    t.add_argument("--rows", action="append", help="only this acceptance row (repeatable; default: all)")
    t.add_argument("--episodes", type=int, default=32, help="episodes per check")
    t.add_argument("--confirm-episodes", type=int, default=64, help="episodes per check of the confirmation")
    t.add_argument("--seconds", type=float, default=10.0, help="episode length of the checks [s]")
    t.add_argument("--eval-seed", type=int, default=123)
    t.add_argument("--confirm-seed", type=int, default=11)
    t.add_argument("--run-dir", help="keep the run's checkpoints and TensorBoard logs here (default: a temp dir)")
    t.add_argument("--resume", action="store_true", help="continue the interrupted run in --run-dir from its last "
                   "checkpoint (same options); its clock resumes at that checkpoint's training time")
    t.add_argument("--soup", type=int, metavar="N", help="if the rows did not hold: average the last N "
                   "checkpoints and check that (0: no soup; default: the config's soup_greedy, else its soup_last)")
    t.add_argument("--plot", help="write the success-vs-wall-time plot here (PNG)")
    t.add_argument("--json", help="also write the result here")
    t.add_argument("overrides", nargs="*", help="config overrides key.sub=value (e.g. ppo.symmetry=lr)")
    s = sub.add_parser("teacher-soup", help="the teacher benchmark's soup step for a run folder")
    s.add_argument("--run-dir", required=True, help="a `benchmark.py teacher --run-dir` folder")
    s.add_argument("--last", type=int, default=8, help="average this many of its last checkpoints (>= 2)")
    s.add_argument("--upto", type=int, help="leave out checkpoints after this iteration (e.g. an env-step budget)")
    s.add_argument("--greedy", action="store_true", help="the greedy soup of the run's checkpoints every --every "
                   "iterations over its last --window, scored on the rows (the config's soup_greedy) instead")
    s.add_argument("--window", type=int, default=1000, help="--greedy: candidates from the last this many iterations")
    s.add_argument("--every", type=int, default=100, help="--greedy: a candidate every this many iterations")
    s.add_argument("--score-seed", type=int, default=7, help="--greedy: the seed of the scoring episodes")
    for flag, default in (("--episodes", 32), ("--confirm-episodes", 64), ("--eval-seed", 123), ("--confirm-seed", 11)):
        s.add_argument(flag, type=int, default=default)
    s.add_argument("--seconds", type=float, default=10.0, help="episode length of the checks [s]")
    s.add_argument("--rows", action="append", help="only this acceptance row (repeatable; default: all)")
    s.add_argument("--json", help="also write the result here")
    c = sub.add_parser("teacher-compare", help="teacher benchmark runs side by side at equal wall time / env steps")
    c.add_argument("--run", action="append", required=True, metavar="LABEL=PATH",
                   help="a report of `benchmark.py teacher --json`, or the --run-dir of a run in progress (repeatable)")
    c.add_argument("--lineage", action="append", default=[], metavar="LABEL=SECONDS,ENV_STEPS",
                   help="training before that run that counts toward its cost (e.g. the flat fine-tune on the net)")
    c.add_argument("--at-h", default="0.5,1,1.5,2", help="wall times [h] to compare at, comma-separated")
    c.add_argument("--at-steps", default="", help="env step counts to compare at, comma-separated (e.g. 15e6,25e6)")
    c.add_argument("--plot", help="write the success-vs-wall-time panels here (PNG)")
    c.add_argument("--plot-x", choices=tuple(PLOT_X), default="hours",
                   help="the plot's x axis: wall time (runs of one session of a machine) or env steps (any runs)")
    c.add_argument("--out", help="also write the markdown table here")
    f = sub.add_parser("finetune-curve", help="a target-world fine-tune's tracking vs robot time")
    f.add_argument("--run-dir", required=True, help="the folder of a train_student_rl.py run with target.enabled")
    f.add_argument("--every", type=int, default=1, help="evaluate every N-th checkpoint (the last always)")
    f.add_argument("--seeds", default="123,1,2", help="evaluation seeds, comma-separated")
    f.add_argument("--episodes", type=int, default=16, help="episodes per seed")
    f.add_argument("--seconds", type=float, default=10.0, help="episode length [s]")
    f.add_argument("--plot", help="write the curve here (PNG)")
    f.add_argument("--out", help="also write the markdown table here")
    f.add_argument("--json", help="also write the result here")
    y = sub.add_parser("symmetry", help="how far a teacher is from a mirror-symmetric policy")
    y.add_argument("--policy", required=True, help="a teacher checkpoint (.pt)")
    y.add_argument("--mode", default="lr_fb", help="lr or lr_fb (the front-back copy is refused on stairs)")
    y.add_argument("--num-envs", type=int, default=32)
    y.add_argument("--steps", type=int, default=100, help="policy steps of the rollout that are sampled")
    y.add_argument("--every", type=int, default=5, help="sample every N-th step")
    y.add_argument("--warmup", type=int, default=50, help="policy steps before sampling (robots settle)")
    y.add_argument("--seed", type=int, default=123)
    y.add_argument("--json", help="also write the result here")
    y.add_argument("overrides", nargs="*", help="env overrides key.sub=value")
    i = sub.add_parser("inference", help="per-step latency of an ONNX policy, its runner and PyTorch (1 thread)")
    i.add_argument("--policy", required=True, help="an ONNX file from scripts/export_onnx.py")
    i.add_argument("--checkpoint", help="its PyTorch checkpoint (default: the metadata's file next to the ONNX file)")
    i.add_argument("--batch", type=int, default=1, help="robots per step")
    i.add_argument("--steps", type=int, default=3000, help="timed steps of each of the three")
    i.add_argument("--rounds", type=int, default=6, help="alternating rounds the steps are split into")
    i.add_argument("--warmup", type=int, default=100, help="runner steps before timing")
    i.add_argument("--json", help="also write the result here")
    r = sub.add_parser("rollout", help="rollout steps/s of policies with their inference included (alternating)")
    r.add_argument("--policy", action="append", required=True, help="teacher or student checkpoint (repeatable)")
    r.add_argument("--num-envs", type=int, default=256)
    r.add_argument("--threads", type=int, default=0, help="physics threads (0 = one per core)")
    r.add_argument("--steps", type=int, default=100, help="policy steps timed per round")
    r.add_argument("--rounds", type=int, default=5, help="alternating rounds (median reported)")
    r.add_argument("--warmup", type=int, default=50, help="policy steps before timing")
    r.add_argument("--train-iterations", type=int, default=0, metavar="N",
                   help="also time N training iterations of each (PPO for a teacher, distillation for a student)")
    r.add_argument("--json", help="also write the result here")
    d = sub.add_parser("distributed", help="1 process x T threads vs T ranks x 1 thread (teacher training, torchrun)")
    d.add_argument("--num-envs", type=int, default=256, help="total envs (each rank gets num-envs / threads)")
    d.add_argument("--threads", type=int, default=2, help="T: the cores compared (default 2)")
    d.add_argument("--iterations", type=int, default=8, help="training iterations per run (the first is not timed)")
    d.add_argument("--rounds", type=int, default=2, help="alternating rounds of both layouts")
    d.add_argument("--timeout", type=float, default=600, help="seconds per run before it counts as hung")
    d.add_argument("--config", default=str(REPO_ROOT / "configs" / "teacher_flat.yaml"))
    d.add_argument("--json", help="also write the result here")
    d.add_argument("overrides", nargs="*", help="config overrides key.sub=value")
    args = parser.parse_args(argv)
    from legged_lbc.config import ConfigError
    from legged_lbc.learning.checkpoint import CheckpointError

    try:   # bad input found past argparse (a config key, a checkpoint): one line, never a traceback
        if args.cmd == "teacher":
            from legged_lbc.eval.teacher_benchmark import bench_teacher, select_rows

            if not args.time_limit_h > 0:
                t.error(f"--time-limit-h must be > 0 hours, got {args.time_limit_h}")
            if args.max_env_steps is not None and not args.max_env_steps > 0:
                t.error(f"--max-env-steps must be > 0, got {args.max_env_steps:g}")
            if min(args.eval_every, args.episodes, args.confirm_episodes) < 1 or not args.seconds > 0:
                t.error("--eval-every, --episodes and --confirm-episodes must be >= 1 and --seconds > 0")
            if args.soup is not None and (args.soup < 0 or args.soup == 1):
                t.error(f"--soup must be 0 (off) or >= 2 checkpoints, got {args.soup}")
            args.init_from = None if args.init_from == "none" else args.init_from
            if args.resume:
                from legged_lbc.eval.teacher_benchmark import load_state

                if not args.run_dir:
                    t.error("--resume needs the --run-dir of the run to continue")
                load_state(args.run_dir)
            elif args.init_from and not Path(args.init_from).is_file():
                t.error(f"--init-from '{args.init_from}' does not exist")
            select_rows(args.rows)
            out = bench_teacher(args)
        elif args.cmd == "teacher-soup":
            from legged_lbc.eval.teacher_benchmark import select_rows, soup_step
            from legged_lbc.learning.checkpoint import run_checkpoints
            from legged_lbc.learning.policy import checkpoint_train_config
            from legged_lbc.learning.soup import GreedySoupConfig

            if args.last < 2:
                s.error(f"--last must be >= 2, got {args.last}")
            greedy = None
            if args.greedy:
                greedy = GreedySoupConfig(enabled=True, window=args.window, every=args.every, episodes=args.episodes,
                                          seconds=args.seconds, seed=args.score_seed)
                greedy.validate()
            rows = select_rows(args.rows)
            found = run_checkpoints(args.run_dir, args.upto)
            if not found:
                raise ConfigError(f"'{args.run_dir}' holds no model_<iteration>.pt"
                                  f"{f' up to iteration {args.upto}' if args.upto is not None else ''}")
            out = soup_step(args.run_dir, checkpoint_train_config(found[-1]).env, rows, args.last, args.upto,
                            args.episodes, args.confirm_episodes, args.seconds, args.eval_seed, args.confirm_seed, greedy)
            out.update(run_dir=str(args.run_dir), upto=args.upto, cpu=cpu_name())
        elif args.cmd == "teacher-compare":
            return teacher_compare(args, c)
        elif args.cmd == "symmetry":
            out = bench_symmetry(args)
        elif args.cmd == "finetune-curve":
            from legged_lbc.eval.finetune_curve import finetune_curve, markdown, plot

            seeds = [int(x) for x in _floats(args.seeds, "--seeds", f)]
            out = finetune_curve(args.run_dir, args.every, tuple(seeds), args.episodes, args.seconds)
            table = markdown(out)
            print(table)
            if args.out:
                Path(args.out).write_text(table + "\n")
            if args.plot:
                out["plot"] = str(plot(out, args.plot))
        elif args.cmd == "distributed":
            from legged_lbc.learning.dist_benchmark import bench_distributed

            if args.num_envs % args.threads:
                parser.error(f"--num-envs {args.num_envs} is not a multiple of --threads {args.threads}")
            from legged_lbc.config import load_config
            from legged_lbc.learning.training import TrainConfig

            load_config(TrainConfig, args.config, args.overrides)   # refused here, not inside every rank
            out = bench_distributed(args)
        elif args.cmd == "sim":
            from legged_lbc.eval.sim_benchmark import bench_sim

            if not 1 <= args.processes <= args.num_envs:
                p.error(f"--processes must be in 1..--num-envs ({args.num_envs}), got {args.processes}")
            if args.variant and args.processes > 1:
                p.error("--variant times both envs in one process; leave out --processes")
            out = bench_sim(vars(args))
        elif args.cmd == "rollout":
            from legged_lbc.eval.rollout_benchmark import rollout_steps_per_s, seconds_per_iteration

            out = rollout_steps_per_s(args.policy, args.num_envs, args.steps, args.rounds, args.warmup, args.threads)
            if args.train_iterations:
                out.update(seconds_per_iteration(args.policy, args.train_iterations, args.num_envs))
        elif args.cmd == "inference":
            from legged_lbc.eval.inference_benchmark import bench_inference

            out = bench_inference(args.policy, args.checkpoint, args.batch, args.steps, args.rounds, args.warmup)
        else:
            from legged_lbc.eval.walk_benchmark import bench_walk

            if args.init_from and not Path(args.init_from).is_file():
                w.error(f"--init-from '{args.init_from}' does not exist")

            out = bench_walk(args)
        print(json.dumps(out, indent=2))
        if args.json:
            Path(args.json).write_text(json.dumps(out, indent=2))
        return 0
    except (ConfigError, CheckpointError) as exc:
        sub.choices[args.cmd].error(str(exc))


if __name__ == "__main__":
    sys.exit(main())
