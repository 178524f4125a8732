"""Foot trajectory generator: phase dynamics, swing profile, stand state machine, horizontal frame."""

from __future__ import annotations

import numpy as np
import pytest

from legged_lbc.mdp.env_random import STREAM_ENV, EnvRandom
from legged_lbc.mdp.ftg import FootTrajectoryGenerator, FTGConfig, foot_height, foot_targets_base

DT = 0.02


def quat_from_axis_angle(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def rotmat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_phases_advance_at_base_plus_offset():
    ftg = FootTrajectoryGenerator(3, FTGConfig(), DT)
    offsets = np.array([[0.0, 0.5, -0.5, 1.0]] * 3)
    phase0 = ftg.phase.copy()
    ftg.step(offsets, np.zeros(3, bool))
    expected = np.mod(phase0 + 2 * np.pi * (1.25 + offsets) * DT, 2 * np.pi)
    assert np.allclose(ftg.phase, expected)
    assert np.allclose(ftg.frequencies(), 1.25 + offsets)
    for _ in range(200):
        ftg.step(offsets, np.zeros(3, bool))
        assert np.all((ftg.phase >= 0) & (ftg.phase < 2 * np.pi))


def test_reset_trot_and_random():
    ftg = FootTrajectoryGenerator(4, FTGConfig(initial_phase="trot"), DT)
    assert np.allclose(ftg.phase, [0, np.pi, np.pi, 0])
    ftg = FootTrajectoryGenerator(4, FTGConfig(), DT)
    before = ftg.phase.copy()
    ftg.reset(np.array([1, 3]), EnvRandom(5, STREAM_ENV, ftg.num_envs))
    assert np.allclose(ftg.phase[[0, 2]], before[[0, 2]]) and not np.allclose(ftg.phase[[1, 3]], before[[1, 3]])
    assert np.all((ftg.phase >= 0) & (ftg.phase < 2 * np.pi))
    feats = ftg.phase_features()
    assert feats.shape == (4, 8)
    assert np.allclose(feats[:, :4] ** 2 + feats[:, 4:] ** 2, 1.0)
    with pytest.raises(ValueError):
        FTGConfig(initial_phase="pace")


def test_swing_profile():
    h = 0.2
    stance = np.linspace(0, np.pi, 50, endpoint=False)
    assert np.all(foot_height(stance, h) == 0)
    assert foot_height(np.array(1.5 * np.pi), h) == pytest.approx(h)
    swing = np.linspace(np.pi, 2 * np.pi, 200, endpoint=False)
    dz = foot_height(swing, h)
    assert np.all((dz >= 0) & (dz <= h + 1e-12))
    # Zero slope at lift-off, apex and touch-down; central differences (one-sided at the ends).
    eps = 1e-5
    for phi in (np.pi, 1.5 * np.pi, 2 * np.pi - eps):
        slope = (foot_height(np.array(phi + eps), h) - foot_height(np.array(phi - eps), h)) / (2 * eps)
        assert abs(slope) < 1e-4, phi
    # Continuous at touch-down: back to 0 as φ → 2π ≡ 0.
    assert foot_height(np.array(2 * np.pi - 1e-9), h) == pytest.approx(0, abs=1e-12)
    # Half-way up: k = 0.5 gives h/2.
    assert foot_height(np.array(1.25 * np.pi), h) == pytest.approx(0.5 * h)


def test_step_returns_dz_of_new_phase():
    ftg = FootTrajectoryGenerator(2, FTGConfig(swing_height=0.15, initial_phase="trot"), DT)
    dz = ftg.step(np.zeros((2, 4)), np.zeros(2, bool))
    assert np.allclose(dz, foot_height(ftg.phase, 0.15))


def test_stand_state_machine():
    cfg = FTGConfig()
    ftg = FootTrajectoryGenerator(2, cfg, DT)
    zero = np.array([True, False])
    steps_to_stand = int(round(cfg.stand_delay_s / DT))  # 25
    for i in range(steps_to_stand - 1):
        ftg.step(np.zeros((2, 4)), zero)
        assert np.all(ftg.base_freq == 1.25), i  # still walking before 0.5 s of zero command
    ftg.step(np.zeros((2, 4)), zero)
    assert ftg.base_freq.tolist() == [0.0, 1.25]  # env 0 stands exactly at 0.5 s; env 1 never did
    phase = ftg.phase.copy()
    ftg.step(np.zeros((2, 4)), zero)
    assert np.allclose(ftg.phase[0], phase[0])  # standing: no phase motion without offsets
    ftg.step(np.full((2, 4), 0.5), zero)
    assert np.allclose(ftg.frequencies()[0], 0.5)  # the policy may still step while f₀ = 0
    ftg.step(np.zeros((2, 4)), np.array([False, False]))
    assert ftg.base_freq.tolist() == [1.25, 1.25]  # command back: f₀ restored at once
    assert ftg.zero_cmd_time.tolist() == [0.0, 0.0]
    # An interrupted zero command restarts the delay.
    for _ in range(steps_to_stand - 1):
        ftg.step(np.zeros((2, 4)), np.array([True, True]))
    ftg.step(np.zeros((2, 4)), np.array([False, False]))
    ftg.step(np.zeros((2, 4)), np.array([True, True]))
    assert np.all(ftg.base_freq == 1.25)


HIP = np.array([[0.3, 0.1, 0.0], [0.3, -0.1, 0.0], [-0.3, 0.1, 0.0], [-0.3, -0.1, 0.0]])
NOMINAL = np.array([[0.08, 0.2, -0.53], [0.08, -0.2, -0.53], [-0.08, 0.2, -0.53], [-0.08, -0.2, -0.53]])


def test_foot_targets_identity():
    n = 3
    quat = np.tile([1.0, 0, 0, 0], (n, 1))
    out = foot_targets_base(HIP, NOMINAL, np.zeros((n, 4)), np.zeros((n, 4, 3)), quat)
    assert np.allclose(out, HIP + NOMINAL)
    dz = np.full((n, 4), 0.1)
    res = np.random.default_rng(0).normal(0, 0.05, (n, 4, 3))
    out = foot_targets_base(HIP, NOMINAL, dz, res, quat)
    assert np.allclose(out, HIP + NOMINAL + res + [0, 0, 0.1])


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_foot_targets_gravity_aligned_under_pitch_and_roll(yaw: float):
    straight_down = np.tile([0.0, 0.0, -0.5], (4, 1))
    q_yaw = quat_from_axis_angle([0, 0, 1], yaw)
    quats = np.stack([quat_mul(q_yaw, quat_from_axis_angle([0, 1, 0], 0.3)),       # pitched
                      quat_mul(q_yaw, quat_from_axis_angle([1, 0, 0], -0.25)),     # rolled
                      quat_mul(q_yaw, quat_mul(quat_from_axis_angle([0, 1, 0], -0.2),
                                               quat_from_axis_angle([1, 0, 0], 0.15)))])
    dz = np.full((3, 4), 0.05)
    res = np.zeros((3, 4, 3))
    res[..., 0] = 0.1  # a forward residual: along the heading, horizontal in the world
    out = foot_targets_base(HIP, straight_down, dz, res, quats)
    for i, q in enumerate(quats):
        rot = rotmat(q)
        rel_world = (out[i] - HIP) @ rot.T  # target − hip, in world axes
        heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        expected = 0.1 * heading + [0, 0, -0.45]
        assert np.allclose(rel_world, expected, atol=1e-12), i
    # Zero residuals: directly below the hip in the world.
    out = foot_targets_base(HIP, straight_down, np.zeros((3, 4)), np.zeros((3, 4, 3)), quats)
    for i, q in enumerate(quats):
        rel_world = (out[i] - HIP) @ rotmat(q).T
        assert np.allclose(rel_world[:, :2], 0, atol=1e-12) and np.allclose(rel_world[:, 2], -0.5)
