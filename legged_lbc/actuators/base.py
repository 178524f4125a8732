"""The actuator interface and its factory."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError


class Actuator(Protocol):
    """Maps joint targets and measured joint state to torques, vectorized over (num_envs, num_joints)."""

    def reset(self, env_ids: np.ndarray) -> None:
        """Clear internal state (histories, hidden states) of the given environments."""

    def compute_torque(self, q_target: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Return torques (num_envs, num_joints) for one physics step; inputs are (num_envs, num_joints)."""


@dataclass
class ActuatorConfig:
    """Which actuator model drives the joints."""

    type: str = "pd"
    """pd | sea | net | reference_mlp | reference_lstm"""
    path: str = ""
    """Network file for net / reference_mlp / reference_lstm (SEA parameter YAML for sea); a relative path that
    does not exist from the working directory is read from the repository root, so the shipped configs'
    `export/...` paths work from anywhere."""
    native: bool = True
    """Evaluate the actuator inside MuJoCo's physics step, run by the physics threads: pd as MuJoCo position
    servos, net as a compiled C callback. False (or net without a C compiler): in numpy between physics steps
    (same torques, up to float32 rounding for the net)."""
    pd_blend_iterations: int = 0
    """A drive curriculum for fine-tuning a policy trained on ideal PD onto this model: the torque is
    (1 - w) model + w PD, with the PD share w falling linearly from 1 at training iteration 0 to 0 at this
    iteration (docs/design.md §6); 0: off, the model alone. Evaluation and export always use the model alone."""

    def validate(self) -> None:
        valid = ("pd", "sea", "net", "reference_mlp", "reference_lstm")
        if self.type not in valid:
            raise ConfigError(f"actuator.type '{self.type}' is unknown; valid types: {list(valid)}")
        if not isinstance(self.pd_blend_iterations, int) or self.pd_blend_iterations < 0:
            raise ConfigError(f"actuator.pd_blend_iterations must be an integer >= 0 (0: off), got "
                              f"{self.pd_blend_iterations!r}")
        if self.pd_blend_iterations and self.type == "pd":
            raise ConfigError("actuator.pd_blend_iterations blends ideal PD into another actuator model; with "
                              "actuator.type=pd set it to 0")

    def pd_weight(self, iteration: int) -> float:
        """The ideal PD share of the torque at training iteration `iteration` (0 when the blend is off)."""
        if self.pd_blend_iterations <= 0:
            return 0.0
        return max(0.0, 1.0 - iteration / self.pd_blend_iterations)


def resolve_path(path: str) -> str:
    """`path` if it exists or is absolute or empty, else the same relative path under the repository root."""
    if not path or Path(path).is_absolute() or Path(path).exists():
        return path
    return str(REPO_ROOT / path)


def make_actuator(cfg: ActuatorConfig, num_envs: int, num_joints: int, dt: float,
                  kp: np.ndarray, kd: np.ndarray, effort_limit: np.ndarray) -> Actuator:
    """Build the actuator named by `cfg.type`.

    sea: the analytic series-elastic drive with SEAConfig defaults, or the SEAConfig YAML at `cfg.path`;
    net: a net saved by scripts/train_actuator.py; reference_mlp / reference_lstm: the real-data nets
    (reference_lstm is TorchScript, i.e. code: only trusted files).
    """
    from legged_lbc.actuators.pd import PDActuator

    cfg.validate()
    path = resolve_path(cfg.path)
    if cfg.type == "pd":
        return PDActuator(kp, kd, effort_limit)
    if cfg.type == "sea":
        from legged_lbc.actuators.sea import SEAActuator, SEAConfig
        from legged_lbc.config import load_config

        sea_cfg = load_config(SEAConfig, path) if path else SEAConfig()
        try:
            return SEAActuator(num_envs, num_joints, dt, kp, kd, effort_limit, sea_cfg)
        except ValueError as exc:
            raise ConfigError(f"actuator (sea): {exc}") from None
    if not cfg.path:
        raise ConfigError(f"actuator.type '{cfg.type}' needs actuator.path (the network file)")
    if cfg.type == "net":
        from legged_lbc.actuators.network import NetActuator, load_actuator_net

        try:
            net = load_actuator_net(path)
            if cfg.native:
                from legged_lbc.actuators.native_net import NativeNetActuator, NativeUnavailable

                try:
                    return NativeNetActuator(net, num_envs, num_joints, dt, effort_limit, pd_gains=(kp, kd))
                except NativeUnavailable as exc:
                    warnings.warn(f"actuator net runs in numpy (slower): {exc}", stacklevel=2)
            return NetActuator(net, num_envs, num_joints, dt, effort_limit)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"actuator.path: {exc}") from None
    from legged_lbc.actuators.reference import load_reference_lstm, load_reference_mlp

    if cfg.type == "reference_mlp":
        return load_reference_mlp(path, num_envs, num_joints, dt, effort_limit)
    return load_reference_lstm(path, num_envs, num_joints, effort_limit)
