#!/usr/bin/env python
"""Fine-tune a distilled student by RL with the teacher's critic (PPO over whole-env sequence minibatches): the
student's Gaussian head starts at its deterministic output (the mean) with a learned std; the teacher's critic is
checked first (explained variance on the student's roll-ins) and warmed up critic-only until it predicts; then
PPO, with the critic frozen and λ = 0 (the one-step advantage r + γV*(s') − V*(s)) or fine-tuned (λ = 0.95), and an
imitation term toward the teacher's actions annealed to zero.

The env is the student checkpoint's training env (the teacher's rewards, terrain curriculum and randomization);
the config's `env:` keys and key=value overrides change it. Checkpoints are student checkpoints: evaluate.py,
export_onnx.py and the suite take them as they take a DAgger student (they act with the mean).

With `target.enabled` the student fine-tunes in a target world with only what a robot measures (rewards from the
state estimate, a critic on its own history, no teacher, a budget in robot time `target.robot_time_s`): our model
with another drive (configs/student_rl_target.yaml) or another MJCF, `target.mjcf` (configs/student_rl_menagerie.yaml:
MuJoCo Menagerie's ANYmal C).

Examples:
  python scripts/train_student_rl.py --student export/anymal_c/student.pt --teacher export/anymal_c/teacher_rough.pt \\
      --config configs/student_rl.yaml --time-limit-min 30
  python scripts/train_student_rl.py --config configs/student_rl.yaml algorithm.critic_mode=finetune algorithm.lam=0.95
  python scripts/train_student_rl.py --config configs/student_rl_menagerie.yaml --time-limit-min 60
  python scripts/train_student_rl.py --resume runs/student_rl_20261218-070000
TensorBoard: tensorboard --logdir runs (Loss/critic_explained_variance, Loss/critic_warmup, Loss/imitation_weight,
Loss/surrogate, Loss/value, Loss/kl, Policy/mean_std). Ctrl-C or SIGTERM saves a checkpoint first.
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
from legged_lbc.learning.student_rl_training import (StudentRLTrainConfig, load_student_rl_config,
                                                     train_student_rl)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--student", metavar="CKPT", help="student checkpoint to start from (default: the config's)")
    parser.add_argument("--teacher", metavar="CKPT", help="teacher checkpoint with its critic (default: the config's)")
    parser.add_argument("--config", default=str(REPO_ROOT / "configs" / "student_rl.yaml"),
                        help="config YAML (default: configs/student_rl.yaml)")
    parser.add_argument("--run-dir", help="output folder (default: runs/<config>_<critic mode>_<time>)")
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    distributed.add_arguments(parser)
    parser.add_argument("overrides", nargs="*", help="config overrides key.sub=value")
    args = parser.parse_args(argv)
    try:
        if args.time_limit_min is not None and args.time_limit_min <= 0:
            raise ConfigError(f"--time-limit-min (the wall-time budget) must be > 0, got {args.time_limit_min:g}")
        ctx = distributed.setup(args.threads_per_rank, args.learner)
        if args.resume:
            run_dir = Path(args.resume)
            if not (run_dir / "config.yaml").is_file():
                raise ConfigError(f"--resume {run_dir}: no config.yaml there (not a student RL run folder)")
            cfg = load_config(StudentRLTrainConfig, run_dir / "config.yaml", args.overrides)
            check_resume(run_dir, cfg.env)
        else:
            cfg = load_student_rl_config(args.config, args.overrides, student=args.student, teacher=args.teacher)
            run_dir = Path(args.run_dir or REPO_ROOT / "runs" / f"{Path(args.config).stem}_"
                           f"{cfg.algorithm.critic_mode}_{time.strftime('%Y%m%d-%H%M%S')}")
        run_dir = distributed.shared_run_dir(run_dir)
    except (ConfigError, CheckpointError) as exc:
        distributed.fail(parser, str(exc))
    return run_training(ctx, run_dir, cfg, bool(args.resume), args.time_limit_min,
                        lambda: train_student_rl(cfg, run_dir, resume=bool(args.resume)))


if __name__ == "__main__":
    sys.exit(main())
