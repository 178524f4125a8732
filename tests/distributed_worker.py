"""A training rank for tests/test_distributed.py (run under torchrun): trains a teacher or a student as the
scripts do and writes, after every iteration, digests of its parameters, optimizer state, curriculum and
collected data to <out>/rank<R>.jsonl."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

from legged_lbc.config import load_config
from legged_lbc.learning import distributed


def digest(tensors) -> str:
    h = hashlib.sha256()
    for t in tensors:
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def gradient_fixture():
    """A small student-sized net and a fixed batch of 12 samples (the same in every process)."""
    import torch

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(20, 64), torch.nn.ELU(), torch.nn.Linear(64, 16))
    x, y = torch.randn(12, 20), torch.randn(12, 16)
    return net, x, y


def split_batch_gradient(ctx, out: Path) -> int:
    """This rank's half of the fixed batch, then rsl_rl's reduction as StudentDistillation calls it (buckets
    of 4 KB, so that the gradients are split over several all-reduces)."""
    import types

    import torch
    from legged_lbc.learning.distillation import StudentDistillation

    net, x, y = gradient_fixture()
    part = slice(ctx.rank * 12 // ctx.world_size, (ctx.rank + 1) * 12 // ctx.world_size)
    torch.nn.functional.mse_loss(net(x[part]), y[part]).backward()
    StudentDistillation.reduce_parameters(types.SimpleNamespace(student=net, gpu_world_size=ctx.world_size,
                                                                grad_reduce_bucket_mb=4 / 1024))
    torch.save([p.grad for p in net.parameters()], out / f"grad{ctx.rank}.pt")
    distributed.close()
    return 0


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--kind", choices=["teacher", "student", "gradient"], required=True)
    parser.add_argument("--run-dir", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    ctx = distributed.setup(threads_per_rank=1)
    if args.kind == "gradient":
        return split_batch_gradient(ctx, Path(args.out))
    distributed.STOP.install(ctx)
    log = open(Path(args.out) / f"rank{ctx.rank}.jsonl", "w")
    log.write(json.dumps({"pid": os.getpid(), "rank": ctx.rank, "world_size": ctx.world_size}) + "\n")
    log.flush()
    holder: dict = {}

    def on_iteration(it: int, stats: dict) -> None:
        runner = holder["runner"]
        alg = runner.alg
        models = [alg.actor, alg.critic] if args.kind == "teacher" else [alg.student]
        params = [t for m in models for t in m.state_dict().values()]
        moments = [v for s in alg.optimizer.state.values() for v in s.values() if hasattr(v, "numpy")]
        filters = getattr(runner.env.terrain_stage, "filters", [])
        curriculum = [{k: v for k, v in f.state_dict().items() if k != "rng"} for f in filters]
        log.write(json.dumps({
            "iteration": it, "params": digest(params), "optimizer": digest(moments),
            "data": digest([alg.storage.observations[k] for k in sorted(alg.storage.observations.keys())]),
            "curriculum": hashlib.sha256(json.dumps(curriculum, sort_keys=True).encode()).hexdigest(),
            "generations": [f.generation for f in filters], "lr": float(getattr(alg, "learning_rate", 0.0)),
        }) + "\n")
        log.flush()

    finished = False
    try:
        if args.kind == "teacher":
            from legged_lbc.learning.training import TrainConfig, train

            train(load_config(TrainConfig, None, args.overrides), Path(args.run_dir), on_iteration=on_iteration,
                  runner_holder=holder)
        else:
            from legged_lbc.learning.student_training import load_student_config, train_student

            train_student(load_student_config(None, args.overrides), Path(args.run_dir), on_iteration=on_iteration,
                          runner_holder=holder)
        finished = True
    except KeyboardInterrupt:
        return 130
    finally:
        distributed.close(synchronize=finished)
    return 0


if __name__ == "__main__":
    sys.exit(main())
