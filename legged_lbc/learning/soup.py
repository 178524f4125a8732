"""Weight averages of checkpoints of one model ("model soups", Wortsman et al. 2022): a uniform average, and the
greedy soup that keeps an ingredient only if it improves a score."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from legged_lbc.config import ConfigError
from legged_lbc.learning.checkpoint import Checkpoint, CheckpointError, run_checkpoints, save_checkpoint

SOUP = "soup.pt"
"""In a run folder: the uniform average of its last checkpoints (a training's `soup_last`, the teacher benchmark's
`--soup N`)."""


@dataclass
class GreedySoupConfig:
    """The greedy soup of a run's own checkpoints scored on the acceptance rows that a training ends with
    (`soup_greedy.enabled`; legged_lbc/eval/run_soup.py)."""

    enabled: bool = False
    window: int = 1000
    """Candidates from the run's last `window` iterations..."""
    every: int = 100
    """...every `every` iterations (and the last checkpoint)."""
    episodes: int = 32
    seconds: float = 10.0
    seed: int = 7
    """The seed of the scoring episodes: not the teacher benchmark's checks (123) nor its deciding rows (11)."""

    def validate(self) -> None:
        if self.window < 1 or self.every < 1 or self.every > self.window:
            raise ConfigError(f"soup_greedy needs 1 <= every <= window, got every={self.every}, window={self.window}")
        if self.episodes < 1 or self.seconds <= 0:
            raise ConfigError(f"soup_greedy needs episodes >= 1 and seconds > 0, got {self.episodes}, {self.seconds}")


def average_checkpoints(paths: list[str | Path]) -> dict:
    """A uniform average of the actor and critic weights of `paths` (a "model soup", Wortsman et al. 2022): the
    checkpoints must hold the same model (same tensors and shapes), as checkpoints fine-tuned from one another
    do. Integer tensors (normalizer counts) and the infos come from the last; no optimizer state is kept."""
    if len(paths) < 2:
        raise CheckpointError(f"averaging needs at least two checkpoints, got {len(paths)}")
    ckpts = [Checkpoint.load(p) for p in paths]
    datas = [c.data for c in ckpts]
    last = datas[-1]
    out = {k: v for k, v in last.items() if k != "optimizer_state_dict"}
    for key in ("actor_state_dict", "critic_state_dict"):
        ref = last[key]
        for p, d in zip(paths, datas):
            got = d.get(key) or {}
            if set(got) != set(ref) or any(got[k].shape != ref[k].shape for k in ref):
                raise CheckpointError(f"checkpoint '{p}' holds another model than '{paths[-1]}' ({key} differs); "
                                      f"average checkpoints of one model, e.g. one run and its fine-tunings")
        out[key] = {k: torch.stack([d[key][k] for d in datas]).mean(0) if v.is_floating_point() else v
                    for k, v in ref.items()}
    lrs = [lr for c in ckpts if (lr := c.learning_rate) is not None]
    updates = {"averaged_from": [str(p) for p in paths], **({"learning_rate": min(lrs)} if lrs else {})}
    out["infos"] = ckpts[-1].with_infos(**updates)["infos"]
    return out


def soup_run(run_dir: str | Path, last: int, upto: int | None = None, at_least: int | None = None) -> list[Path]:
    """Average the run folder's last `last` checkpoints (up to iteration `upto`) into `run_dir/soup.pt`; returns
    the ingredients. CheckpointError if it holds fewer than `at_least` (default: `last`) or fewer than two."""
    paths = run_checkpoints(run_dir, upto)[-last:]
    need = max(last if at_least is None else at_least, 2)
    if len(paths) < need:
        within = f" up to iteration {upto}" if upto is not None else ""
        raise CheckpointError(f"a soup of {last} checkpoints: '{run_dir}' holds {len(paths)}{within}; average "
                              f"fewer or train longer (checkpoints every save_interval iterations)")
    save_checkpoint(average_checkpoints(paths), Path(run_dir) / SOUP)
    return paths


def greedy_soup(paths: list[str | Path], score: Callable[[Path], float],
                on_step: Callable[[str, float, bool], None] | None = None) -> tuple[list[str], float]:
    """A greedy soup (Wortsman et al. 2022): start from `paths[0]` and take each next checkpoint only if the
    uniform average of the kept ones and it scores higher than the kept ones alone. `score` maps a checkpoint
    file to a number (e.g. mean success on held-out evaluations); `on_step(path, score, kept)` reports each
    candidate. Returns the kept paths and their score."""
    kept = [str(paths[0])]
    best = score(Path(kept[0]))
    with tempfile.TemporaryDirectory() as tmp:
        trial = Path(tmp) / "soup.pt"
        for p in paths[1:]:
            torch.save(average_checkpoints(kept + [str(p)]), trial)
            s = score(trial)
            better = s > best
            if better:
                kept.append(str(p))
                best = s
            if on_step is not None:
                on_step(str(p), s, better)
    return kept, best
