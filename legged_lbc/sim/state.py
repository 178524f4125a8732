"""The batched robot state read off the simulator once per policy step, in the frames the rest needs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from legged_lbc.sim.math3d import quat_to_matrix, rotate_inverse

if TYPE_CHECKING:   # numpy-only at run time: the deploy runner fills a RobotState from sensor readings
    from legged_lbc.sim.batched import BatchedSim
    from legged_lbc.sim.robot import Robot


def _per_leg(flags: np.ndarray, legs: np.ndarray) -> np.ndarray:
    """(N, K) geom contact flags with a leg index per geom → (N, 4) any-contact per leg."""
    one_hot = np.zeros((legs.shape[0], 4))
    one_hot[np.arange(legs.shape[0]), legs] = 1.0
    return (flags @ one_hot) > 0


@dataclass
class RobotState:
    """Everything observations, rewards and terminations read; arrays are batched over envs."""

    base_pos: np.ndarray        # (N, 3) world
    base_quat: np.ndarray       # (N, 4) wxyz
    base_rot: np.ndarray        # (N, 3, 3) body → world
    lin_vel_w: np.ndarray       # (N, 3)
    lin_vel_b: np.ndarray       # (N, 3) base frame
    ang_vel_b: np.ndarray       # (N, 3) base frame
    gravity_b: np.ndarray       # (N, 3) unit gravity in the base frame
    q: np.ndarray               # (N, 12) canonical joint order
    qd: np.ndarray              # (N, 12)
    torque: np.ndarray          # (N, 12) applied in the last physics step
    foot_force_w: np.ndarray    # (N, 4, 3) ground reaction on each foot, world frame
    foot_contact: np.ndarray    # (N, 4) bool
    thigh_contact: np.ndarray   # (N, 4) bool
    shank_contact: np.ndarray   # (N, 4) bool
    base_contact: np.ndarray    # (N,) bool

    @staticmethod
    def proprioception(qpos: np.ndarray, qvel: np.ndarray, robot: Robot) -> dict[str, np.ndarray]:
        """The fields a robot measures itself (orientation, base velocities, joints) from (N, nq) / (N, nv) rows."""
        quat = qpos[:, 3:7]
        quat = quat / np.sqrt((quat * quat).sum(axis=1, keepdims=True)).clip(1e-9)
        rot = quat_to_matrix(quat)
        lin_vel_w = qvel[:, :3].copy()
        return {"base_quat": quat, "base_rot": rot, "lin_vel_w": lin_vel_w, "lin_vel_b": rotate_inverse(rot, lin_vel_w),
                "ang_vel_b": qvel[:, 3:6].copy(), "gravity_b": -rot[:, 2, :],    # Rᵀ (0, 0, -1)
                "q": qpos[:, robot.qpos_idx], "qd": qvel[:, robot.qvel_idx]}

    @classmethod
    def from_sim(cls, sim: BatchedSim, robot: Robot) -> "RobotState":
        qpos, qvel, sens = sim.qpos, sim.qvel, sim.sensordata
        n = qpos.shape[0]
        fa = robot.foot_force_adr
        force = -sens[:, fa[:, None] + np.arange(1, 4)]  # sensor reports the force the foot exerts
        adr = robot.body_contact_adr
        return cls(
            base_pos=qpos[:, :3].copy(), **cls.proprioception(qpos, qvel, robot),
            torque=sim.actuator_force[:, robot.ctrl_idx].copy(),
            foot_force_w=force, foot_contact=sens[:, fa] > 0,
            thigh_contact=_per_leg(sens[:, adr["thigh"]], adr["thigh_leg"]) if adr["thigh"].size else np.zeros((n, 4), bool),
            shank_contact=_per_leg(sens[:, adr["shank"]], adr["shank_leg"]) if adr["shank"].size else np.zeros((n, 4), bool),
            base_contact=(sens[:, adr["base"]] > 0).any(axis=1) if adr["base"].size else np.zeros(n, bool),
        )
