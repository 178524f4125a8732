"""Test rig: record an actuator-fitting log from any Actuator on a simulated 1-DoF joint test bench.

A known actuator (the analytic SEA, a delayed PD, or one of the reference nets) stands in for the drive.
Each joint drives a 1-DoF link (inertia, viscous damping, gravity load and a unilateral "ground" spring
that the link makes and breaks contact with), excited by a wide-band multi-sine target (default 1–25 Hz,
as in Hwangbo et al. 2019). The result is the `.npz` log format that `legged_lbc.actuators.network` fits
(see its docstring): what the drive was told, what the joint did, and the torque it produced, all at the
same instants. Logs of the whole simulated robot come from `scripts/collect_actuator_data.py`
(`legged_lbc.sysid.actuator_logs`); this bench is smaller and faster, for tests of the fitting code.
"""

from __future__ import annotations

import numpy as np

from legged_lbc.actuators.base import Actuator


def multisine_targets(num_steps: int, num_joints: int, dt: float, rng: np.random.Generator,
                      band_hz: tuple[float, float] = (1.0, 25.0), amplitude: float = 0.3,
                      num_tones: int = 12) -> np.ndarray:
    """(num_steps, num_joints) target angles: random-phase tones, log-spaced in band, amplitude ∝ 1/f."""
    t = np.arange(num_steps)[:, None] * dt
    out = np.zeros((num_steps, num_joints))
    for j in range(num_joints):
        freqs = np.exp(rng.uniform(np.log(band_hz[0]), np.log(band_hz[1]), num_tones))
        amps = amplitude * rng.uniform(0.5, 1.0, num_tones) * band_hz[0] / freqs
        phases = rng.uniform(0, 2 * np.pi, num_tones)
        out[:, j] = (amps * np.sin(2 * np.pi * freqs * t + phases)).sum(axis=1)
    # Normalize so the target's RMS is `amplitude` / 2 whatever the draw.
    out *= 0.5 * amplitude / (out.std(axis=0, keepdims=True) + 1e-12)
    return out


def record_log(actuator: Actuator, num_steps: int, num_joints: int, dt: float, seed: int = 0,
               inertia: tuple[float, float] = (0.1, 0.4), damping: float = 0.5, gravity_torque: float = 5.0,
               ground_stiffness: float = 300.0, band_hz: tuple[float, float] = (1.0, 25.0),
               amplitude: float = 0.3) -> dict[str, np.ndarray]:
    """Run `actuator` (built for num_envs=1, num_joints) on the bench; return the log dict.

    Convention: tau[t] = actuator.compute_torque(q_target[t], q[t], qd[t]); the bench then integrates
    the links over [t, t + dt] with that torque (semi-implicit Euler).
    """
    rng = np.random.default_rng(seed)
    targets = multisine_targets(num_steps, num_joints, dt, rng, band_hz, amplitude)
    inert = rng.uniform(inertia[0], inertia[1], num_joints)
    ground = -0.5 * amplitude + rng.uniform(-0.05, 0.05, num_joints)   # contact made below this angle
    q = np.zeros(num_joints)
    qd = np.zeros(num_joints)
    log = {k: np.zeros((num_steps, num_joints)) for k in ("q_target", "q", "qd", "tau")}
    actuator.reset(np.array([0]))
    for t in range(num_steps):
        tau = actuator.compute_torque(targets[t][None], q[None], qd[None])[0]
        log["q_target"][t], log["q"][t], log["qd"][t], log["tau"][t] = targets[t], q, qd, tau
        ext = -gravity_torque * np.sin(q) - damping * qd
        ext += np.where(q < ground, -ground_stiffness * (q - ground) - 5.0 * np.minimum(qd, 0.0), 0.0)
        qd = qd + dt * (tau + ext) / inert
        q = q + dt * qd
    log["dt"] = np.array(dt)
    return log
