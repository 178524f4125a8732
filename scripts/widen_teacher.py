#!/usr/bin/env python
"""Give a trained teacher checkpoint the privileged body terms (`env.privileged_body`: added base mass, CoM
offset, motor strength and encoder offset per joint; docs/design.md §5.2, §7) without changing what it does.

The new inputs enter with zero weights, so the widened teacher's actions and values equal the original's; their
normalizer statistics come from one reset of the checkpoint's own env (its randomization draws them), and the
optimizer's moments of the new weights start at zero, so the file resumes (`--resume`) or fine-tunes
(`--init-from`) like the original, with `env.privileged_body=true` on the command line.

Examples:
  python scripts/widen_teacher.py runs/a/model_1800.pt --out runs/b/model_1800.pt
"""

from __future__ import annotations

import argparse
import sys

import torch

from legged_lbc.config import ConfigError
from legged_lbc.learning.checkpoint import TEACHER, Checkpoint, CheckpointError, save_checkpoint
from legged_lbc.learning.widen import widen_teacher


def body_statistics(path: str, overrides: list[str]) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """Mean and std of the body terms over one reset of the checkpoint's env with `env.privileged_body` on, and
    that config (a plain dict)."""
    from dataclasses import asdict

    from legged_lbc.env import LeggedEnv
    from legged_lbc.learning.policy import checkpoint_train_config

    cfg = checkpoint_train_config(path, ["env.privileged_body=true", *overrides])
    cfg.env.seed = cfg.seed
    env = LeggedEnv(cfg.env)
    old = Checkpoint.load(path).obs_dims["privileged"]
    extra = env.get_observations()["privileged"][:, old:].double()
    env.close()
    return extra.mean(0).float(), extra.std(0).float(), asdict(cfg)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", help="a teacher checkpoint (.pt) trained without the body terms")
    parser.add_argument("--out", required=True, help="where to write the widened checkpoint (.pt)")
    parser.add_argument("overrides", nargs="*", help="config overrides (KEY=VALUE) of the env the statistics come from")
    args = parser.parse_args(argv)
    try:
        ckpt = Checkpoint.load(args.checkpoint).require_kind(TEACHER)
        if ckpt.config.get("env", {}).get("privileged_body"):
            raise ConfigError(f"'{args.checkpoint}' was trained with env.privileged_body already; nothing to widen")
        mean, std, cfg = body_statistics(args.checkpoint, args.overrides)
        data = widen_teacher(ckpt.data, mean, std)
        data["infos"] = {**data["infos"], "config": cfg}
    except (CheckpointError, ConfigError) as exc:
        parser.error(str(exc))
    save_checkpoint(data, args.out)
    print(f"{args.checkpoint}: {mean.numel()} body terms appended to the privileged group -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
