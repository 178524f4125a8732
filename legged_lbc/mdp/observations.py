"""Observation groups from the robot state, laid out by `observation_terms.ObservationLayout`; the short joint
histories of the policy group are kept here."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from legged_lbc.mdp.observation_terms import (JOINT_POS_ERROR_STEPS, JOINT_VEL_HISTORY_STEPS, SCAN_POINTS, SCAN_RADIUS,
                                              ObservationLayout)

if TYPE_CHECKING:   # numpy-only at run time: the deploy runner builds the policy group without MuJoCo
    from legged_lbc.sim.state import RobotState
    from legged_lbc.terrain.queries import TerrainQuery


class ObservationBuilder:
    """Builds the observation groups from the robot state; owns the short joint histories."""

    def __init__(self, num_envs: int, default_q: np.ndarray, layout: ObservationLayout) -> None:
        self.default_q = default_q
        self.layout = layout
        j = default_q.shape[0]
        self.pos_err_hist = np.zeros((num_envs, JOINT_POS_ERROR_STEPS, j))
        self.vel_hist = np.zeros((num_envs, JOINT_VEL_HISTORY_STEPS, j))
        self.last_qd = np.zeros((num_envs, j))

    def reset(self, env_ids: np.ndarray) -> None:
        self.pos_err_hist[env_ids] = 0.0
        self.vel_hist[env_ids] = 0.0
        self.last_qd[env_ids] = 0.0

    def update_history(self, q: np.ndarray, qd: np.ndarray, q_target: np.ndarray) -> None:
        """Shift the histories by one policy step (call once per step, before `compute`)."""
        self.vel_hist = np.concatenate([self.vel_hist[:, 1:], self.last_qd[:, None]], axis=1)
        self.last_qd = qd.copy()
        self.pos_err_hist = np.concatenate([self.pos_err_hist[:, 1:], (q_target - q)[:, None]], axis=1)

    @staticmethod
    def foot_scan(foot_pos_w: np.ndarray, terrain: TerrainQuery,
                  env_ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Foot height above the terrain at the scan points around each foot (N, 4 × 9), unclipped, and the
        terrain normals under the feet (N, 4 × 3); with `env_ids` (n,), `foot_pos_w` (n, 4, 3) of those envs."""
        from legged_lbc.terrain.queries import foot_scan_points

        n = foot_pos_w.shape[0]
        pts = foot_scan_points(foot_pos_w[:, :, :2], SCAN_RADIUS, SCAN_POINTS)  # (N, 4, 9, 2)
        sub = () if env_ids is None else (env_ids,)    # a query of all envs needs no env_ids support
        h = terrain.height_at(pts.reshape(n, -1, 2), *sub).reshape(n, foot_pos_w.shape[1], -1)
        normals = terrain.normal_at(foot_pos_w[:, :, :2], *sub)
        return (foot_pos_w[:, :, 2:3] - h).reshape(n, -1), normals.reshape(n, -1)

    def compute(self, state: RobotState, commands: np.ndarray, phase_features: np.ndarray, frequencies: np.ndarray,
                last_actions: np.ndarray, foot_scan: np.ndarray, foot_normals: np.ndarray,
                friction: np.ndarray, external_force: np.ndarray,
                policy_noise: np.ndarray | None = None,
                body: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Return the observation groups as float32 arrays (N, dim). `policy_noise` (N, policy dim), if given,
        is added to the policy group only (the critic sees the clean policy terms). `body`: the privileged body
        terms (`Randomizer.body_parameters`), for a layout that has them."""
        n = commands.shape[0]
        values = {
            "commands": commands, "gravity": state.gravity_b, "lin_vel": state.lin_vel_b, "ang_vel": state.ang_vel_b,
            "joint_pos": state.q - self.default_q, "joint_vel": state.qd,
            "joint_pos_error": self.pos_err_hist.reshape(n, -1), "joint_vel_history": self.vel_hist.reshape(n, -1),
            "phase": phase_features, "frequency": frequencies, "last_actions": last_actions,
            "foot_scan": foot_scan, "foot_normals": foot_normals, "foot_force": state.foot_force_w.reshape(n, -1),
            "foot_contact": state.foot_contact, "thigh_contact": state.thigh_contact,
            "shank_contact": state.shank_contact, "friction": friction, "external_force": external_force,
            **(body or {}),
        }
        policy = self.layout.assemble("policy", values).astype(np.float32)
        privileged = self.layout.assemble("privileged", values).astype(np.float32)
        critic = np.concatenate([policy, privileged], axis=1)
        if policy_noise is not None:
            policy = policy + policy_noise.astype(np.float32)
        return {"policy": policy, "privileged": privileged, "critic": critic}
