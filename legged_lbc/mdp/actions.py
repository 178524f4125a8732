"""Policy action → joint targets: the motion-primitive action space (FTG + foot residuals + IK) and
the joint-space alternatives."""

from __future__ import annotations

import numpy as np

from typing import TYPE_CHECKING

from legged_lbc.mdp.env_random import EnvRandom
from legged_lbc.mdp.ftg import FootTrajectoryGenerator, foot_targets_base, stride_offset
from legged_lbc.sim.kinematics import LegKinematics
from legged_lbc.sim.legs import FTG_ACTIONS_PER_LEG, LEGS, NUM_JOINTS

if TYPE_CHECKING:   # numpy-only at run time: the deploy runner uses this stage without MuJoCo
    from legged_lbc.env_config import ActionConfig
    from legged_lbc.sim.robot import Robot


class ActionStage:
    """Turns actions into joint targets; owns the foot trajectory generator's state."""

    def __init__(self, cfg: ActionConfig, kin: LegKinematics, default_q: np.ndarray, joint_range: np.ndarray,
                 num_envs: int, dt: float) -> None:
        """`kin`: the legs' kinematics; `default_q` (joints,) and `joint_range` (joints, 2) in canonical order."""
        self.cfg = cfg
        self.kin = kin
        self.ftg = FootTrajectoryGenerator(num_envs, cfg.ftg, dt)
        self.default_q = np.asarray(default_q, dtype=np.float64)
        self.lower, self.upper = np.asarray(joint_range)[:, 0], np.asarray(joint_range)[:, 1]
        self.nominal_foot = self.kin.nominal_foot_pos()
        """(4, 3) foot positions in the base frame at the default pose."""
        self.nominal_rel_hip = self.nominal_foot - self.kin.hip_pos
        self.num_actions = NUM_JOINTS if cfg.type == "joint_target" else len(LEGS) * FTG_ACTIONS_PER_LEG
        self.foot_targets = np.broadcast_to(self.nominal_foot, (num_envs, 4, 3)).copy()
        """(N, 4, 3) foot targets in the base frame of the last step (FTG types)."""

    @classmethod
    def from_robot(cls, cfg: ActionConfig, robot: Robot, num_envs: int, dt: float) -> "ActionStage":
        return cls(cfg, LegKinematics.from_robot(robot), robot.default_joint_pos, robot.joint_range, num_envs, dt)

    def clip(self, actions: np.ndarray) -> np.ndarray:
        """Actions clipped to ±`clip`: what `joint_targets` takes, and what the observations show as last action."""
        return np.clip(actions, -self.cfg.clip, self.cfg.clip)

    def reset(self, env_ids: np.ndarray, rng: EnvRandom) -> None:
        self.ftg.reset(env_ids, rng)
        self.foot_targets[env_ids] = self.nominal_foot

    def joint_targets(self, actions: np.ndarray, base_quat: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """(N, A) clipped actions (`clip`) and (N, 3) commands → (N, 12) joint position targets, canonical order."""
        a = actions
        command_is_zero = ~commands.any(axis=1)
        if self.cfg.type == "joint_target":
            self.ftg.step(np.zeros((a.shape[0], 4)), command_is_zero)
            return np.clip(self.default_q + self.cfg.joint_scale * a, self.lower, self.upper)
        f = self.cfg.ftg
        dz = self.ftg.step(f.frequency_scale * a[:, :4], command_is_zero)
        if self.cfg.type == "ftg":
            scale = np.array([f.residual_scale_xy, f.residual_scale_xy, f.residual_scale_z])
            residuals = a[:, 4:].reshape(-1, 4, 3) * scale
        else:
            residuals = np.zeros((a.shape[0], 4, 3))
        if f.stride_from_command:
            hip_xy = self.nominal_foot[:, :2]  # (4, 2): v_hip = v + ω × r
            hip_vel = commands[:, None, :2] + commands[:, 2, None, None] * np.stack([-hip_xy[:, 1], hip_xy[:, 0]], -1)
            residuals[..., :2] += stride_offset(self.ftg.phase, self.ftg.frequencies(), hip_vel, f.max_stride)
        self.foot_targets = foot_targets_base(self.kin.hip_pos, self.nominal_rel_hip, dz, residuals, base_quat)
        q = self.kin.inverse(self.foot_targets)
        if self.cfg.type == "ftg_joint_residual":
            q = q + self.cfg.joint_scale * a[:, 4:]
        return np.clip(q, self.lower, self.upper)
