#!/usr/bin/env python
"""Average the weights of several checkpoints of one model into one checkpoint (a "model soup").

Checkpoints of one run and its fine-tunings share a loss basin; their uniform weight average is often more robust
than any one of them (Wortsman et al. 2022, "Model soups"; SWA). The result carries the last checkpoint's
config and curriculum, the list of its ingredients (`infos.averaged_from`) and no optimizer state; evaluate it
like any checkpoint and ship it with scripts/export_policy.py.

Example:
  python scripts/average_checkpoints.py runs/a/model_2800.pt runs/b/model_1675.pt --out runs/b/soup.pt
"""

from __future__ import annotations

import argparse
import sys

from legged_lbc.checkpoint import CheckpointError, average_checkpoints, save_atomic


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="+", help="two or more checkpoints (.pt) of the same model")
    parser.add_argument("--out", required=True, help="where to write the averaged checkpoint (.pt)")
    args = parser.parse_args(argv)
    try:
        soup = average_checkpoints(args.checkpoints)
    except CheckpointError as exc:
        parser.error(str(exc))
    save_atomic(soup, args.out)
    print(f"averaged {len(args.checkpoints)} checkpoints -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
