"""A run's greedy soup, scored on the acceptance rows: the last step of a rough-teacher training (`soup_greedy` in
its config) and of `benchmark.py teacher-soup --greedy`.

Neighbouring checkpoints of one run trade skills (one climbs 0.12 m stairs, the next descends them; docs/design.md
§7), so the last checkpoint is a draw among them. The candidates are the run's checkpoints every `every`
iterations over its last `window`; each is scored alone (mean success over every row and protocol, on a seed of its
own, never the seeds the benchmark reports), then, best first, each next one joins the soup only if the uniform
average with it scores higher (Wortsman et al. 2022's greedy soup). The output is that average, or the best single
checkpoint when no candidate raised the score."""

from __future__ import annotations

import json
import time
from pathlib import Path

from legged_lbc.env_config import EnvConfig
from legged_lbc.eval.acceptance import ACCEPTANCE_ROWS, AcceptanceRow, evaluate_rows
from legged_lbc.files import write_atomic
from legged_lbc.learning.checkpoint import (Checkpoint, CheckpointError, checkpoint_iteration, run_checkpoints,
                                            save_checkpoint)
from legged_lbc.learning.soup import SOUP, GreedySoupConfig, average_checkpoints, greedy_soup
from legged_lbc.learning.training import TrainConfig


def soup_candidates(run_dir: str | Path, window: int, every: int, upto: int | None = None) -> list[Path]:
    """The run's checkpoints (up to iteration `upto`) at multiples of `every` within its last `window` iterations,
    and its last one."""
    found = run_checkpoints(run_dir, upto)
    if not found:
        within = f" up to iteration {upto}" if upto is not None else ""
        raise CheckpointError(f"no checkpoint model_<iteration>.pt in '{run_dir}'{within} to make a soup of")
    last = checkpoint_iteration(found[-1])
    picked = [p for p in found if (it := checkpoint_iteration(p)) > last - window and it % every == 0]
    return picked if picked and picked[-1] == found[-1] else picked + [found[-1]]


def greedy_run_soup(run_dir: str | Path, env_cfg: EnvConfig, cfg: GreedySoupConfig,
                    rows: tuple[AcceptanceRow, ...] = ACCEPTANCE_ROWS, out: str | Path | None = None,
                    upto: int | None = None) -> dict:
    """Score the run's candidates (checkpoints up to iteration `upto`), make their greedy soup and write it to `out`
    (default `run_dir/soup.pt`); returns the candidates' scores, each greedy step, the ingredients kept, the soup's
    score and the seconds it took."""
    t0 = time.perf_counter()
    out = Path(run_dir) / SOUP if out is None else Path(out)

    def score(path: Path) -> float:
        results = evaluate_rows(str(path), env_cfg, rows, cfg.episodes, cfg.seconds, cfg.seed)
        return sum(r["success_rate"] for r in results) / len(results)

    candidates = soup_candidates(run_dir, cfg.window, cfg.every, upto)
    alone: dict[str, float] = {}
    for p in candidates:
        alone[str(p)] = score(p)
        print(f"[soup] {p.name}: score {alone[str(p)]:.3f}", flush=True)
    order = sorted(alone, key=lambda p: -alone[p])
    steps: list[dict] = []

    def report(path: str, soup_score: float, kept: bool) -> None:
        steps.append({"candidate": Path(path).name, "score": soup_score, "kept": kept})
        print(f"[soup] {'keep' if kept else 'skip'} {Path(path).name}: soup score {soup_score:.3f}", flush=True)

    kept, best = greedy_soup(order, lambda p: alone[str(p)] if str(p) in alone else score(p), on_step=report)
    kept = sorted(kept, key=checkpoint_iteration)   # the infos (curriculum, clock) of the latest
    if len(kept) > 1:
        soup = average_checkpoints(kept)
    else:
        soup = {k: v for k, v in Checkpoint.load(kept[0]).data.items() if k != "optimizer_state_dict"}
    save_checkpoint(Checkpoint(out, soup).with_infos(soup_scoring_s=time.perf_counter() - t0), out)
    names = [Path(p).name for p in kept]
    print(f"[soup] {len(kept)} of {len(candidates)} kept ({', '.join(names)}): score {best:.3f} -> {out}", flush=True)
    return {"candidates": {Path(p).name: s for p, s in alone.items()}, "steps": steps, "ingredients": names,
            "score": best, "checkpoint": str(out), "episodes": cfg.episodes, "seed": cfg.seed,
            "eval_s": time.perf_counter() - t0}


SOUP_REPORT = "soup_greedy.json"
"""In a run folder: the greedy soup's scores and ingredients, written with its soup.pt."""


def finish_with_greedy_soup(run_dir: str | Path, cfg: TrainConfig) -> dict:
    """A training's last step (`cfg.soup_greedy`): the run's greedy soup as `run_dir/soup.pt` and
    its report `soup_greedy.json`; a run whose soup of its last checkpoint is already made keeps it."""
    run_dir = Path(run_dir)
    report_path = run_dir / SOUP_REPORT
    found = run_checkpoints(run_dir)
    last = found[-1].name if found else None
    if report_path.is_file() and (run_dir / SOUP).is_file():
        report = json.loads(report_path.read_text())
        if report.get("last") == last:
            print(f"[soup] {run_dir / SOUP} is the greedy soup up to {last} already", flush=True)
            return report
    report = {"last": last, **greedy_run_soup(run_dir, cfg.env, cfg.soup_greedy)}
    write_atomic(report_path, lambda f: f.write(json.dumps(report, indent=1).encode()))
    return report
