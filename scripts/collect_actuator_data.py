#!/usr/bin/env python
"""Collect an actuator-fitting log in simulation, with a hardware-proxy actuator standing in for the drives.

The robot's 12 joints are driven through the proxy (the analytic SEA model or a real-data reference net)
with wide-band excitation: IK'd foot motions (sums of sines, chirps, steps; 1–25 Hz, 5–10 cm), feet making
and breaking contact (free-standing robots that are pushed and reset when they fall, and harnessed ones
whose feet swing, land and press), logged every physics step. Output: the .npz log documented in
legged_lbc/sysid/actuator_logs.py (dt, q_target, q, qd, tau, segment, foot_contact), ready for
scripts/train_actuator.py.

--minutes is simulated time summed over all envs (7 min at 5 ms × 12 joints ≈ 1 M samples).

Examples:
  python scripts/collect_actuator_data.py --proxy sea --minutes 7 --out logs/sea_log.npz
  python scripts/collect_actuator_data.py --proxy reference_mlp:../shared/reference/actuators/anymal_c_sea_mlp.txt \\
      --minutes 7 --num-envs 32 --out logs/mlp_log.npz
  python scripts/train_actuator.py --log logs/sea_log.npz --out nets/sea_net.pt
Proxy specs: sea | sea:SEA.yaml | pd | net:NET.pt | reference_mlp:FILE.txt | reference_lstm:FILE.pt
(reference_lstm is TorchScript: code runs when it is loaded, use trusted files only).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from legged_lbc.sysid.actuator_logs import CollectConfig, collect, parse_proxy, save_log
from legged_lbc.config import ConfigError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--proxy", required=True, help="actuator standing in for the hardware (see below)")
    parser.add_argument("--minutes", type=float, default=7.0, help="simulated minutes over all envs (default 7)")
    parser.add_argument("--out", required=True, help="where to write the log (.npz)")
    parser.add_argument("--num-envs", type=int, default=32, help="parallel robots (default 32)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--robot", default="anymal_c", help="robot name or YAML (default anymal_c)")
    parser.add_argument("--threads", type=int, default=0, help="physics threads (0 = one per core)")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch threads for network proxies (default 1: fastest for these small nets)")
    parser.add_argument("--harness-prob", type=float, default=0.5,
                        help="share of episodes with the base held in a harness (default 0.5)")
    parser.add_argument("--json", help="also write the collection statistics here")
    args = parser.parse_args(argv)
    try:
        proxy = parse_proxy(args.proxy)
        cfg = CollectConfig(robot=args.robot, num_envs=args.num_envs, minutes=args.minutes, seed=args.seed,
                            num_threads=args.threads, harness_prob=args.harness_prob)
        cfg.validate()
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if proxy.type in ("net", "reference_mlp", "reference_lstm"):
        import torch

        torch.set_num_threads(args.torch_threads)
    try:
        result = collect(cfg, proxy)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    save_log(args.out, result.log)
    s = result.stats
    print(f"wrote {args.out}: {s['samples']:,} samples ({s['time_steps']:,} steps × 12 joints, "
          f"{s['segments']} segments) in {s['wall_s']:.1f} s = {s['samples_per_s']:,.0f} samples/s")
    print(f"resets {s['resets']} (falls {s['falls']}, diverged {s['diverged']}), pushes {s['pushes']}, "
          f"foot contact changes {s['contact_changes']}, contact share {s['contact_fraction']:.2f}, "
          f"torque rms {s['tau_rms_nm']:.1f} N·m")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({**s, "out": str(args.out), "proxy_spec": args.proxy}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
