"""Fine-tuning in the target world: the deployed student keeps learning with only what a robot has.

Two worlds, chosen by `target.mjcf`:
- our model with a drive it was not trained on (`EstimateRewardEnv`; e.g.
  `env.actuator.type=reference_lstm env.actuator.path=../shared/reference/actuators/anydrive_v3_lstm.pt`);
- another MuJoCo model of the robot (`target.mjcf`: an MJCF file, e.g. MuJoCo Menagerie's ANYmal C; `mjcf_world.py`
  `MjcfWorldEnv`): its own bodies, inertias, joint damping, contacts and timestep, with the policy's actuator model
  on its joints, our base frame and canonical joint order read from its state, our terrain tiles.
In both:
- rewards read the state estimate (the sensed, delayed state with the observation noise of the base velocity and
  orientation terms), joint torques and the actions; reward terms that need the terrain or contact forces
  (`foot_clearance`, `body_collision`) are refused;
- the critic is a `StudentModel` on the student's own history (no privileged group, no teacher); it starts from
  the actor's normalization and encoder, with a fresh value head;
- the budget is robot time: the sum over all simulated robots (envs × ranks × steps × policy dt)."""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from legged_lbc.config import ConfigError
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.mdp.env_random import STREAM_ESTIMATE, EnvRandom

ROBOT_REWARDS = ("lin_vel_tracking", "ang_vel_tracking", "lin_vel_z", "ang_vel_xy", "orientation", "torques",
                 "joint_vel", "action_rate", "action_smoothness", "stand_still", "termination")
"""Reward terms a robot computes itself: state estimate (base velocity, orientation), joint encoders and torques,
its own actions, a detected fall."""

ESTIMATED = {"lin_vel": "lin_vel_b", "ang_vel": "ang_vel_b", "gravity": "gravity_b"}
"""Policy observation terms → the RobotState fields the rewards read from them."""


@dataclass
class TargetWorldConfig:
    enabled: bool = False
    """Fine-tune in the target world: robot-measurable rewards, a critic on the student's history, no teacher."""
    robot_time_s: float | None = None
    """Budget in robot time (sum over all simulated robots); sets max_iterations. None: max_iterations."""
    mjcf: str | None = None
    """Another MuJoCo model as the world: an MJCF file (relative to the repository root or absolute; 'ours': our own
    model through the same path); None: our model (the env's drive)."""
    critic_hidden_dims: list[int] = field(default_factory=lambda: [256, 128, 64])
    """The history critic's value head over [o_t, latent]."""

    def validate(self) -> None:
        if self.robot_time_s is not None and self.robot_time_s <= 0:
            raise ConfigError(f"target.robot_time_s (the robot-time budget) must be > 0, got {self.robot_time_s:g}")
        if self.mjcf and not self.enabled:
            raise ConfigError(f"target.mjcf '{self.mjcf}' is the target world's model: set target.enabled=true")


def check_robot_rewards(weights: dict[str, float]) -> None:
    """Refuse reward terms a robot cannot compute (one line naming them)."""
    bad = sorted(k for k, w in weights.items() if w and k not in ROBOT_REWARDS)
    if bad:
        raise ConfigError(f"target world: reward terms {bad} need the terrain or contact forces, which a robot does "
                          f"not measure; set their weights to 0 (env.rewards.weights.<term>=0); allowed: "
                          f"{list(ROBOT_REWARDS)}")


def check_world(env_cfg: EnvConfig, target: TargetWorldConfig) -> None:
    """Before building anything: the rewards are robot-measurable; another MJCF exists, has the policy's joints and
    steps the policy in whole physics steps (one-line `ConfigError`s)."""
    check_robot_rewards(env_cfg.rewards.weights)
    if target.mjcf:
        from legged_lbc.learning.mjcf_world import check_mjcf_world

        check_mjcf_world(env_cfg, target.mjcf)


def target_env_class(target: TargetWorldConfig) -> Callable[[EnvConfig], LeggedEnv]:
    """The env a run builds from its env config (`training.make_rank_env`): the student's env, the estimate-reward
    env in our model, or the world of another MJCF."""
    if not target.enabled:
        return LeggedEnv
    if not target.mjcf:
        return EstimateRewardEnv
    from legged_lbc.learning.mjcf_world import MjcfWorldEnv, resolve_mjcf

    return functools.partial(MjcfWorldEnv, mjcf=resolve_mjcf(target.mjcf))


def iterations_for(robot_time_s: float, num_steps: int, num_envs: int, world_size: int, dt: float) -> int:
    """Iterations that spend `robot_time_s` of robot time (rounded up)."""
    return max(1, math.ceil(robot_time_s / (num_steps * num_envs * world_size * dt)))


class EstimateRewardEnv(LeggedEnv):
    """LeggedEnv whose rewards read what the robot measures: the sensed state, with the observation noise of its
    base velocity and orientation (a noise stream of its own: the env's other random draws are unchanged)."""

    def __init__(self, cfg: EnvConfig, device: str = "cpu") -> None:
        check_robot_rewards(cfg.rewards.weights)
        self._estimate_rng = EnvRandom(cfg.seed, STREAM_ESTIMATE, cfg.num_envs)
        super().__init__(cfg, device)
        self._init_estimate_noise()

    def _init_estimate_noise(self) -> None:
        """The noise amplitudes of the estimated fields (the policy group's, if observation noise is on)."""
        noise = self.cfg.randomization.observation_noise
        self._estimate_noise = {}
        if noise.enabled:
            amp = self.obs_layout.noise_amplitude("policy", noise.scales)
            self._estimate_noise = {f: amp[self.obs_layout.slice("policy", t)] for t, f in ESTIMATED.items()}

    def _reward_context(self, terminated: np.ndarray):
        ctx = super()._reward_context(terminated)
        est = {f: getattr(self.sensed, f) + self._estimate_rng.uniform(None, -1.0, 1.0, (a.size,)) * a
               for f, a in self._estimate_noise.items()}
        return dataclasses.replace(ctx, state=dataclasses.replace(self.sensed, **est))


def history_critic_config(actor_cfg: dict, target: TargetWorldConfig) -> dict:
    """The rsl_rl model config of the critic on the student's history: the actor's encoder, a fresh value head."""
    cfg = {k: v for k, v in actor_cfg.items() if k != "distribution_cfg"}
    return {**cfg, "hidden_dims": list(target.critic_hidden_dims), "train_head": True}
