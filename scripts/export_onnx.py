#!/usr/bin/env python
"""Export a student or teacher checkpoint to one self-contained ONNX file for the deploy runner
(legged_lbc/deploy/runner.py: numpy + onnxruntime, no torch).

The graph is the deterministic policy with its observation normalizer inside (student: `history` (B, W, D)
raw frames → `actions`, `latent`; teacher: `policy`, `privileged` → `actions`, `latent`; B is dynamic). The
file's metadata (key `legged_lbc`, JSON; schema in legged_lbc/deploy/contract.py) holds everything the runner
needs: joint order, default pose, gains, timing, observation layout, history and padding rule, action space
and FTG settings, leg geometry for the IK, joint and command ranges, actuator type, training commit and the
checkpoint's sha256. The export is checked (onnx.checker) and compared with PyTorch on inputs recorded in a
short rollout of the policy in its training env and on random inputs; a difference above 1e-5 fails.

Examples:
  python scripts/export_onnx.py --policy export/anymal_c/teacher_rough.pt --out export/anymal_c/teacher_rough.onnx
  python scripts/export_onnx.py --policy runs/student_dagger/model_3000.pt --out student.onnx --json report.json
  python scripts/export_onnx.py --policy runs/student_dagger/model_3000.pt --out student.onnx --rollout-steps 100
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import legged_lbc  # noqa: F401  (first: sets OMP_WAIT_POLICY before torch loads its OpenMP runtime)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", required=True, help="student or teacher checkpoint (.pt)")
    p.add_argument("--out", required=True, help="the ONNX file to write (.onnx)")
    p.add_argument("--rollout-steps", type=int, default=50, help="policy steps of the recorded-input rollout")
    p.add_argument("--rollout-envs", type=int, default=4, help="envs of the recorded-input rollout")
    p.add_argument("--random-batch", type=int, default=64, help="random inputs compared besides the recorded ones")
    p.add_argument("--tolerance", type=float, default=1e-5, help="largest accepted |onnxruntime - PyTorch|")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="also write the report (sizes, differences, metadata) here")
    args = p.parse_args(argv)
    if not Path(args.policy).is_file():
        p.error(f"--policy '{args.policy}' does not exist")
    if not args.out.endswith(".onnx"):
        p.error(f"--out '{args.out}' must end in .onnx")
    if not Path(args.out).resolve().parent.is_dir():
        p.error(f"--out: folder '{Path(args.out).parent}' does not exist")
    if args.rollout_steps < 1 or args.rollout_envs < 1 or args.random_batch < 1:
        p.error("--rollout-steps, --rollout-envs and --random-batch must be >= 1")

    from legged_lbc.config import ConfigError
    from legged_lbc.deploy.contract import ContractError
    from legged_lbc.deploy.export import ExportError, export_onnx
    from legged_lbc.learning.checkpoint import CheckpointError

    try:
        report = export_onnx(args.policy, args.out, rollout_steps=args.rollout_steps, rollout_envs=args.rollout_envs,
                             random_batch=args.random_batch, seed=args.seed, tolerance=args.tolerance)
    except (CheckpointError, ConfigError, ContractError, ExportError) as exc:
        p.error(" ".join(str(exc).split()))     # one line, even where torch's own message spans several
    summary = {k: v for k, v in report.items() if k != "metadata"}
    print(json.dumps(summary, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
