#!/usr/bin/env python
"""Average the weights of several checkpoints of one model into one checkpoint (a "model soup").

Checkpoints of one run and its fine-tunings share a loss basin; their uniform weight average is often more robust
than any one of them (Wortsman et al. 2022, "Model soups"; SWA). The result carries the last checkpoint's
config and curriculum, the list of its ingredients (`infos.averaged_from`) and no optimizer state; evaluate it
like any checkpoint and ship it with scripts/export_policy.py.

`--greedy-terrain` makes a greedy soup instead: the first checkpoint is the start, and each next one is kept only
if the average with it raises the mean success rate over the given terrain evaluations (0.6 m/s forward, as
scripts/evaluate.py; `flat` is random commands; use a seed other than the one you report on). --greedy-nominal-terrain
adds evaluations with nominal dynamics (evaluate.py --nominal) to the score.

Examples:
  python scripts/average_checkpoints.py runs/a/model_2800.pt runs/b/model_1675.pt --out runs/b/soup.pt
  python scripts/average_checkpoints.py export/anymal_c/teacher_rough.pt runs/b/model_{4625,4500,4375}.pt \\
      --greedy-terrain hills:amplitude=1.0,roughness=0.03,frequency=0.6 \\
      --greedy-terrain stairs:step_height=0.12,step_width=0.3,direction=up --greedy-episodes 96 --out soup.pt
  python scripts/average_checkpoints.py BASE CANDIDATES... --greedy-nominal-terrain hills:amplitude=1.0 \\
      --greedy-terrain hills:amplitude=1.0 --greedy-terrain flat --out soup.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from legged_lbc.learning.checkpoint import CheckpointError, save_checkpoint
from legged_lbc.learning.soup import average_checkpoints, greedy_soup


def _success_score(jobs: list[tuple[str, bool]], episodes: int, seconds: float, seed: int):
    """Mean success over the (terrain, nominal) evaluations."""
    from legged_lbc.eval.evaluation import evaluate_checkpoint
    from legged_lbc.learning.policy import checkpoint_train_config

    def score(path: Path) -> float:
        env_cfg = checkpoint_train_config(str(path)).env
        rates = [evaluate_checkpoint(str(path), env_cfg, episodes, seconds, seed, terrain=t,
                                     nominal=nominal).success_rate for t, nominal in jobs]
        print(f"  {path}: " + ", ".join(f"{t}{' (nominal)' if n else ''} {r:.3f}" for (t, n), r in zip(jobs, rates)),
              flush=True)
        return sum(rates) / len(rates)
    return score


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="+", help="two or more checkpoints (.pt) of the same model")
    parser.add_argument("--out", required=True, help="where to write the averaged checkpoint (.pt)")
    parser.add_argument("--greedy-terrain", action="append", default=[], metavar="SPEC",
                        help="greedy soup scored on this terrain (TYPE[:key=value,...]; repeat for several)")
    parser.add_argument("--greedy-episodes", type=int, default=96, help="episodes per greedy evaluation")
    parser.add_argument("--greedy-seconds", type=float, default=10.0, help="seconds per greedy evaluation episode")
    parser.add_argument("--greedy-seed", type=int, default=7, help="seed of the greedy evaluations")
    parser.add_argument("--greedy-nominal-terrain", action="append", default=[], metavar="SPEC",
                        help="as --greedy-terrain, evaluated with nominal dynamics (evaluate.py --nominal)")
    args = parser.parse_args(argv)
    paths = args.checkpoints
    try:
        jobs = [(t, False) for t in args.greedy_terrain] + [(t, True) for t in args.greedy_nominal_terrain]
        if jobs:
            score = _success_score(jobs, args.greedy_episodes, args.greedy_seconds, args.greedy_seed)
            paths, best = greedy_soup(paths, score, on_step=lambda p, s, k: print(
                f"{'keep' if k else 'skip'} {p}: score {s:.3f}", flush=True))
            print(f"greedy soup of {len(paths)}: score {best:.3f}")
        soup = average_checkpoints(paths) if len(paths) > 1 else None
    except (CheckpointError, ValueError) as exc:
        parser.error(str(exc))
    if soup is None:
        parser.error(f"no checkpoint after {paths[0]} raised the score; nothing to average")
    save_checkpoint(soup, args.out)
    print(f"averaged {len(paths)} checkpoints -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
