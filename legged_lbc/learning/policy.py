"""Load a trained checkpoint as a deterministic policy, and the config of the env it was trained for."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch
from rsl_rl.utils import resolve_class
from tensordict import TensorDict

from legged_lbc.config import load_config
from legged_lbc.learning.checkpoint import TEACHER, Checkpoint, CheckpointError

Policy = Callable[[TensorDict], torch.Tensor]


def checkpoint_train_config(path: str | Path, overrides: list[str] | None = None):
    """The TrainConfig a checkpoint was trained with (stored inside it), with optional overrides."""
    from legged_lbc.learning.training import TrainConfig

    return load_config(TrainConfig, data=Checkpoint.load(path).config, overrides=overrides)


def load_policy(path: str | Path, env) -> Policy:
    """A deterministic (mean-action) teacher policy for `env` from a checkpoint, loaded weights-only."""
    from legged_lbc.learning.training import TrainConfig, rsl_rl_config

    ckpt = Checkpoint.load(path).require_kind(TEACHER)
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
