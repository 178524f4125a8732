"""Velocity commands (vx, vy, ωz): sampled per env, resampled during episodes, a share exactly zero."""

from __future__ import annotations

import numpy as np

from legged_lbc.env_config import CommandConfig
from legged_lbc.mdp.env_random import EnvRandom


class CommandSampler:
    """Holds `commands` (N, 3) and resamples each env's command when its timer runs out."""

    def __init__(self, cfg: CommandConfig, num_envs: int, dt: float, rng: EnvRandom) -> None:
        self.cfg, self.dt, self.rng = cfg, dt, rng
        self.commands = np.zeros((num_envs, 3))
        """(N, 3) what the policy is told: `drawn`, with ωz of the `steers` envs steering to `heading`."""
        self.drawn = np.zeros((num_envs, 3))
        """(N, 3) the commands as drawn; they change only when a command is resampled."""
        self.time_left = np.zeros(num_envs)
        self.fixed: np.ndarray | None = None
        """If set (3,), every env gets this command (evaluation, play)."""
        self.forward_only: np.ndarray | None = None
        """If set (N,) bool, those envs' commands walk forward (vx >= 0) and their ωz holds `heading`."""
        self.steers = np.zeros(num_envs, dtype=bool)
        """(N,) envs whose ωz steers to `heading`: the forward-only ones, a `heading_prob` share of the others
        (legged_gym's heading commands) and, set by the evaluation, envs told to walk straight."""
        self.heading = np.zeros(num_envs)
        """(N,) world yaw the steering envs keep (forward-only: the tile's forward direction, set at reset)."""

    def resample(self, env_ids: np.ndarray) -> None:
        """Draw new commands and timers for `env_ids`."""
        env_ids = np.asarray(env_ids, dtype=np.int64)
        n = len(env_ids)
        if n == 0:
            return
        lo, hi = self.cfg.resample_time_s
        self.time_left[env_ids] = self.rng.uniform(env_ids, lo, hi)
        forward = np.zeros(n, dtype=bool) if self.forward_only is None else self.forward_only[env_ids]
        if self.fixed is not None:
            self.commands[env_ids] = self.drawn[env_ids] = self.fixed
            self.steers[env_ids] |= forward
            return
        ranges = np.array([self.cfg.lin_vel_x, self.cfg.lin_vel_y, self.cfg.ang_vel_z])
        cmd = self.rng.uniform(env_ids, ranges[:, 0], ranges[:, 1], (3,))
        cmd[self.rng.random(env_ids) < self.cfg.zero_prob] = 0.0
        cmd[forward, 0] = np.abs(cmd[forward, 0])
        cmd[forward, 2] = 0.0
        to_heading = ~forward & (self.rng.random(env_ids) < self.cfg.heading_prob)
        self.heading[env_ids[to_heading]] = self.rng.uniform(env_ids[to_heading], -np.pi, np.pi)
        self.steers[env_ids] = forward | to_heading
        self.commands[env_ids] = self.drawn[env_ids] = cmd

    def step(self, yaw: np.ndarray | None = None) -> np.ndarray:
        """Advance timers by one policy step; resample expired ones; with the base `yaw` (N,), steer the
        steering envs to their heading. Returns the (N,) mask of resampled envs."""
        self.time_left -= self.dt
        changed = self.time_left <= 0
        self.resample(np.flatnonzero(changed))
        if yaw is not None:
            self.hold_heading(yaw)
        return changed

    def steer_all(self, yaw: np.ndarray | None) -> None:
        """Evaluation with a fixed command: with the base `yaw` (N,) every env keeps that heading (walks straight);
        with None only the forward-only envs steer (to their tile heading), as in training."""
        if yaw is None:
            self.steers[:] = False if self.forward_only is None else self.forward_only
            return
        self.steers[:] = True
        self.heading[:] = yaw
        self.hold_heading(yaw)

    def hold_heading(self, yaw: np.ndarray) -> None:
        """ωz of the steering envs with a nonzero command = heading_gain × (heading − yaw), wrapped and clipped."""
        steer = self.steers & self.drawn.any(axis=1)
        error = np.angle(np.exp(1j * (self.heading[steer] - yaw[steer])))
        lo, hi = self.cfg.ang_vel_z
        self.commands[steer, 2] = np.clip(self.cfg.heading_gain * error, lo, hi)

    @property
    def is_zero(self) -> np.ndarray:
        """(N,) True where the command is exactly zero."""
        return ~self.commands.any(axis=1)


def tracking_errors(lin_vel_b: np.ndarray, ang_vel_b: np.ndarray, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) |v_xy − v*_xy| (m/s) and |ω_z − ω*_z| (rad/s), base frame: the tracking metrics."""
    return np.linalg.norm(lin_vel_b[:, :2] - commands[:, :2], axis=1), np.abs(ang_vel_b[:, 2] - commands[:, 2])
