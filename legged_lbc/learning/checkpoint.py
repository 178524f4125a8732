"""Checkpoints: the schema of what a legged_lbc checkpoint holds, written atomically, loaded safely
(`torch.load(weights_only=True)`: no code in a file runs), validated against the model and env they load into.

A checkpoint is a dict:
    <weights>_state_dict   `actor_state_dict` (+ `critic_state_dict`) for a teacher, `student_state_dict` (+ the
                           frozen `teacher_state_dict`) for a student; `optimizer_state_dict` while training
    iter                   the last training iteration
    infos                  the schema below (`INFO_KEYS`): plain data only, so weights-only loading can read it
Every other module reads a checkpoint through `Checkpoint`'s typed accessors and writes its infos with `make_infos`.
"""

from __future__ import annotations

import json
import pickle
import re
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import torch

from legged_lbc.files import remove_partial_writes as _remove_partial, write_atomic

TEACHER, STUDENT = "teacher", "student"
KINDS = (TEACHER, STUDENT)
WEIGHTS_KEY = {TEACHER: "actor_state_dict", STUDENT: "student_state_dict"}

INFO_KEYS = {
    "model_kind": "'teacher' or 'student'",
    "obs_dims": "{group: size} of the observation groups the model was trained on",
    "num_actions": "action size",
    "config": "the full training config (a plain dict of the TrainConfig / StudentTrainConfig)",
    "saved_at": "unix time of the save",
    "curriculum": "the terrain curriculum's state as a JSON string (absent without a curriculum)",
    "learning_rate": "the learning rate reached (exported and averaged checkpoints carry no optimizer)",
    "averaged_from": "the checkpoints a weight average was made of",
    "soup_scoring_s": "wall time [s] a greedy soup spent scoring its candidates (a cost of the recipe beyond "
                      "train_wall_s)",
    "teacher": "a student's teacher checkpoint (path)",
    "train_wall_s": "wall time [s] this run has trained up to this checkpoint, summed over its resumes (rank 0's "
                    "clock; evaluation and start-up excluded)",
    "lineage_wall_s": "train_wall_s plus the lineage_wall_s of what the run started from (a fine-tuned teacher's "
                      "init checkpoint; a student's teacher, or its init_from student): the training cost behind it",
}
"""The `infos` schema: key → meaning. Keys outside it are refused by `make_infos`."""


class CheckpointError(RuntimeError):
    """A checkpoint is missing, corrupt, or does not fit the model/config it is loaded into."""


def make_infos(kind: str, obs_dims: dict[str, int], num_actions: int, config: dict,
               curriculum: dict | None = None, **extra) -> dict:
    """The `infos` of a new checkpoint (see `INFO_KEYS`)."""
    if kind not in KINDS:
        raise ValueError(f"model kind must be one of {KINDS}, got '{kind}'")
    unknown = sorted(set(extra) - set(INFO_KEYS))
    if unknown:
        raise ValueError(f"unknown checkpoint info keys {unknown}; the schema has {sorted(INFO_KEYS)}")
    infos = {"model_kind": kind, "obs_dims": {k: int(v) for k, v in obs_dims.items()},
             "num_actions": int(num_actions), "config": config, "saved_at": time.time(), **extra}
    if curriculum:
        infos["curriculum"] = json.dumps(curriculum)   # plain JSON: safe to load weights-only
    return infos


@dataclass
class Checkpoint:
    """A loaded checkpoint: its raw dict (`data`) and typed access to the schema."""

    path: Path
    data: dict

    @classmethod
    def load(cls, path: str | Path) -> "Checkpoint":
        """Load without unpickling arbitrary objects; a clear error for missing, corrupt or foreign files."""
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"checkpoint '{path}' does not exist")
        if path.suffix == ".onnx":
            raise CheckpointError(f"'{path}' is an exported ONNX policy, not a checkpoint: this needs the .pt it was "
                                  f"exported from (evaluate.py, play.py and the suite run .onnx files themselves)")
        with path.open("rb") as f:
            head = f.read(4)
        if head[:2] != b"PK" and head[:1] != b"\x80":
            raise CheckpointError(f"'{path}' is not a PyTorch checkpoint (a zip archive); legged_lbc reads the .pt "
                                  f"files its training scripts write")
        try:
            data = torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as exc:
            raise CheckpointError(f"'{path}' holds Python objects beyond tensors and plain data, which legged_lbc "
                                  f"never unpickles; it is not a checkpoint of ours") from exc
        except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError) as exc:
            raise CheckpointError(f"checkpoint '{path}' is truncated or corrupt ({type(exc).__name__}); "
                                  f"use an earlier checkpoint of the run") from exc
        if not isinstance(data, dict) or not any(k in data for k in WEIGHTS_KEY.values()):
            raise CheckpointError(f"checkpoint '{path}' is not a legged_lbc policy checkpoint (expected a dict "
                                  f"with 'actor_state_dict' or 'student_state_dict', got {type(data).__name__})")
        return cls(path, data)

    @property
    def infos(self) -> dict:
        return self.data.get("infos") or {}

    @property
    def train_wall_s(self) -> float | None:
        """This run's training wall time up to the checkpoint (None: saved before the schema had it)."""
        value = self.infos.get("train_wall_s")
        return None if value is None else float(value)

    @property
    def lineage_wall_s(self) -> float | None:
        """The training wall time behind the checkpoint, its starting point's included (None: unknown)."""
        value = self.infos.get("lineage_wall_s", self.infos.get("train_wall_s"))
        return None if value is None else float(value)

    @property
    def kind(self) -> str:
        """'teacher' or 'student' (from the infos, else from the weights it holds)."""
        kind = self.infos.get("model_kind")
        if kind is not None:
            return kind
        return STUDENT if "student_state_dict" in self.data else TEACHER

    def require_kind(self, kind: str) -> "Checkpoint":
        if self.kind != kind:
            raise CheckpointError(f"checkpoint '{self.path}' holds a '{self.kind}' model, expected a '{kind}' model")
        return self

    @property
    def weights(self) -> dict[str, torch.Tensor]:
        """The policy's state dict (the actor of a teacher, the student of a student)."""
        return self.data[WEIGHTS_KEY[self.kind]]

    @property
    def config(self) -> dict:
        """The training config the checkpoint was made with (a plain dict)."""
        saved = self.infos.get("config")
        if saved is None:
            raise CheckpointError(f"checkpoint '{self.path}' carries no training config; it was not written by "
                                  f"legged_lbc")
        return saved

    @property
    def obs_dims(self) -> dict[str, int]:
        return {k: int(v) for k, v in (self.infos.get("obs_dims") or {}).items()}

    @property
    def iteration(self) -> int:
        return int(self.data.get("iter", 0))

    @property
    def curriculum(self) -> dict | None:
        """The terrain curriculum's state, or None."""
        state = self.infos.get("curriculum")
        return json.loads(state) if state else None

    @property
    def learning_rate(self) -> float | None:
        """The learning rate the adaptive schedule had reached: the optimizer's, else the one recorded in the
        infos (exported and averaged checkpoints carry no optimizer); None if neither is there."""
        groups = (self.data.get("optimizer_state_dict") or {}).get("param_groups") or []
        if groups and "lr" in groups[0]:
            return float(groups[0]["lr"])
        lr = self.infos.get("learning_rate")
        return None if lr is None else float(lr)

    @property
    def ingredients(self) -> list[str]:
        """The checkpoints a weight average was made of (empty if it is not an average)."""
        return list(self.infos.get("averaged_from") or [])

    def check_obs_dims(self, obs_dims: dict[str, int]) -> None:
        """Raise if an observation group that both know has another size in `obs_dims` (the env's)."""
        saved = self.obs_dims
        for group, dim in obs_dims.items():
            if group in saved and saved[group] != int(dim):
                raise CheckpointError(f"observation group '{group}' has size {dim} in this config but "
                                      f"{saved[group]} in checkpoint '{self.path}'; use the config the checkpoint "
                                      f"was trained with")

    def with_infos(self, **updates) -> dict:
        """A copy of the raw dict with infos updated (keys of the schema only), for re-saving."""
        unknown = sorted(set(updates) - set(INFO_KEYS))
        if unknown:
            raise ValueError(f"unknown checkpoint info keys {unknown}; the schema has {sorted(INFO_KEYS)}")
        return {**self.data, "infos": {**self.infos, **updates}}


def save_checkpoint(obj: dict, path: str | Path) -> None:
    """torch.save atomically: a crash never leaves half a checkpoint."""
    write_atomic(path, lambda f: torch.save(obj, f))


def remove_partial_writes(run_dir: str | Path) -> list[Path]:
    """Delete the temporaries of `save_checkpoint` that a killed process left in `run_dir`."""
    return _remove_partial(run_dir, "*.pt*.tmp")


def checkpoint_iteration(path: str | Path) -> int | None:
    """The iteration in a run folder's model_<iteration>.pt file name (None for any other name)."""
    m = re.fullmatch(r"model_(\d+)\.pt", Path(path).name)
    return int(m.group(1)) if m else None


def run_checkpoints(run_dir: str | Path, upto: int | None = None) -> list[Path]:
    """The run folder's model_<iteration>.pt files in iteration order, those after iteration `upto` left out."""
    found = sorted((it, p) for p in Path(run_dir).glob("model_*.pt") if (it := checkpoint_iteration(p)) is not None)
    return [p for it, p in found if upto is None or it <= upto]


def latest_checkpoint(run_dir: str | Path) -> Path:
    """The model_<iteration>.pt with the highest iteration in a run folder."""
    found = run_checkpoints(run_dir)
    if not found:
        raise CheckpointError(f"no checkpoint model_<iteration>.pt in '{run_dir}' to resume from")
    return found[-1]
