"""Batched physics: the robot stands, threads change nothing, a diverging env is reset and counted."""

from __future__ import annotations

import mujoco
import pytest
import numpy as np
import torch

from legged_lbc.actuators import PDActuator
from legged_lbc.config import load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.sim.math3d import yaw_quat
from legged_lbc.sim.batched import BatchedSim
from legged_lbc.sim.state import RobotState
from legged_lbc.learning.training import TrainConfig


def _standing_states(robot, n: int, rng: np.random.Generator, drop: float = 0.03):
    m, d = robot.model, mujoco.MjData(robot.model)
    d.qpos[:3] = 0.0
    d.qpos[3] = 1.0
    d.qpos[robot.qpos_idx] = robot.default_joint_pos
    mujoco.mj_kinematics(m, d)
    g = m.geom("foot_LF").id
    lowest = d.geom_xpos[robot.model.geom("foot_LF").id, 2] - m.geom_size[g, 0]
    qpos = np.tile(m.qpos0, (n, 1))
    qpos[:, robot.qpos_idx] = robot.default_joint_pos
    qpos[:, 3:7] = yaw_quat(rng.uniform(-np.pi, np.pi, n))
    qpos[:, 2] = -lowest + drop
    return qpos, np.zeros((n, m.nv))


def test_pd_stands_for_5s_without_sinking(anymal):
    """Batch of 64, 3 cm drop, PD at the default pose: settles, then drifts < 2 cm, only feet touch."""
    n, robot = 64, anymal
    sim = BatchedSim(robot.model, n)
    sim.set_state(np.arange(n), *_standing_states(robot, n, np.random.default_rng(0)))
    pd = PDActuator(robot.cfg.kp, robot.cfg.kd, robot.effort_limit)
    q_star = np.broadcast_to(robot.default_joint_pos, (n, 12))
    heights, non_foot = [], np.zeros(n, dtype=bool)
    for _ in range(250):  # 5 s at 4 physics steps of 5 ms
        sim.step(lambda qp, qv: pd.compute_torque(q_star, qp[:, robot.qpos_idx], qv[:, robot.qvel_idx]), 4)
        s = RobotState.from_sim(sim, robot)
        heights.append(s.base_pos[:, 2])
        non_foot |= s.base_contact | s.thigh_contact.any(1) | s.shank_contact.any(1)
        assert s.foot_contact.all() or len(heights) < 25
    h = np.array(heights)  # (250, n)
    settled = h[50:]  # after 1 s
    assert np.ptp(settled, axis=0).max() < 0.02
    assert settled.min() > 0.4
    assert not non_foot.any()
    total_fz = s.foot_force_w[..., 2].sum(axis=1)
    assert np.allclose(total_fz, robot.model.body_subtreemass[1] * 9.81, rtol=0.05)
    sim.close()


def test_batched_stepping_matches_serial_mj_step(anymal):
    """Rollout stepping (2 threads, warm start carried between calls) is bit-identical to 1 thread and
    matches a plain serial mj_step loop within 1e-9 after 30 physics steps."""
    m, n, rng = anymal.model, 12, np.random.default_rng(1)
    qpos, qvel = _standing_states(anymal, n, rng)
    qpos[:, anymal.qpos_idx] += rng.uniform(-0.2, 0.2, (n, 12))
    qvel[:, :6] = rng.normal(0, 0.3, (n, 6))
    ctrls = rng.uniform(-40, 40, (30, n, m.nu))
    finals = []
    for threads in (2, 1):
        sim = BatchedSim(m, n, num_threads=threads)
        sim.set_state(np.arange(n), qpos, qvel)
        k = iter(range(len(ctrls)))
        for _ in range(10):
            sim.step(lambda qp, qv: ctrls[next(k)], 3)
        finals.append(np.concatenate([sim.qpos, sim.qvel], axis=1))
        sim.close()
    assert np.array_equal(finals[0], finals[1])
    serial = []
    for i in range(n):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_forward(m, d)
        for c in ctrls:
            d.ctrl[:] = c[i]
            mujoco.mj_step(m, d)
        serial.append(np.concatenate([d.qpos, d.qvel]))
    assert np.abs(finals[0] - np.array(serial)).max() < 1e-9
    assert np.abs(finals[0] - np.concatenate([qpos, qvel], axis=1)).max() > 0.01     # it moved


def test_diverging_env_is_reset_and_counted():
    cfg = load_config(TrainConfig, None, ["env.num_envs=4", "env.rewards.weights={lin_vel_tracking: 1.0}"])
    env = LeggedEnv(cfg.env)
    zero = torch.zeros(4, env.num_actions)
    for _ in range(5):
        env.step(zero)
    env.sim.sync([2])
    env.sim.datas[2].qvel[:] = 1e30  # inject a blow-up: MuJoCo flags bad qvel/qacc
    env.sim.datas[2].qpos[7] = np.nan
    env.sim.gather()
    obs, _, dones, extras = env.step(zero)
    assert dones[2] and not dones[[0, 1, 3]].any()
    assert extras["log"]["/sim/diverged_total"] == 1.0
    assert torch.isfinite(obs["policy"]).all() and np.isfinite(env.sim.qpos).all()
    assert env._ep_len[2] == 0 and (env._ep_len[[0, 1, 3]] == 6).all()
    env.close()


def test_native_pd_matches_numpy_pd(anymal):
    """MuJoCo's position servos compute the same ideal PD as the numpy actuator, every physics step."""
    from legged_lbc.sim.robot import load_robot, set_native_pd

    n, rng = 6, np.random.default_rng(3)
    qpos, qvel = _standing_states(anymal, n, rng)
    targets = anymal.default_joint_pos + rng.uniform(-0.3, 0.3, (n, 12))
    pd = PDActuator(anymal.cfg.kp, anymal.cfg.kd, anymal.effort_limit)
    numpy_sim = BatchedSim(anymal.model, n)
    numpy_sim.set_state(np.arange(n), qpos, qvel)
    native = load_robot("anymal_c")
    set_native_pd(native.model, native.ctrl_idx, np.full(12, native.cfg.kp), np.full(12, native.cfg.kd),
                  native.effort_limit)
    native_sim = BatchedSim(native.model, n)
    native_sim.set_state(np.arange(n), qpos, qvel)
    ctrl = np.empty_like(targets)
    ctrl[:, native.ctrl_idx] = targets
    for _ in range(50):
        numpy_sim.step(lambda qp, qv: pd.compute_torque(targets, qp[:, anymal.qpos_idx], qv[:, anymal.qvel_idx]), 4)
        native_sim.step_native(ctrl, 4)
    assert np.abs(numpy_sim.qpos - native_sim.qpos).max() < 1e-6
    assert np.abs(numpy_sim.actuator_force - native_sim.actuator_force).max() < 1e-3
    numpy_sim.close()
    native_sim.close()


def _env_trajectory(overrides: list[str], steps: int, config: str | None = None):
    """(qpos, actuator_force) per policy step of a 12-env run under seeded random actions."""
    cfg = load_config(TrainConfig, config, ["env.num_envs=12", "env.num_threads=2"] + overrides)
    env = LeggedEnv(cfg.env)
    gen = torch.Generator().manual_seed(0)
    out = []
    for _ in range(steps):
        env.step(torch.randn(12, env.num_actions, generator=gen) * 0.3)
        out.append((env.sim.qpos.copy(), env.sim.actuator_force.copy()))
    kind = (type(env.actuator.model).__name__, env.actuator.native_pd, env.sim.callback is not None)
    env.close()
    return out, kind


NET = "export/anymal_c/actuators/sea_fit.pt"


@pytest.mark.parametrize("actuator", [
    ["env.actuator.type=net", f"env.actuator.path={NET}"],
    ["env.actuator.type=net", f"env.actuator.path={NET}", "env.randomization.motor_strength=[0.7,1.3]"],
    ["env.actuator.type=pd", "env.randomization.motor_strength=[0.7,1.3]"],
], ids=["net-callback", "net-callback-motor-strength", "pd-servos-motor-strength"])
def test_actuator_inside_physics_step_matches_numpy_path(actuator):
    """The C-callback net and the per-env scaled position servos apply the torques of the numpy path
    (net: float32 rounding; PD: clip(scale · τ, ±limit))."""
    native, kind_n = _env_trajectory(actuator + ["env.actuator.native=true"], 15)
    numpy_run, kind_p = _env_trajectory(actuator + ["env.actuator.native=false"], 15)
    assert kind_n[1] or kind_n[2]
    assert not (kind_p[1] or kind_p[2])
    for (q_n, f_n), (q_p, f_p) in zip(native, numpy_run):
        assert np.abs(q_n - q_p).max() < 1e-5
        assert np.abs(f_n - f_p).max() < 1e-2
    assert np.abs(native[-1][0] - native[0][0]).max() > 0.01     # it moved


def test_callback_actuator_replays_as_bare_physics():
    """With the net in the physics step, the recorded controls hold the torques it applied: a bare replay
    (no callback) reproduces the run (the benchmark's physics limit runs the same physics)."""
    cfg = load_config(TrainConfig, None, ["env.num_envs=6", "env.actuator.type=net", f"env.actuator.path={NET}"])
    env = LeggedEnv(cfg.env)
    assert env.sim.callback is not None
    zero = torch.zeros(6, env.num_actions)
    for _ in range(3):
        env.step(zero)
    start, ws = env.sim.state.copy(), env.sim.warmstart.copy()
    env.sim.record = []
    for _ in range(10):
        env.step(zero)
    controls = np.stack(env.sim.record)
    env.sim.record = None
    assert controls.shape == (40, 6, env.sim.model.nu + 6 * env.sim.model.nbody + env.sim.model.nuserdata)
    assert (controls[..., -env.sim.model.nuserdata:] == 0).all()
    final = env.sim.replay(start, ws, controls)
    assert np.abs(final[:, 1:1 + env.sim.model.nq] - env.sim.qpos).max() < 1e-6
    env.close()
