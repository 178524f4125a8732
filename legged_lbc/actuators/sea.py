"""Analytic series-elastic drive (ANYdrive-like), vectorized over (num_envs, num_joints).

Model, per joint (all quantities on the joint side of the gear):

    target q*  ──[delay: N physics steps]──► q*_d
    inner PD:      τ_des = kp (q*_d − q) − kd q̇                         (the drive's own gains, SEAConfig)
    torque loop:   τ_m   = (1 + P) τ_des − P τ_s − D (θ̇ − q̇)             (P on the spring-torque error,
                                                                        D on the deflection rate)
    limits:        |τ_m| ≤ τ_max (current limit); in the direction of motion τ_m ≤ τ_max (1 − |θ̇|/ω_max),
                   i.e. the available torque falls linearly to 0 at ω_max (braking keeps full torque)
    motor side:    J θ̈ = τ_m − τ_s − (F_c sat(θ̇ / v_c) + b_v θ̇)         (Coulomb, smoothed, + viscous)
    spring:        τ_s = k (θ − q) + b_s (θ̇ − q̇)   → the torque applied to the joint

θ is the motor (gear output) angle. The motor side is integrated with semi-implicit Euler in
`ceil(dt / max_substep_s)` substeps; during a physics step the joint is extrapolated as q + q̇ t (the
simulator holds q̇ over the step) and the inner PD and torque loop run at the substep rate, as the drive's
firmware runs far faster than the policy. The returned torque is the mean spring torque over the step
(what a constant torque over the step should be to deliver the same impulse), clipped to effort_limit.

With the joint locked, torque follows τ_des as a 2nd-order system: ω_n = sqrt(k (1 + P) / J),
ζ = (D + b_s (1 + P) + b_v) / (2 sqrt(J k (1 + P))); the defaults give ω_n ≈ 470 rad/s (≈ 75 Hz), ζ ≈ 0.5
(more near rest, where the linear zone of the Coulomb friction adds F_c / v_c of damping). A step of the
target at kp = 80 gives, per 5 ms step: nothing for the delay step, ~55 % of the PD torque in the next,
then ~4 % overshoot, within 1 % after ~25 ms.

Defaults are plausible ANYdrive-like values, not a datasheet: peak torque 80 N·m (ANYmal C's ±80 N·m, as in
Menagerie's model), no-load speed ~8 rad/s, a torsional spring in the 1000–2000 N·m/rad range of SEA
designs for legged robots, a reflected rotor inertia of a small harmonic-drive BLDC drive (~0.02 kg·m²),
one physics step (5 ms) of communication delay. Replace them with identified values when you have them.

Stability: the simulator applies this torque explicitly for a whole step, so the spring couples to the
link with a one-step lag. On a 1-DoF bench at dt = 5 ms the defaults stay stable down to ~0.014 kg·m² of
link inertia (ANYmal C's shank about KFE is ~0.016 kg·m², with no armature in the model) — about where the
ideal PD at kp 80 / kd 2 and the reference MLP also start to chatter. A stiffer spring, a heavier rotor
or less torque-loop damping lowers that margin (e.g. J = 0.05 with D = 12 was unstable at 0.016).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class SEAConfig:
    """Parameters of the analytic series-elastic drive (joint-side units)."""

    spring_stiffness: float = 1500.0
    """k, torsional spring between gear output and joint [N·m/rad]."""
    spring_damping: float = 0.5
    """b_s, structural damping of the spring [N·m·s/rad]."""
    motor_inertia: float = 0.02
    """J, rotor inertia reflected through the gear [kg·m²]."""
    torque_p: float = 2.0
    """P, proportional gain of the torque loop on the spring-torque error [-]."""
    torque_d: float = 8.0
    """D, damping of the torque loop on the deflection rate [N·m·s/rad]."""
    peak_torque: float = 80.0
    """τ_max, current/torque limit of the motor [N·m]."""
    max_speed: float = 8.0
    """ω_max, speed at which the available torque reaches 0 [rad/s]."""
    coulomb_friction: float = 1.0
    """F_c, gear Coulomb friction [N·m]."""
    coulomb_velocity: float = 0.05
    """v_c, velocity below which Coulomb friction ramps linearly (avoids chatter) [rad/s]."""
    viscous_friction: float = 0.1
    """b_v, gear viscous friction [N·m·s/rad]."""
    kp: float | None = 80.0
    """Inner position-loop stiffness of the drive firmware [N·m/rad]; None: the robot's PD kp."""
    kd: float | None = 2.0
    """Inner position-loop damping [N·m·s/rad]; None: the robot's PD kd. At ANYmal C's kd 5 the drive
    chattered on the unloaded knees (spring + one-step coupling lag); 80 / 2 are legged_gym's ANYmal C gains
    for its actuator-net drive."""
    delay_steps: int = 1
    """Communication delay of the joint target, in physics steps."""
    max_substep_s: float = 0.00125
    """Largest integration substep of the motor side [s]."""

    def validate(self) -> None:
        """Raise ValueError on non-physical values."""
        positive = ("spring_stiffness", "motor_inertia", "peak_torque", "max_speed", "coulomb_velocity",
                    "max_substep_s")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"SEAConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("kp", "kd"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise ValueError(f"SEAConfig.{name} must be >= 0 or null (the robot's gain), got {getattr(self, name)}")
        for name in ("spring_damping", "torque_p", "torque_d", "coulomb_friction", "viscous_friction"):
            if getattr(self, name) < 0:
                raise ValueError(f"SEAConfig.{name} must be >= 0, got {getattr(self, name)}")
        if int(self.delay_steps) != self.delay_steps or self.delay_steps < 0:
            raise ValueError(f"SEAConfig.delay_steps must be an integer >= 0, got {self.delay_steps}")


class SEAActuator:
    """Series-elastic drive with delay, torque loop, torque–speed limit and friction; state per (env, joint)."""

    def __init__(self, num_envs: int, num_joints: int, dt: float, kp: np.ndarray | float,
                 kd: np.ndarray | float, effort_limit: np.ndarray | float | None = None,
                 cfg: SEAConfig | None = None) -> None:
        self.cfg = cfg = cfg or SEAConfig()
        cfg.validate()
        shape = (num_envs, num_joints)
        self.num_envs, self.num_joints, self.dt = num_envs, num_joints, dt
        kp, kd = (kp if cfg.kp is None else cfg.kp), (kd if cfg.kd is None else cfg.kd)
        self.kp = np.broadcast_to(np.asarray(kp, dtype=np.float64), shape).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=np.float64), shape).copy()
        self.effort_limit = None if effort_limit is None else np.asarray(effort_limit, dtype=np.float64)
        self.substeps = max(1, math.ceil(dt / cfg.max_substep_s - 1e-9))
        self.h = dt / self.substeps
        # State: deflection δ = θ − q and motor speed θ̇.
        self.defl = np.zeros(shape)
        self.motor_vel = np.zeros(shape)
        self.motor_torque = np.zeros(shape)
        """Motor torque τ_m of the last substep (after limits), for diagnostics."""
        self.delay = int(cfg.delay_steps)
        self.targets = np.zeros((max(self.delay, 1),) + shape)
        self.ptr = 0
        self.pending = np.ones(num_envs, dtype=bool)
        self._t = [np.empty(shape) for _ in range(6)]

    def reset(self, env_ids: np.ndarray) -> None:
        """These envs start their next step with a relaxed spring, θ̇ = q̇ and a delay line full of the target."""
        self.pending[env_ids] = True

    def _init_pending(self, q_target: np.ndarray, qd: np.ndarray) -> None:
        ids = np.flatnonzero(self.pending)
        self.defl[ids] = 0.0
        self.motor_vel[ids] = qd[ids]
        self.motor_torque[ids] = 0.0
        self.targets[:, ids] = q_target[ids]
        self.pending[ids] = False

    def compute_torque(self, q_target: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Advance the drive by one physics step and return the mean spring torque (num_envs, num_joints)."""
        cfg = self.cfg
        if self.pending.any():
            self._init_pending(q_target, qd)
        if self.delay > 0:
            q_cmd = self.targets[self.ptr].copy()
            self.targets[self.ptr] = q_target
            self.ptr = (self.ptr + 1) % self.delay
        else:
            q_cmd = q_target
        k, bs, J, P, D = cfg.spring_stiffness, cfg.spring_damping, cfg.motor_inertia, cfg.torque_p, cfg.torque_d
        tmax, h = cfg.peak_torque, self.h
        slope = tmax / cfg.max_speed
        fc_gain, bv = cfg.coulomb_friction / cfg.coulomb_velocity, cfg.viscous_friction
        defl, vel = self.defl, self.motor_vel
        ts, tm, dv, lim, fr, acc = self._t
        # τ_des(t) = kp (q*_d − q − q̇ t) − kd q̇ = base − kp q̇ t, scaled by (1 + P) for the torque loop.
        base = (1.0 + P) * (self.kp * (q_cmd - q) - self.kd * qd)
        ramp = (1.0 + P) * self.kp * qd
        tau_sum = np.zeros_like(defl)
        for i in range(self.substeps):
            np.subtract(vel, qd, out=dv)                      # deflection rate θ̇ − q̇
            np.multiply(defl, k, out=ts)
            ts += bs * dv                                     # spring torque τ_s
            np.multiply(ramp, -(i * h), out=tm)
            tm += base
            tm -= P * ts
            tm -= D * dv                                      # torque-loop command τ_m
            np.multiply(vel, slope, out=lim)                  # torque–speed limit
            np.minimum(tm, np.clip(tmax - lim, 0.0, tmax, out=fr), out=tm)
            np.maximum(tm, np.clip(-tmax - lim, -tmax, 0.0, out=fr), out=tm)
            np.multiply(vel, fc_gain, out=fr)                 # friction
            np.clip(fr, -1.0, 1.0, out=fr)
            fr *= cfg.coulomb_friction
            fr += bv * vel
            np.subtract(tm, ts, out=acc)
            acc -= fr
            vel += (h / J) * acc                              # semi-implicit Euler: velocity first
            defl += h * (vel - qd)
            tau_sum += ts
        self.motor_torque = tm.copy()
        tau = tau_sum * (1.0 / self.substeps)
        if self.effort_limit is not None:
            np.clip(tau, -self.effort_limit, self.effort_limit, out=tau)
        return tau
