#!/usr/bin/env python
"""Train a privileged teacher with PPO (rsl_rl).

Examples:
  python scripts/train_teacher.py --config configs/teacher_flat.yaml
  python scripts/train_teacher.py --config configs/teacher_flat.yaml env.num_envs=128 max_iterations=50
  python scripts/train_teacher.py --resume runs/teacher_flat_20261212-101500
  torchrun --standalone --nproc-per-node 2 scripts/train_teacher.py --config configs/teacher_flat.yaml env.num_envs=128
TensorBoard: tensorboard --logdir runs
Ctrl-C or SIGTERM (e.g. `kill PID` of a nohup run) stops after saving a checkpoint and the curriculum plots.
Under torchrun env.num_envs is per process (the total is the world size times it); a stop on any rank is
agreed by all at the end of the iteration, then rank 0 saves (README "Distributed training").
With `soup_greedy.enabled` (configs/teacher_rough.yaml) the run ends with its greedy soup, `soup.pt` in the run
folder, scored on the acceptance rows (legged_lbc/eval/run_soup.py); `--resume` of a finished run only makes it.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import argparse

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError, load_config
from legged_lbc.learning import distributed
from legged_lbc.learning.checkpoint import CheckpointError
from legged_lbc.learning.runners import check_resume, run_training
from legged_lbc.learning.training import TrainConfig, train


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=str(REPO_ROOT / "configs" / "teacher_flat.yaml"),
                        help="training config YAML (default: configs/teacher_flat.yaml)")
    parser.add_argument("--run-dir", help="output folder (default: runs/<config>_<time>)")
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint "
                        "(uses DIR/config.yaml unless --config is given explicitly)")
    parser.add_argument("--init-from", metavar="CKPT", help="start from this checkpoint's weights (fine-tuning: "
                        "fresh optimizer and iteration count)")
    distributed.add_arguments(parser)
    parser.add_argument("overrides", nargs="*", help="config overrides key.sub=value")
    args = parser.parse_args(argv)

    try:
        ctx = distributed.setup(args.threads_per_rank, args.learner)
        if args.resume:
            run_dir = Path(args.resume)
            saved = run_dir / "config.yaml"
            config_path = saved if saved.is_file() and "--config" not in (argv or sys.argv) else args.config
        else:
            config_path = args.config
            run_dir = Path(args.run_dir or REPO_ROOT / "runs" /
                           f"{Path(args.config).stem}_{time.strftime('%Y%m%d-%H%M%S')}")
        cfg = load_config(TrainConfig, config_path, args.overrides)
        if args.resume:
            check_resume(run_dir, cfg.env)
        run_dir = distributed.shared_run_dir(run_dir)
    except (ConfigError, CheckpointError) as exc:
        distributed.fail(parser, str(exc))
    code = run_training(ctx, run_dir, cfg, bool(args.resume), args.time_limit_min,
                        lambda: train(cfg, run_dir, resume=bool(args.resume), init_from=args.init_from))
    if code == 0 and ctx.is_main and cfg.soup_greedy.enabled:   # after the process group is closed
        from legged_lbc.eval.run_soup import finish_with_greedy_soup

        finish_with_greedy_soup(run_dir, cfg)
    return code


if __name__ == "__main__":
    sys.exit(main())
