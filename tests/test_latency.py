"""Latency (legged_lbc/mdp/latency.py): delayed joint targets reach the actuator at the physics step the delay
says, for MuJoCo's servos and for numpy actuators; observations show the state their delay ago while rewards
see the present; delays are drawn per episode; bad delays are refused in one line; off builds no stage."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from legged_lbc.config import ConfigError, load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.mdp.env_random import STREAM_LATENCY, EnvRandom
from legged_lbc.mdp.latency import ActionDelay, LatencyConfig, fixed_latency

DEC = 4


def _env(*overrides: str) -> LeggedEnv:
    cfg = load_config(EnvConfig, overrides=["num_envs=3", "seed=4", "num_threads=1", *overrides])
    return LeggedEnv(cfg)


def _ctrl_log(env: LeggedEnv, steps: int, rng: np.random.Generator):
    """Drive random actions; per policy step the joint targets issued and the ctrl of each physics step."""
    env.sim.record = []
    issued = []
    for _ in range(steps):
        env.step(torch.from_numpy(rng.uniform(-1, 1, (env.num_envs, env.num_actions)).astype(np.float32)))
        issued.append(env.joint_targets.copy())
    ctrl = np.stack(env.sim.record)[:, :, :env.robot.model.nu][:, :, env.robot.ctrl_idx]   # (steps*DEC, N, 12)
    env.sim.record = None
    return np.stack(issued), ctrl.reshape(steps, DEC, env.num_envs, -1)


@pytest.mark.parametrize("delay", [2, 4, 6])
def test_servo_targets_reach_the_actuator_delay_physics_steps_late(delay):
    env = _env(f"latency.action_steps=[{delay},{delay}]")
    issued, ctrl = _ctrl_log(env, 6, np.random.default_rng(0))
    for t in range(2, 6):
        for k in range(DEC):
            lag = -((k - delay) // DEC)      # ceil((delay - k) / DEC) policy steps back
            np.testing.assert_array_equal(ctrl[t, k], issued[t - lag])
    env.close()


def test_numpy_actuator_sees_the_delayed_target_of_each_physics_step(monkeypatch):
    env = _env("latency.action_steps=[3,3]", "actuator.type=sea")
    seen = []
    original = env.actuator.model.compute_torque

    def spy(q_target, q, qd):
        seen.append(q_target.copy())
        return original(q_target, q, qd)

    monkeypatch.setattr(env.actuator.model, "compute_torque", spy)
    rng = np.random.default_rng(1)
    issued = []
    for _ in range(4):
        env.step(torch.from_numpy(rng.uniform(-1, 1, (3, env.num_actions)).astype(np.float32)))
        issued.append(env.joint_targets.copy())
    seen = np.stack(seen).reshape(4, DEC, 3, -1)
    for t in range(1, 4):
        np.testing.assert_array_equal(seen[t, :3], np.broadcast_to(issued[t - 1], seen[t, :3].shape))
        np.testing.assert_array_equal(seen[t, 3], issued[t])
    env.close()


@pytest.mark.parametrize("delay", [2, 6])
def test_observations_show_the_state_their_delay_ago_and_rewards_the_present(delay):
    env = _env(f"latency.observation_steps=[{delay},{delay}]")
    layout = env.observation_layout()
    q_slice, w_slice = layout.slice("policy", "joint_pos"), layout.slice("policy", "ang_vel")
    r = env.robot
    past_q, rng = [], np.random.default_rng(2)
    for _ in range(4):
        obs, *_ = env.step(torch.from_numpy(rng.uniform(-1, 1, (3, env.num_actions)).astype(np.float32)))
        qpos, qvel = env.sim.substep_qpos_qvel()
        past_q.append(qpos.copy())
        steps_q = np.concatenate(past_q, axis=1)             # every physics step so far, oldest first
        steps_w = qvel[:, :, 3:6]
        if steps_q.shape[1] <= delay:
            continue
        expected_q = steps_q[:, -1 - delay][:, r.qpos_idx] - r.default_joint_pos
        np.testing.assert_allclose(obs["policy"][:, q_slice].numpy(), expected_q, atol=1e-6)
        if delay < DEC:
            np.testing.assert_allclose(obs["policy"][:, w_slice].numpy(), steps_w[:, -1 - delay], atol=1e-5)
        np.testing.assert_array_equal(env.state.q, qpos[:, -1][:, r.qpos_idx])      # rewards read the present
        assert not np.allclose(env.sensed.q, env.state.q)
    env.close()


def test_delays_are_drawn_per_episode_within_their_range():
    env = _env("num_envs=64", "latency.action_steps=[0,8]", "latency.observation_steps=[1,3]")
    a, o = env.action_delay.delay, env.obs_delay.delay
    assert a.min() >= 0 and a.max() <= 8 and len(np.unique(a)) >= 5
    assert o.min() >= 1 and o.max() <= 3 and len(np.unique(o)) == 3
    before = a.copy()
    env.reset_envs(np.arange(64))
    assert (env.action_delay.delay != before).any()
    env.close()


def test_off_builds_no_delay_stage_and_on_is_not_the_same_rollout():
    off, on = _env(), _env("latency.action_steps=[4,4]")
    assert off.action_delay is None and off.obs_delay is None and not off.sim.keep_substeps
    action = torch.full((3, off.num_actions), 0.3)
    for _ in range(5):
        off.step(action)
        on.step(action)
    assert not np.allclose(off.state.q, on.state.q)
    off.close(), on.close()


def test_action_delay_rule_inside_one_policy_step():
    delay = ActionDelay([2, 2], 1, 1, DEC, EnvRandom(0, STREAM_LATENCY, 1))
    delay.reset(np.array([0]), np.zeros((1, 1)))
    out = delay.per_substep(np.ones((1, 1)))
    np.testing.assert_array_equal(out[0, :, 0], [0, 0, 1, 1])


@pytest.mark.parametrize("value, message", [("[-1,2]", "0 <= low <= high"), ("[2,1]", "0 <= low <= high"),
                                            ("[1.5,2]", "expected int"), ("[1]", "must be")])
def test_bad_delays_are_refused_naming_the_key(value, message):
    with pytest.raises(ConfigError, match=message):
        _env(f"latency.action_steps={value}")


def test_fixed_latency_splits_and_refuses_what_is_not_whole_steps():
    lat = fixed_latency(20.0, 0.005)
    assert lat.action_steps == [2, 2] and lat.observation_steps == [2, 2]
    assert fixed_latency(15.0, 0.005).action_steps == [2, 2]
    assert LatencyConfig().as_metadata(0.005)["action_ms"] == [0.0, 0.0]
    with pytest.raises(ConfigError, match="whole number"):
        fixed_latency(12.0, 0.005)
    with pytest.raises(ConfigError, match="whole number"):
        fixed_latency(-10.0, 0.005)


def test_the_nominal_protocol_keeps_a_fixed_delay_and_draws_none():
    from legged_lbc.eval.evaluation import eval_env_config

    cfg = load_config(EnvConfig, overrides=["latency.action_steps=[2,2]", "latency.observation_steps=[0,4]"])
    nominal = eval_env_config(cfg, 4, 1.0, 0, nominal=True).latency
    assert nominal.action_steps == [2, 2] and nominal.observation_steps == [0, 0]
    assert eval_env_config(cfg, 4, 1.0, 0).latency.observation_steps == [0, 4]
