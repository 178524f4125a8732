#!/usr/bin/env python
"""Plot the terrain curriculum's particle history stored in a training checkpoint (one PNG per terrain type,
as written at the end of training), e.g. for a run that is still going or was killed.

Example:
  python scripts/plot_curriculum.py --checkpoint runs/rough/model_1500.pt --out-dir runs/rough/plots
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import legged_lbc  # noqa: F401  (threading setup before torch)
from legged_lbc.learning.checkpoint import Checkpoint, CheckpointError
from legged_lbc.terrain import load_curriculum_config
from legged_lbc.terrain.curriculum import ParticleFilterCurriculum
from legged_lbc.mdp.terrain_stage import filter_names, filter_type, parse_terrain


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", required=True, help="a teacher checkpoint of a curriculum run")
    parser.add_argument("--out-dir", required=True, help="folder for curriculum_<type>.png")
    args = parser.parse_args(argv)
    try:
        ckpt = Checkpoint.load(args.checkpoint)
        state, env_cfg = ckpt.curriculum, ckpt.config.get("env", {})
    except CheckpointError as exc:
        parser.error(str(exc))
    if not state:
        parser.error(f"checkpoint {args.checkpoint} has no curriculum state (not a terrain-curriculum run)")
    overrides = [f"{k}={v}" for k, v in (env_cfg.get("curriculum") or {}).items()]
    specs, _ = parse_terrain(env_cfg["terrain"]) if env_cfg.get("terrain") else ([], False)
    spec_of = dict(zip(filter_names(specs), specs))     # the run's specs keep their fixed parameters
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name, filter_state in state.items():
        spec = spec_of.get(name, filter_type(name))   # without the run's terrain string: the type's free params
        pf = ParticleFilterCurriculum(spec, load_curriculum_config(overrides=overrides))
        pf.load_state_dict(filter_state)
        path = out / f"curriculum_{name}.png"
        pf.plot_history(path)
        print(f"wrote {path} ({len(pf.history)} updates)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
