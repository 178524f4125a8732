#!/usr/bin/env python
"""The actuator gap: do teachers trained on an ideal PD model, or on a fitted actuator net, walk on the
"hardware" (a proxy actuator)?

Evaluates two teacher checkpoints — one trained with env.actuator.type=pd, one with net — on flat ground
(or `--terrain SPEC`, as in scripts/evaluate.py: 0.6 m/s across the features, success by progress) with the
walking evaluation (scripts/evaluate.py's metrics), each (a) on its own training actuator and
(b) with the proxy actuator in its place, and writes a side-by-side table (JSON and Markdown).
With --train, both teachers are first trained from --config (same seed and settings, only the actuator
differs; the net teacher uses --actuator-net).

Examples:
  python scripts/actuator_gap.py --proxy reference_mlp:../shared/reference/actuators/anymal_c_sea_mlp.txt \\
      --pd-policy runs/pd/model_300.pt --net-policy runs/net/model_300.pt --json gap.json --md gap.md
  python scripts/actuator_gap.py --train --iterations 300 --actuator-net nets/sea_net.pt --run-dir runs/gap \\
      --proxy sea --json gap.json --md gap.md
Proxy specs: sea | sea:SEA.yaml | pd | net:NET.pt | reference_mlp:FILE.txt | reference_lstm:FILE.pt
Evaluation overrides (positional, e.g. env.num_threads=2) go before --train-overrides or after `--`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from legged_lbc import REPO_ROOT
from legged_lbc.sysid.actuator_logs import parse_proxy
from legged_lbc.learning.checkpoint import CheckpointError
from legged_lbc.config import ConfigError

COLUMNS = (("success_rate", "success", "{:.0%}"), ("fall_rate", "falls", "{:.0%}"),
           ("mean_lin_vel_error", "lin err [m/s]", "{:.3f}"), ("mean_yaw_rate_error", "yaw err [rad/s]", "{:.3f}"))
PROGRESS_COLUMN = (("mean_progress_m", "progress [m]", "{:.2f}"),)


def evaluate_teacher(path: str, actuator_overrides: list[str], episodes: int, seconds: float, seed: int,
                        overrides: list[str], terrain: str = "flat") -> dict:
    """Walking metrics of a teacher checkpoint with its training config plus the given overrides."""
    from legged_lbc.eval.evaluation import evaluate_checkpoint
    from legged_lbc.learning.policy import checkpoint_train_config

    cfg = checkpoint_train_config(path, overrides + actuator_overrides)
    result = evaluate_checkpoint(path, cfg.env, episodes, seconds, seed, terrain)
    out = result.as_dict()
    out.update({"walks": result.walks(), "actuator": cfg.env.actuator.type, "actuator_path": cfg.env.actuator.path})
    return out


def train_teachers(args: argparse.Namespace) -> tuple[str, str]:
    """Train the pd and the net teacher into run_dir/pd and run_dir/net; return their last checkpoints."""
    from dataclasses import asdict

    import yaml

    from legged_lbc.learning.checkpoint import latest_checkpoint
    from legged_lbc.config import load_config
    from legged_lbc.learning.training import TrainConfig, train

    run_dir = Path(args.run_dir)
    paths = []
    for name, act in (("pd", ["env.actuator.type=pd", "env.actuator.path=''"]),
                      ("net", ["env.actuator.type=net", f"env.actuator.path={Path(args.actuator_net).resolve()}"])):
        overrides = [f"max_iterations={args.iterations}", f"save_interval={min(args.iterations, 50)}",
                     *args.train_overrides, *act]
        cfg = load_config(TrainConfig, args.config, overrides)
        out = run_dir / name
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.yaml").write_text(yaml.safe_dump(asdict(cfg), sort_keys=False))
        print(f"training the {name} teacher into {out}")
        train(cfg, out)
        paths.append(str(latest_checkpoint(out)))
    return paths[0], paths[1]


def markdown_table(report: dict) -> str:
    """Side-by-side Markdown table of a report from `run_gap`."""
    columns = COLUMNS if report.get("terrain", "flat") == "flat" else COLUMNS + PROGRESS_COLUMN
    head = "| teacher | evaluated on | " + " | ".join(c[1] for c in columns) + " | walks |"
    lines = [f"Actuator gap — proxy `{report['proxy']}`, {report['episodes']} episodes × {report['seconds']:g} s, "
             f"terrain `{report.get('terrain', 'flat')}`", "", head, "|" + "---|" * (len(columns) + 3)]
    for teacher, rows in report["results"].items():
        for where, r in rows.items():
            label = f"own ({r['actuator']})" if where == "own" else f"proxy ({report['proxy']})"
            cells = " | ".join(fmt.format(r[key]) for key, _, fmt in columns)
            lines.append(f"| {teacher} | {label} | {cells} | {'yes' if r['walks'] else 'no'} |")
    return "\n".join(lines) + "\n"


def run_gap(proxy_spec: str, pd_policy: str, net_policy: str, episodes: int = 32, seconds: float = 10.0,
            seed: int = 0, overrides: list[str] | None = None, terrain: str = "flat") -> dict:
    """Evaluate both teachers on their own actuator and on the proxy; return the report dict."""
    proxy = parse_proxy(proxy_spec)
    proxy_overrides = [f"env.actuator.type={proxy.type}",
                       f"env.actuator.path={Path(proxy.path).resolve() if proxy.path else repr('')}"]
    report: dict = {"proxy": proxy_spec, "terrain": terrain, "episodes": episodes, "seconds": seconds, "seed": seed,
                    "results": {}}
    for teacher, path in (("pd-trained", pd_policy), ("net-trained", net_policy)):
        report["results"][teacher] = {
            "own": evaluate_teacher(path, [], episodes, seconds, seed, overrides or [], terrain),
            "proxy": evaluate_teacher(path, proxy_overrides, episodes, seconds, seed, overrides or [], terrain),
        }
        report["results"][teacher]["own"]["checkpoint"] = str(path)
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--proxy", required=True, help="actuator standing in for the hardware")
    parser.add_argument("--pd-policy", help="teacher checkpoint trained with env.actuator.type=pd")
    parser.add_argument("--net-policy", help="teacher checkpoint trained with env.actuator.type=net")
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--terrain", default="flat", help="evaluation terrain: flat (random commands) or a spec "
                        "TYPE[:key=value,...], e.g. steps:width=0.3,height=0.05")
    parser.add_argument("--json", help="write the report here")
    parser.add_argument("--md", help="write the Markdown table here")
    parser.add_argument("--train", action="store_true", help="train both teachers first (needs --actuator-net)")
    parser.add_argument("--iterations", type=int, default=300, help="--train: PPO iterations per teacher")
    parser.add_argument("--actuator-net", help="--train: the fitted net (scripts/train_actuator.py) for the net teacher")
    parser.add_argument("--run-dir", default=str(REPO_ROOT / "runs" / "actuator_gap"), help="--train: output folder")
    parser.add_argument("--config", default=str(REPO_ROOT / "configs" / "teacher_flat.yaml"), help="--train: config")
    parser.add_argument("--train-overrides", nargs="*", default=[], help="--train: config overrides key=value")
    parser.add_argument("overrides", nargs="*", help="evaluation env overrides env.key=value (e.g. env.num_threads=2)")
    args = parser.parse_args(argv)
    try:
        parse_proxy(args.proxy)
        if args.train:
            if not args.actuator_net or not Path(args.actuator_net).is_file():
                raise ConfigError("--train needs --actuator-net NET.pt (an existing net from scripts/train_actuator.py)")
            if args.iterations < 1:
                raise ConfigError(f"--iterations must be >= 1, got {args.iterations}")
            args.pd_policy, args.net_policy = train_teachers(args)
        elif not (args.pd_policy and args.net_policy):
            raise ConfigError("give --pd-policy and --net-policy, or --train to train both")
        report = run_gap(args.proxy, args.pd_policy, args.net_policy, args.episodes, args.seconds, args.seed,
                         args.overrides, args.terrain)
    except (ConfigError, CheckpointError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    table = markdown_table(report)
    print(table)
    for path, text in ((args.json, json.dumps(report, indent=2) + "\n"), (args.md, table)):
        if path:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(text)
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
