"""Load a trained checkpoint as a deterministic policy, and the config of the env it was trained for."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable

import torch
from rsl_rl.utils import resolve_class
from tensordict import TensorDict

from legged_lbc.config import load_config
from legged_lbc.learning.checkpoint import STUDENT, Checkpoint, CheckpointError

if TYPE_CHECKING:
    from legged_lbc.env import LeggedEnv
    from legged_lbc.learning.student_training import StudentTrainConfig
    from legged_lbc.learning.training import TrainConfig

Policy = Callable[[TensorDict], torch.Tensor]


def checkpoint_train_config(path: str | Path, overrides: list[str] | None = None) -> TrainConfig | StudentTrainConfig:
    """The training config a checkpoint was made with (stored inside it; a TrainConfig for a teacher, a
    StudentTrainConfig for a student), with optional overrides. Its `.env` builds the env the policy runs in."""
    from legged_lbc.learning.student_training import StudentTrainConfig
    from legged_lbc.learning.training import TrainConfig

    ckpt = Checkpoint.load(path)
    cls = StudentTrainConfig if ckpt.kind == STUDENT else TrainConfig
    return load_config(cls, data=ckpt.config, overrides=overrides)


def load_policy(path: str | Path, env: LeggedEnv) -> Policy:
    """A deterministic policy for `env` from a teacher or student checkpoint, loaded weights-only. A student runs
    streaming: before each call, envs whose episode just started (episode length 0) get their window re-padded
    from their first frame."""
    from legged_lbc.learning.models.student import StudentModel
    from legged_lbc.learning.student_training import StudentTrainConfig, rsl_rl_student_config
    from legged_lbc.learning.training import TrainConfig, rsl_rl_config

    ckpt = Checkpoint.load(path)
    obs = env.get_observations()
    if ckpt.kind == STUDENT and "student" not in obs.keys():
        raise CheckpointError(f"checkpoint '{path}' holds a student, but this env has no student group; build "
                              f"the env from the student's config (checkpoint_train_config) or set env.student_history")
    ckpt.check_obs_dims({k: int(v.shape[-1]) for k, v in obs.items()})
    if ckpt.kind == STUDENT:
        rl_cfg = rsl_rl_student_config(load_config(StudentTrainConfig, data=ckpt.config), with_teacher=False)
        _, model_cfg = resolve_class(rl_cfg["student"])
        model = StudentModel(obs, rl_cfg["obs_groups"], "student", env.num_actions, **model_cfg)
    else:
        rl_cfg = rsl_rl_config(load_config(TrainConfig, data=ckpt.config))
        actor_class, model_cfg = resolve_class(rl_cfg["actor"])
        model = actor_class(obs, rl_cfg["obs_groups"], "actor", env.num_actions, **model_cfg)
    try:
        model.load_state_dict(ckpt.weights)
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint '{path}' does not match the {ckpt.kind} model: {exc}") from exc
    model.eval()

    def policy(o: TensorDict) -> torch.Tensor:
        with torch.inference_mode():
            if ckpt.kind == STUDENT:
                model.reset(env.episode_length_buf == 0)
            return model(o)

    policy.model = model  # type: ignore[attr-defined]
    return policy
