"""Reward terms: small pure functions of a `RewardContext`, weighted from YAML, logged per term.

Each term returns an (N,) array; `RewardTerms` multiplies by weight × policy dt and sums. Positive
weights reward, negative weights penalise. Lee et al. 2020's terms (docs/design.md §5.3) adapted to (vx, vy, ωz)
commands.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Callable

import numpy as np

from legged_lbc.config import ConfigError
from legged_lbc.env_config import RewardConfig
from legged_lbc.sim.state import RobotState


@dataclass
class RewardContext:
    """What reward terms may read."""

    state: RobotState
    commands: np.ndarray          # (N, 3)
    actions: np.ndarray           # (N, A) this step
    last_actions: np.ndarray      # (N, A)
    last_last_actions: np.ndarray  # (N, A)
    foot_clearance: np.ndarray    # (N, 4) foot height above the highest terrain point of its scan
    swing: np.ndarray             # (N, 4) bool, FTG phase in swing
    command_is_zero: np.ndarray   # (N,) bool
    terminated: np.ndarray        # (N,) bool
    default_q: np.ndarray         # (12,)
    cfg: RewardConfig


def lin_vel_tracking(c: RewardContext) -> np.ndarray:
    """exp(−|v_xy − v*_xy|² / σ), base frame."""
    err = np.sum((c.commands[:, :2] - c.state.lin_vel_b[:, :2]) ** 2, axis=1)
    return np.exp(-err / c.cfg.tracking_sigma)


def ang_vel_tracking(c: RewardContext) -> np.ndarray:
    """exp(−(ω_z − ω*_z)² / σ)."""
    return np.exp(-((c.commands[:, 2] - c.state.ang_vel_b[:, 2]) ** 2) / c.cfg.tracking_sigma)


def lin_vel_z(c: RewardContext) -> np.ndarray:
    """Vertical base velocity squared."""
    return c.state.lin_vel_b[:, 2] ** 2


def ang_vel_xy(c: RewardContext) -> np.ndarray:
    """Roll and pitch rates squared."""
    return np.sum(c.state.ang_vel_b[:, :2] ** 2, axis=1)


def orientation(c: RewardContext) -> np.ndarray:
    """Tilt: horizontal components of gravity in the base frame, squared."""
    return np.sum(c.state.gravity_b[:, :2] ** 2, axis=1)


def torques(c: RewardContext) -> np.ndarray:
    """Joint torques squared."""
    return np.sum(c.state.torque ** 2, axis=1)


def joint_vel(c: RewardContext) -> np.ndarray:
    """Joint velocities squared."""
    return np.sum(c.state.qd ** 2, axis=1)


def action_rate(c: RewardContext) -> np.ndarray:
    """First difference of actions squared."""
    return np.sum((c.actions - c.last_actions) ** 2, axis=1)


def action_smoothness(c: RewardContext) -> np.ndarray:
    """Second difference of actions squared (the paper's target smoothness)."""
    return np.sum((c.actions - 2 * c.last_actions + c.last_last_actions) ** 2, axis=1)


def foot_clearance(c: RewardContext) -> np.ndarray:
    """Share of swing feet at least `foot_clearance_height` above the terrain around them."""
    ok = (c.foot_clearance > c.cfg.foot_clearance_height) & c.swing
    return ok.sum(axis=1) / np.maximum(c.swing.sum(axis=1), 1)


def body_collision(c: RewardContext) -> np.ndarray:
    """Number of thigh and shank links touching the ground."""
    return c.state.thigh_contact.sum(axis=1) + c.state.shank_contact.sum(axis=1)


def stand_still(c: RewardContext) -> np.ndarray:
    """Joint deviation from the default pose while the command is zero."""
    return np.sum(np.abs(c.state.q - c.default_q), axis=1) * c.command_is_zero


def termination(c: RewardContext) -> np.ndarray:
    """1 on a terminal step (fall), 0 otherwise; timeouts are not terminations."""
    return c.terminated.astype(np.float64)


REWARD_TERMS: dict[str, Callable[[RewardContext], np.ndarray]] = {
    f.__name__: f for f in (lin_vel_tracking, ang_vel_tracking, lin_vel_z, ang_vel_xy, orientation, torques,
                            joint_vel, action_rate, action_smoothness, foot_clearance, body_collision,
                            stand_still, termination)
}


class RewardTerms:
    """Weighted sum of the configured terms; keeps per-term values for logging."""

    def __init__(self, cfg: RewardConfig, dt: float) -> None:
        for name in cfg.weights:
            if name not in REWARD_TERMS:
                close = difflib.get_close_matches(name, list(REWARD_TERMS), n=1, cutoff=0.0)
                raise ConfigError(f"unknown reward term 'rewards.weights.{name}'; did you mean '{close[0]}'? "
                                  f"valid terms: {sorted(REWARD_TERMS)}")
        self.weights = {k: v for k, v in cfg.weights.items() if v != 0.0}
        self.dt = dt

    def compute(self, ctx: RewardContext) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Return the total reward (N,) and each weighted term (N,)."""
        terms = {name: w * self.dt * REWARD_TERMS[name](ctx) for name, w in self.weights.items()}
        total = np.sum(list(terms.values()), axis=0) if terms else np.zeros(ctx.commands.shape[0])
        return total, terms
