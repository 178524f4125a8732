"""What a `--policy` names, and its evaluation: a training checkpoint (`.pt`, teacher or student) in the training
env, an exported `.onnx` file through the torch-free deploy runner in our own model (`eval/sim2sim.py`, nominal
dynamics: the runner adds no noise and randomizes nothing), or `ftg`, the floor row: the motion primitives alone
(zero residuals and frequency offsets) in the rough teacher's env (`configs/teacher_rough.yaml`)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.eval.evaluation import PUSH_DURATION_S, EvalResult, evaluate_checkpoint

FTG = "ftg"
"""The policy name of the floor row: FTG + IK with zero policy output."""
FTG_CONFIG = REPO_ROOT / "configs/teacher_rough.yaml"
"""The env the `ftg` row runs in: the rough teacher's (its actuator net, FTG settings and randomization)."""
CHECKPOINT, ONNX = "checkpoint", "onnx"
ACCEPTED = "a training checkpoint (.pt), an exported policy (.onnx) or 'ftg' (the motion primitives alone)"


def policy_kind(name: str | Path) -> str:
    """'checkpoint', 'onnx' or 'ftg'; a file of another kind, or a missing one, is refused naming what is accepted."""
    text = str(name)
    if text == FTG:
        return FTG
    path = Path(text)
    if not path.is_file():
        raise ConfigError(f"policy '{text}' does not exist; --policy takes {ACCEPTED}")
    if path.suffix == ".onnx":
        return ONNX
    if path.suffix == ".pt":
        return CHECKPOINT
    raise ConfigError(f"policy '{text}' is a '{path.suffix or 'suffix-less'}' file; --policy takes {ACCEPTED}")


def policy_env_config(name: str | Path, overrides: list[str] | None = None) -> EnvConfig | None:
    """The env a policy runs in: a checkpoint's own training env, the rough teacher's env for `ftg`, None for an
    `.onnx` file (its metadata holds its contract; overrides do not apply to it)."""
    kind = policy_kind(name)
    if kind == ONNX:
        if overrides:
            raise ConfigError(f"'{name}' is an exported policy: env overrides {overrides} do not apply to it "
                              f"(evaluate its .pt checkpoint to change the env)")
        return None
    if kind == FTG:
        from legged_lbc.config import load_config
        from legged_lbc.learning.training import TrainConfig

        return load_config(TrainConfig, FTG_CONFIG, overrides).env
    from legged_lbc.learning.policy import checkpoint_train_config

    return checkpoint_train_config(name, overrides).env


def zero_policy(env: LeggedEnv) -> Callable:
    """The `ftg` policy: every action zero (no residuals, the FTG's base frequency)."""
    zeros = torch.zeros(env.num_envs, env.num_actions)
    return lambda obs: zeros


def evaluate_policy(name: str | Path, base: EnvConfig | None, episodes: int, seconds: float, seed: int,
                    terrain: str | None = None, command: tuple[float, float, float] | None = None, push: float = 0.0,
                    hold_heading: bool = True, nominal: bool = False,
                    adjust: Callable[[EnvConfig], None] | None = None,
                    push_duration_s: float = PUSH_DURATION_S) -> EvalResult:
    """`evaluate` any policy kind on fresh episodes; `base` is `policy_env_config(name)`. `.onnx` files run with
    nominal dynamics whatever `nominal` says (the result says `nominal: True`) and take no `adjust`."""
    kind = policy_kind(name)
    if kind == ONNX:
        if adjust is not None:
            raise ConfigError(f"'{name}': an exported policy runs in the deploy runner's nominal world; this "
                              f"evaluation changes the env (friction, payload, noise, latency or drive)")
        from legged_lbc.eval.sim2sim import OURS, run_sim2sim

        r = run_sim2sim(name, OURS, terrain or "flat", episodes, seconds, seed, command, hold_heading=hold_heading,
                        push=push, push_duration_s=push_duration_s)
        out = EvalResult(**{k: v for k, v in vars(r).items() if k != "model"})
        out.nominal = True
        return out
    return evaluate_checkpoint(name, base, episodes, seconds, seed, terrain, command, push, hold_heading, nominal,
                               adjust, push_duration_s, make_policy=zero_policy if kind == FTG else None)


def check_policies(names: list[str], overrides: list[str] | None = None) -> list[EnvConfig | None]:
    """Every policy's env (bad names, kinds and checkpoints fail here, before any simulation)."""
    return [policy_env_config(n, overrides) for n in names]

