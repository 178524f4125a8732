"""Checkpoints: written atomically, loaded safely (`weights_only=True`), validated against the env."""

from __future__ import annotations

import os
import pickle
import re
import tempfile
import zipfile
from pathlib import Path
from typing import Callable

import torch


class CheckpointError(RuntimeError):
    """A checkpoint is missing, corrupt, or does not fit the model/config it is loaded into."""


def save_atomic(obj: dict, path: str | Path) -> None:
    """torch.save to a temporary file in the same folder, then rename: a crash never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.fchmod(fd, 0o644)  # mkstemp makes 0600 files; checkpoints are ordinary files
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load_checkpoint(path: str | Path) -> dict:
    """Load a checkpoint dict without unpickling arbitrary objects; clear errors for bad files."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint '{path}' does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError) as exc:
        raise CheckpointError(f"checkpoint '{path}' is truncated or corrupt ({type(exc).__name__}: {exc}); "
                              f"use an earlier checkpoint of the run") from exc
    if not isinstance(data, dict) or "actor_state_dict" not in data:
        raise CheckpointError(f"checkpoint '{path}' is not a legged_lbc policy checkpoint "
                              f"(expected a dict with 'actor_state_dict', got {type(data).__name__})")
    return data


def check_compatible(data: dict, path: str | Path, kind: str, obs_dims: dict[str, int]) -> None:
    """Raise if the checkpoint was made for another model kind or other observation sizes."""
    infos = data.get("infos") or {}
    got_kind = infos.get("model_kind")
    if got_kind is not None and got_kind != kind:
        raise CheckpointError(f"checkpoint '{path}' holds a '{got_kind}' model, expected a '{kind}' model")
    saved = infos.get("obs_dims") or {}
    for group, dim in obs_dims.items():
        if group in saved and int(saved[group]) != int(dim):
            raise CheckpointError(f"observation group '{group}' has size {dim} in this config but "
                                  f"{saved[group]} in checkpoint '{path}'; use the config the checkpoint was "
                                  f"trained with")


def checkpoint_learning_rate(data: dict) -> float | None:
    """The learning rate a checkpoint's adaptive schedule had reached: its optimizer's, else the one recorded in
    its infos (exported and averaged checkpoints carry no optimizer); None if neither is there."""
    groups = (data.get("optimizer_state_dict") or {}).get("param_groups") or []
    if groups and "lr" in groups[0]:
        return float(groups[0]["lr"])
    lr = (data.get("infos") or {}).get("learning_rate")
    return None if lr is None else float(lr)


def remove_partial_writes(run_dir: str | Path) -> list[Path]:
    """Delete the temporaries of `save_atomic` that a killed process (SIGKILL, power loss) left in `run_dir`;
    the checkpoints themselves are never partial. Returns what was removed."""
    stale = sorted(Path(run_dir).glob("*.pt*.tmp"))
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


def latest_checkpoint(run_dir: str | Path) -> Path:
    """The model_<iteration>.pt with the highest iteration in a run folder."""
    run_dir = Path(run_dir)
    found = [(int(m.group(1)), p) for p in run_dir.glob("model_*.pt") if (m := re.fullmatch(r"model_(\d+)\.pt", p.name))]
    if not found:
        raise CheckpointError(f"no checkpoint model_<iteration>.pt in '{run_dir}' to resume from")
    return max(found)[1]


def average_checkpoints(paths: list[str | Path]) -> dict:
    """A uniform average of the actor and critic weights of `paths` (a "model soup", Wortsman et al. 2022): the
    checkpoints must hold the same model (same tensors and shapes), as checkpoints fine-tuned from one another
    do. Integer tensors (normalizer counts) and the infos come from the last; no optimizer state is kept."""
    if len(paths) < 2:
        raise CheckpointError(f"averaging needs at least two checkpoints, got {len(paths)}")
    datas = [load_checkpoint(p) for p in paths]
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
    lrs = [lr for d in datas if (lr := checkpoint_learning_rate(d)) is not None]
    infos = dict(last.get("infos") or {})
    infos["averaged_from"] = [str(p) for p in paths]
    if lrs:
        infos["learning_rate"] = min(lrs)
    out["infos"] = infos
    return out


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
