"""`scripts/benchmark.py distributed`: teacher training as 1 process × T threads vs T ranks × 1 thread under
torchrun (gloo) on the same total env count, in alternating rounds: env steps/s, seconds per iteration, the
gradient all-reduce and all collectives (waits for the other rank included) per iteration.

The worker (`python -m legged_lbc.learning.dist_benchmark --worker ...`) trains a few iterations and writes
rank 0's per-iteration figures as JSON lines."""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from legged_lbc import REPO_ROOT


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_layout(nproc: int, threads: int, total_envs: int, args: argparse.Namespace, folder: Path) -> list[dict]:
    out = folder / f"stats_{nproc}x{threads}_{time.monotonic_ns()}.jsonl"
    worker = ["-m", "legged_lbc.learning.dist_benchmark", "--worker", "--out", str(out), "--config", args.config,
              "--threads", str(threads), "--run-dir", str(folder / f"run_{nproc}_{time.monotonic_ns()}"),
              f"env.num_envs={total_envs // nproc}", f"max_iterations={args.iterations}", "save_interval=100000",
              *args.overrides]
    if nproc == 1:
        cmd = [sys.executable, *worker]
    else:
        cmd = [str(Path(sys.executable).parent / "torchrun"), "--nnodes", "1", "--nproc-per-node", str(nproc),
               "--master-addr", "127.0.0.1", "--master-port", str(_free_port()), *worker]
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": str(threads)}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO_ROOT, timeout=args.timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"{nproc} x {threads} failed: {proc.stderr[-2000:]}")
    return [json.loads(line) for line in out.read_text().splitlines()]


def bench_distributed(args: argparse.Namespace) -> dict:
    """Alternate the two layouts for `args.rounds` rounds; medians over the iterations after the first of each run."""
    from legged_lbc.provenance import cpu_name

    threads = args.threads
    layouts = {f"1x{threads}": (1, threads), f"{threads}x1": (threads, 1)}
    samples: dict[str, list[dict]] = {k: [] for k in layouts}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.rounds):
            for name, (nproc, t) in layouts.items():
                samples[name] += _run_layout(nproc, t, args.num_envs, args, Path(tmp))[1:]
    out: dict = {"cpu": cpu_name(), "total_envs": args.num_envs, "iterations_per_run": args.iterations,
                 "rounds": args.rounds, "load_average_1min": os.getloadavg()[0]}
    for name, rows in samples.items():
        med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
        out[name] = {"env_steps_per_s": med["env_steps_per_s"], "s_per_iteration": med["collect_s"] + med["learn_s"],
                     "collect_s": med["collect_s"], "learn_s": med["learn_s"],
                     "grad_allreduce_s_per_iteration": med["allreduce_s"],
                     "all_collectives_s_per_iteration": med["collectives_s"], "iterations_timed": len(rows)}
    a, b = out[f"1x{threads}"], out[f"{threads}x1"]
    out["ratio_env_steps_per_s"] = b["env_steps_per_s"] / a["env_steps_per_s"]
    out["ratio_s_per_iteration"] = b["s_per_iteration"] / a["s_per_iteration"]
    out["note"] = (f"{threads}x1: {threads} ranks x 1 thread x {args.num_envs // threads} envs (torchrun, gloo); "
                   f"1x{threads}: 1 process x {threads} threads x {args.num_envs} envs; ratios {threads}x1 / 1x{threads}; "
                   "all_collectives includes the waits for the slower rank (the normalizers all-reduce every env step)")
    return out


def _worker(argv: list[str]) -> int:
    import torch.distributed as dist

    from legged_lbc.config import load_config
    from legged_lbc.learning import distributed
    from legged_lbc.learning.training import TrainConfig, train

    p = argparse.ArgumentParser()
    p.add_argument("--worker", action="store_true")
    p.add_argument("--out", required=True)
    p.add_argument("--config", required=True)
    p.add_argument("--threads", type=int, required=True)
    p.add_argument("--run-dir", required=True)
    p.add_argument("overrides", nargs="*")
    args = p.parse_args(argv)
    ctx = distributed.setup(args.threads)
    spent = {"s": 0.0}
    if ctx.enabled:   # time every collective rsl_rl and the curriculum make (module attributes, looked up per call)
        for name in ("all_reduce", "broadcast", "broadcast_object_list", "gather_object"):
            original = getattr(dist, name)

            def timed(*a, _f=original, **k):
                t0 = time.perf_counter()
                try:
                    return _f(*a, **k)
                finally:
                    spent["s"] += time.perf_counter() - t0
            setattr(dist, name, timed)
    rows = []

    def on_iteration(it: int, stats: dict) -> None:
        rows.append({k: stats[k] for k in ("env_steps_per_s", "collect_s", "learn_s", "allreduce_s")}
                    | {"collectives_s": spent["s"]})
        spent["s"] = 0.0

    train(load_config(TrainConfig, args.config, args.overrides), Path(args.run_dir), on_iteration=on_iteration)
    if ctx.is_main:
        Path(args.out).write_text("".join(json.dumps(r) + "\n" for r in rows))
    distributed.close()
    return 0


if __name__ == "__main__":
    sys.exit(_worker(sys.argv[1:]))
