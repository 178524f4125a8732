#!/usr/bin/env python
"""Distill a privileged teacher into the blind student: a TCN over 2 s of proprioception, trained on-policy
(DAgger: the student drives, the teacher labels every visited state) with action + latent loss, or by
behaviour cloning (--algo bc: the teacher drives) as the baseline.

The env is the teacher's training env (terrain curriculum, domain randomization, actuator net), read from
the teacher checkpoint; the config's `env:` keys and key=value overrides change it.

Examples:
  python scripts/train_student.py --teacher export/anymal_c/teacher_rough.pt --config configs/student_rough.yaml
  python scripts/train_student.py --config configs/student_rough.yaml --algo bc max_iterations=500
  python scripts/train_student.py --config configs/student_rough.yaml model.history=0      # TCN-1
  python scripts/train_student.py --resume runs/student_rough_20261217-070000
  torchrun --standalone --nproc-per-node 2 scripts/train_student.py --config configs/student_rough.yaml env.num_envs=128
TensorBoard: tensorboard --logdir runs (Loss/action, Loss/latent, Loss/rollout_action_error, /curriculum/...).
Ctrl-C or SIGTERM saves a checkpoint first; --resume continues from the run's last checkpoint. Under torchrun
env.num_envs is per process and a stop is agreed by all ranks before rank 0 saves (README "Distributed training").
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError, load_config
from legged_lbc.learning import distributed
from legged_lbc.learning.checkpoint import CheckpointError
from legged_lbc.learning.runners import check_resume, run_training
from legged_lbc.learning.student_training import StudentTrainConfig, load_student_config, train_student


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--teacher", help="teacher checkpoint (default: the config's, export/anymal_c/teacher_rough.pt)")
    parser.add_argument("--config", default=str(REPO_ROOT / "configs" / "student_rough.yaml"),
                        help="student config YAML (default: configs/student_rough.yaml)")
    parser.add_argument("--algo", choices=["dagger", "bc"], help="dagger (default) or bc (= algorithm.mode)")
    parser.add_argument("--run-dir", help="output folder (default: runs/<config>[_bc]_<time>)")
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint "
                        "(with DIR/config.yaml)")
    distributed.add_arguments(parser)
    parser.add_argument("overrides", nargs="*", help="config overrides key.sub=value")
    args = parser.parse_args(argv)
    overrides = list(args.overrides) + ([f"algorithm.mode={args.algo}"] if args.algo else [])
    try:
        ctx = distributed.setup(args.threads_per_rank, args.learner)
        if args.resume:
            run_dir = Path(args.resume)
            if not (run_dir / "config.yaml").is_file():
                raise ConfigError(f"--resume {run_dir}: no config.yaml there (not a student run folder)")
            cfg = load_config(StudentTrainConfig, run_dir / "config.yaml", overrides)
            check_resume(run_dir, cfg.env)
        else:
            cfg = load_student_config(args.config, overrides, teacher=args.teacher)
            suffix = "_bc" if cfg.algorithm.mode == "bc" else ""
            run_dir = Path(args.run_dir or REPO_ROOT / "runs" /
                           f"{Path(args.config).stem}{suffix}_{time.strftime('%Y%m%d-%H%M%S')}")
        run_dir = distributed.shared_run_dir(run_dir)
    except (ConfigError, CheckpointError) as exc:
        distributed.fail(parser, str(exc))
    return run_training(ctx, run_dir, cfg, bool(args.resume), args.time_limit_min,
                        lambda: train_student(cfg, run_dir, resume=bool(args.resume)))


if __name__ == "__main__":
    sys.exit(main())
