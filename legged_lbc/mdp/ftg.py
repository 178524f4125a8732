"""Foot trajectory generator (Lee et al. 2020; docs/design.md §3): per-leg phase oscillators → foot height
offsets, and the per-leg horizontal frame that turns FTG heights + policy residuals into base-frame
foot targets for the IK.

Phase φᵢ ∈ [0, 2π): [0, π) stance, [π, 2π) swing. φᵢ advances by 2π(f₀ + fᵢ)Δt; f₀ drops to 0 once
the command has been zero for `stand_delay_s` and comes back as soon as a command arrives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from legged_lbc.mdp.env_random import STREAM_ENV, EnvRandom
from legged_lbc.sim.math3d import quat_to_matrix, yaw_of

TWO_PI = 2.0 * np.pi
TROT_PHASES = np.array([0.0, np.pi, np.pi, 0.0])
"""Trot initial phases, legs LF, RF, LH, RH: diagonal pairs LF/RH and RF/LH in antiphase."""


@dataclass
class FTGConfig:
    """Foot trajectory generator settings."""

    base_frequency: float = 1.25
    """f₀ [Hz] while walking (their code: 1.3 Hz)."""
    swing_height: float = 0.12
    """Apex clearance h [m] above the nominal foot height (Lee et al. 2020: 0.2 m for ANYmal; docs/design.md §3)."""
    stand_delay_s: float = 0.5
    """A zero command held this long [s] sets f₀ = 0 (stand)."""
    frequency_scale: float = 0.5
    """Frequency offset [Hz] per action unit."""
    residual_scale_xy: float = 0.1
    """Foot residual [m] per action unit, x and y."""
    residual_scale_z: float = 0.025
    """Foot residual [m] per action unit, z."""
    initial_phase: str = "random"
    """'random' (uniform per leg) or 'trot' (LF/RH = 0, RF/LH = π)."""
    stride_from_command: bool = True
    """Add a command-following horizontal stride (`stride_offset`) to the foot targets. Lee et al.'s FTG
    steps only vertically and leaves all horizontal motion to the policy residuals (set False for that);
    the stride prior lets PPO learn to track commands within minutes on a 2-core CPU."""
    max_stride: float = 0.5
    """Largest stride length [m] of the stride prior."""

    def __post_init__(self) -> None:
        if self.initial_phase not in ("random", "trot"):
            raise ValueError(f"FTGConfig.initial_phase must be 'random' or 'trot', got '{self.initial_phase}'")


def foot_height(phase: np.ndarray, swing_height: float) -> np.ndarray:
    """FTG height offset dz above the nominal foot height for phases in [0, 2π) (any shape).

    Stance [0, π): 0. Swing, k = 2(φ − π)/π: up k ∈ [0, 1]: h(−2k³ + 3k²); down k ∈ [1, 2]:
    h(2k³ − 9k² + 12k − 4). Zero slope at lift-off, apex (φ = 1.5π, dz = h) and touch-down.
    """
    k = 2.0 * (np.asarray(phase) - np.pi) / np.pi
    up = k * k * (3.0 - 2.0 * k)
    down = ((2.0 * k - 9.0) * k + 12.0) * k - 4.0
    return swing_height * np.where(k < 0.0, 0.0, np.where(k <= 1.0, up, down))


def stride_offset(phase: np.ndarray, freq: np.ndarray, hip_velocity: np.ndarray, max_stride: float) -> np.ndarray:
    """Horizontal foot offsets (N, 4, 2) that carry the base at `hip_velocity` (N, 4, 2) [m/s].

    A stance foot [0, π) moves linearly from +L/2 to −L/2 relative to its nominal point while the base
    moves by L = v · T_stance (T_stance = 1 / (2f), f ≥ 0.5 Hz); a swing foot returns from −L/2 to +L/2
    along a smoothstep (zero velocity at lift-off and touch-down). |L| is clipped to `max_stride`.
    """
    t_stance = 0.5 / np.maximum(np.abs(freq), 0.5)
    stride = hip_velocity * t_stance[..., None]
    norm = np.linalg.norm(stride, axis=-1, keepdims=True)
    stride = stride * np.minimum(1.0, max_stride / np.maximum(norm, 1e-9))
    s_stance = phase / np.pi
    s_swing = np.clip(phase / np.pi - 1.0, 0.0, 1.0)
    frac = np.where(phase < np.pi, 0.5 - s_stance, -0.5 + s_swing * s_swing * (3.0 - 2.0 * s_swing))
    return stride * frac[..., None]


class FootTrajectoryGenerator:
    """Batched FTG state for `num_envs` robots × 4 legs (canonical order LF, RF, LH, RH)."""

    def __init__(self, num_envs: int, cfg: FTGConfig, dt: float) -> None:
        """`dt` is the policy step [s]. Phases start as `reset` would with a seed-0 stream."""
        self.num_envs, self.cfg, self.dt = num_envs, cfg, float(dt)
        self.phase = np.zeros((num_envs, 4))
        """(N, 4) leg phases in [0, 2π)."""
        self.base_freq = np.full(num_envs, cfg.base_frequency)
        """(N,) current f₀ [Hz]: cfg.base_frequency, or 0 while standing."""
        self.zero_cmd_time = np.zeros(num_envs)
        """(N,) how long [s] the command has been zero."""
        self._freq = np.broadcast_to(self.base_freq[:, None], (num_envs, 4)).copy()
        self.reset(np.arange(num_envs), EnvRandom(0, STREAM_ENV, num_envs, offset=0))

    def reset(self, env_ids: np.ndarray, rng: EnvRandom) -> None:
        """Re-initialise the phases (random or trot, per cfg) and the stand state of `env_ids`."""
        env_ids = np.asarray(env_ids, dtype=np.int64)
        if self.cfg.initial_phase == "random":
            self.phase[env_ids] = rng.uniform(env_ids, 0.0, TWO_PI, (4,))
        else:
            self.phase[env_ids] = TROT_PHASES
        self.base_freq[env_ids] = self.cfg.base_frequency
        self.zero_cmd_time[env_ids] = 0.0
        self._freq[env_ids] = self.cfg.base_frequency

    def step(self, freq_offsets: np.ndarray, command_is_zero: np.ndarray) -> np.ndarray:
        """Advance one policy step and return the foot height offsets dz (N, 4) of the new phases.

        `freq_offsets` (N, 4) are fᵢ in Hz (already scaled by cfg.frequency_scale); `command_is_zero`
        (N,) bool. The stand state is updated first, so f₀ = 0 from the step on which the zero command
        has lasted stand_delay_s, and f₀ is restored on the first step with a command.
        """
        command_is_zero = np.asarray(command_is_zero, dtype=bool)
        self.zero_cmd_time = np.where(command_is_zero, self.zero_cmd_time + self.dt, 0.0)
        standing = self.zero_cmd_time >= self.cfg.stand_delay_s - 1e-6 * self.dt  # tolerate float sums
        self.base_freq = np.where(standing, 0.0, self.cfg.base_frequency)
        self._freq = self.base_freq[:, None] + np.asarray(freq_offsets, dtype=np.float64)
        self.phase = np.mod(self.phase + TWO_PI * self._freq * self.dt, TWO_PI)
        return foot_height(self.phase, self.cfg.swing_height)

    def phase_features(self) -> np.ndarray:
        """(N, 8) observation features: [sin φ_LF..φ_RH, cos φ_LF..φ_RH]."""
        return np.concatenate([np.sin(self.phase), np.cos(self.phase)], axis=1)

    def frequencies(self) -> np.ndarray:
        """(N, 4) leg frequencies f₀ + fᵢ [Hz] of the last step (f₀ alone after a reset)."""
        return self._freq.copy()


def foot_targets_base(hip_pos: np.ndarray, nominal_rel_hip: np.ndarray, dz: np.ndarray,
                      residuals: np.ndarray, base_quat_wxyz: np.ndarray) -> np.ndarray:
    """Foot targets (N, 4, 3) in the base frame, for the IK.

    In each leg's horizontal frame Hᵢ (origin at the hip, z along gravity, x = base x projected on the
    horizontal plane: yaw follows the base, roll/pitch do not) the target is
    nominal_rel_hip (4, 3) + [0, 0, dz] (N, 4) + residuals (N, 4, 3) [m]. It is rotated into the base
    frame by the inverse of the base's roll/pitch, R_rp = Rz(yaw)ᵀ R, and hip_pos (4, 3) is added.
    """
    rot = quat_to_matrix(np.asarray(base_quat_wxyz, dtype=np.float64))
    yaw = yaw_of(rot)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    # Rows of R_rp = Rz(-yaw) · R; we need R_rpᵀ v, i.e. v @ R_rp.
    r_rp = np.stack([c * rot[:, 0] + s * rot[:, 1], -s * rot[:, 0] + c * rot[:, 1], rot[:, 2]], axis=1)
    target_h = nominal_rel_hip + np.asarray(residuals, dtype=np.float64)
    target_h[..., 2] += dz
    return hip_pos + target_h @ r_rp
