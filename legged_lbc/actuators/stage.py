"""The actuator stage of the env: one object that owns where and how the actuator model runs and how motor
strength is applied (docs/design.md §6).

- ideal PD, native: MuJoCo's own position servos, evaluated every physics step; strength scales each env's
  servo gains;
- a net, native: the net compiled to C and installed as MuJoCo's control callback, so the physics threads
  evaluate it without the GIL; strength is a per-env scale the callback multiplies by;
- any other model (SEA, reference nets, non-native PD/net): numpy between physics steps; strength multiplies
  its torques.

With `pd_blend_iterations` (a drive curriculum, docs/design.md §6) ideal PD is blended into the model's torque,
its share set once per training iteration (`at_iteration`), in the callback for a native net.
"""

from __future__ import annotations

import numpy as np

from legged_lbc.actuators.base import ActuatorConfig, make_actuator
from legged_lbc.actuators.native_net import NativeNetActuator, install_callback
from legged_lbc.actuators.pd import PDActuator
from legged_lbc.sim.batched import BatchedSim, StepCallback
from legged_lbc.sim.robot import Robot, set_native_pd


class ActuatorStage:
    """Joint targets → joint torques for all envs, inside or between MuJoCo's physics steps."""

    def __init__(self, cfg: ActuatorConfig, robot: Robot, num_envs: int, strength: bool) -> None:
        """Call before the `BatchedSim` is made from `robot.model` (native PD edits the model's actuators).
        `strength`: motor strength is randomized (set per env with `set_strength`)."""
        self.robot, self.num_envs, self.cfg = robot, num_envs, cfg
        kp, kd = np.full(robot.num_joints, robot.cfg.kp), np.full(robot.num_joints, robot.cfg.kd)
        self._pd = PDActuator(kp, kd, robot.effort_limit)
        self.pd_weight = 0.0
        """The ideal PD share of the torque (the drive curriculum; 0: the model alone)."""
        self.native_pd = cfg.type == "pd" and cfg.native
        if self.native_pd:
            set_native_pd(robot.model, robot.ctrl_idx, kp, kd, robot.effort_limit)
        self.model = make_actuator(cfg, num_envs, robot.num_joints, robot.sim_cfg.timestep, kp, kd,
                                   robot.effort_limit)
        self.strength = np.ones((num_envs, robot.num_joints)) if strength else None
        """(N, joints) motor-strength scale, or None (nominal)."""
        self.sim: BatchedSim | None = None

    @property
    def native(self) -> bool:
        """True where MuJoCo evaluates the actuator inside each physics step."""
        return self.native_pd or isinstance(self.model, NativeNetActuator)

    def attach(self, sim: BatchedSim) -> None:
        """Bind to the sim; a native net is installed as the physics-step callback."""
        self.sim = sim
        if not isinstance(self.model, NativeNetActuator):
            return
        r, act = self.robot, self.model
        install_callback()
        act.bind(r.qpos_idx, r.qvel_idx, r.ctrl_idx)
        applied = np.zeros((self.num_envs, act.max_substeps, r.model.nu))

        def applied_ctrl(nstep: int) -> np.ndarray:
            applied[:, :nstep, r.ctrl_idx] = act.applied(nstep)
            return applied[:, :nstep]

        sim.set_callback(StepCallback(act.userdata_rows(), act.begin_step, applied_ctrl))

    def step(self, joint_targets: np.ndarray, substeps: int) -> None:
        """Advance the physics by `substeps` steps towards `joint_targets` (N, joints), canonical order, or
        towards one set per physics step (N, substeps, joints: delayed targets, `mdp/latency.py`)."""
        r = self.robot
        per_step = joint_targets.ndim == 3
        if self.native:
            ctrl = np.empty((self.num_envs, substeps, r.model.nu) if per_step else (self.num_envs, r.model.nu))
            ctrl[..., r.ctrl_idx] = joint_targets
            self.sim.step_native(ctrl, substeps)
            return
        substep = iter(range(substeps))

        def torque(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
            target = joint_targets[:, next(substep)] if per_step else joint_targets
            q, qd = qpos[:, r.qpos_idx], qvel[:, r.qvel_idx]
            tau = self.model.compute_torque(target, q, qd)
            if self.pd_weight:
                tau = (1.0 - self.pd_weight) * tau + self.pd_weight * self._pd.compute_torque(target, q, qd)
            if self.strength is not None:
                tau = tau * self.strength
            ctrl = np.empty_like(tau)
            ctrl[:, r.ctrl_idx] = tau
            return ctrl

        self.sim.step(torque, substeps)

    def at_iteration(self, iteration: int) -> None:
        """Set the PD share the drive curriculum gives training iteration `iteration` (a no-op when it is off)."""
        if not self.cfg.pd_blend_iterations:
            return
        self.pd_weight = self.cfg.pd_weight(iteration)
        if isinstance(self.model, NativeNetActuator):
            self.model.pd_weight[0] = self.pd_weight

    def set_strength(self, env_ids: np.ndarray, scale: np.ndarray) -> None:
        """New motor strength (n, joints) for `env_ids`, applied where the actuator runs."""
        self.strength[env_ids] = scale
        if self.native_pd:
            full = np.ones((len(env_ids), self.robot.model.nu))
            full[:, self.robot.ctrl_idx] = scale
            self.sim.scale_servos(env_ids, full)
        elif self.native:
            self.model.scale[env_ids] = scale

    def reset(self, env_ids: np.ndarray) -> None:
        self.model.reset(env_ids)
