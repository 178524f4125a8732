"""Load a trained checkpoint as a deterministic policy, and the config of the env it was trained for."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch
from rsl_rl.utils import resolve_class
from tensordict import TensorDict

from legged_lbc.config import load_config
from legged_lbc.learning.checkpoint import STUDENT, Checkpoint, CheckpointError

Policy = Callable[[TensorDict], torch.Tensor]


def checkpoint_train_config(path: str | Path, overrides: list[str] | None = None):
    """The training config a checkpoint was made with (stored inside it; a TrainConfig for a teacher, a
    StudentTrainConfig for a student), with optional overrides. Its `.env` builds the env the policy runs in."""
    from legged_lbc.learning.student_training import StudentTrainConfig
    from legged_lbc.learning.training import TrainConfig

    ckpt = Checkpoint.load(path)
    cls = StudentTrainConfig if ckpt.kind == STUDENT else TrainConfig
    return load_config(cls, data=ckpt.config, overrides=overrides)


def load_policy(path: str | Path, env) -> Policy:
    """A deterministic policy for `env` from a teacher or student checkpoint, loaded weights-only."""
    ckpt = Checkpoint.load(path)
    if ckpt.kind == STUDENT:
        return _load_student(ckpt, env)
    return _load_teacher(ckpt, env)


def _load_teacher(ckpt: Checkpoint, env) -> Policy:
    from legged_lbc.learning.training import TrainConfig, rsl_rl_config

    path = ckpt.path
    obs = env.get_observations()
    ckpt.check_obs_dims({k: int(v.shape[-1]) for k, v in obs.items()})
    rl_cfg = rsl_rl_config(load_config(TrainConfig, data=ckpt.config))
    actor_class, actor_cfg = resolve_class(rl_cfg["actor"])
    actor = actor_class(obs, rl_cfg["obs_groups"], "actor", env.num_actions, **actor_cfg)
    try:
        actor.load_state_dict(ckpt.weights)
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint '{path}' does not match the teacher model: {exc}") from exc
    actor.eval()

    def policy(o: TensorDict) -> torch.Tensor:
        with torch.inference_mode():
            return actor(o)

    policy.model = actor  # type: ignore[attr-defined]
    return policy


def _load_student(ckpt: Checkpoint, env) -> Policy:
    """The student, run streaming: before each call, envs whose episode just started (episode length 0) get
    their window re-padded from their first frame."""
    from legged_lbc.learning.models.student import StudentModel
    from legged_lbc.learning.student_training import StudentTrainConfig, rsl_rl_student_config

    obs = env.get_observations()
    if "student" not in obs.keys():
        raise CheckpointError(f"checkpoint '{ckpt.path}' holds a student, but this env has no student group; build "
                              f"the env from the student's config (checkpoint_train_config) or set env.student_history")
    ckpt.check_obs_dims({k: int(v.shape[-1]) for k, v in obs.items()})
    rl_cfg = rsl_rl_student_config(load_config(StudentTrainConfig, data=ckpt.config), with_teacher=False)
    _, student_cfg = resolve_class(rl_cfg["student"])
    model = StudentModel(obs, rl_cfg["obs_groups"], "student", env.num_actions, **student_cfg)
    try:
        model.load_state_dict(ckpt.weights)
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint '{ckpt.path}' does not match the student model: {exc}") from exc
    model.eval()

    def policy(o: TensorDict) -> torch.Tensor:
        with torch.inference_mode():
            model.reset(env.episode_length_buf == 0)
            return model(o)

    policy.model = model  # type: ignore[attr-defined]
    return policy
