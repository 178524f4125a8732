"""The drive curriculum (`env.actuator.pd_blend_iterations`): ideal PD blended into the actuator model's torque, its
share falling over the training iterations; the model alone wherever the blend is off."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.actuators import ActuatorConfig
from legged_lbc.actuators.network import load_actuator_net
from legged_lbc.config import ConfigError, load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.learning.training import TrainConfig, train

NET = str(REPO_ROOT / "export/anymal_c/actuators/sea_fit.pt")
KP, KD, LIMIT = 200.0, 5.0, 80.0


def _inputs(rng: np.random.Generator, n: int = 6, j: int = 12) -> list[np.ndarray]:
    return [rng.normal(0, s, (n, j)) for s in (0.2, 0.2, 3.0)]


def test_native_blend_is_the_weighted_sum_of_net_and_clipped_pd():
    from legged_lbc.actuators.native_net import NativeNetActuator

    net = load_actuator_net(NET)
    make = lambda: NativeNetActuator(net, 6, 12, 0.005, np.full(12, LIMIT), pd_gains=(np.full(12, KP), np.full(12, KD)))
    plain, blended = make(), make()
    rng = np.random.default_rng(3)
    for w in (0.0, 1.0, 0.3):
        blended.pd_weight[0] = w
        x = _inputs(rng)
        target, q, qd = x
        pd = np.clip(KP * (target - q) - KD * qd, -LIMIT, LIMIT)
        got, alone = blended.compute_torque(*x), plain.compute_torque(*x)
        if w == 0.0:
            np.testing.assert_array_equal(got, alone)   # off: the net bit for bit
        else:
            np.testing.assert_allclose(got, (1 - w) * alone + w * pd, rtol=0, atol=1e-9)
    assert np.abs(pd).max() == LIMIT   # the clip was exercised
    plain.close()
    blended.close()


def _env(native: bool, blend: int) -> LeggedEnv:
    cfg = load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml",
                      ["env.num_envs=4", "env.actuator.type=net", f"env.actuator.path={NET}",
                       f"env.actuator.native={str(native).lower()}", f"env.actuator.pd_blend_iterations={blend}",
                       "env.randomization.motor_strength=[0.8,1.2]"])
    return LeggedEnv(cfg.env)


def test_blend_acts_alike_in_the_physics_step_and_in_numpy_and_is_off_outside_training():
    """Native (C callback) and numpy paths blend alike, motor strength included; an env whose blend is never
    scheduled (evaluation, export) runs the net alone."""
    envs = {k: _env(*k) for k in [(True, 10), (False, 10), (True, 0)]}
    untouched = _env(True, 10)
    for key in [(True, 10), (False, 10)]:
        envs[key].actuator.at_iteration(4)
    assert envs[(True, 10)].actuator.pd_weight == pytest.approx(0.6)
    actions = torch.full((4, envs[(True, 0)].num_actions), 0.3)
    for _ in range(10):
        obs = {k: e.step(actions)[0]["policy"] for k, e in envs.items()}
        obs_untouched = untouched.step(actions)[0]["policy"]
    torch.testing.assert_close(obs[(False, 10)], obs[(True, 10)], atol=2e-3, rtol=0)
    assert (obs[(True, 10)] - obs[(True, 0)]).abs().max() > 0.05   # the blend changed the motion
    torch.testing.assert_close(obs_untouched, obs[(True, 0)], atol=0, rtol=0)
    for e in [*envs.values(), untouched]:
        e.close()


def test_training_sets_the_pd_share_before_each_iteration_and_on_resume(tmp_path, monkeypatch):
    from legged_lbc.actuators.stage import ActuatorStage

    calls = []
    at_iteration = ActuatorStage.at_iteration
    monkeypatch.setattr(ActuatorStage, "at_iteration", lambda self, it: (calls.append(it), at_iteration(self, it)))
    small = ["env.num_envs=8", "num_steps_per_env=4", "save_interval=1", "env.actuator.type=net",
             f"env.actuator.path={NET}", "env.actuator.pd_blend_iterations=4"]
    runner = train(load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml", small + ["max_iterations=2"]),
                   tmp_path / "run")
    assert calls == [0, 1, 2] and runner.env.actuator.pd_weight == pytest.approx(0.5)
    calls.clear()
    runner = train(load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml", small + ["max_iterations=4"]),
                   tmp_path / "run", resume=True)
    assert calls == [2, 3, 4] and runner.env.actuator.pd_weight == 0.0


@pytest.mark.parametrize("override, message", [
    ("env.actuator.pd_blend_iterations=-1", "must be an integer >= 0"),
    ("env.actuator.type=pd env.actuator.pd_blend_iterations=5", "with actuator.type=pd set it to 0"),
])
def test_bad_blend_settings_are_refused_in_one_line(override, message):
    with pytest.raises(ConfigError, match=message):
        cfg = load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml", override.split())
        cfg.env.actuator.validate()


def test_schedule_falls_linearly_to_zero():
    cfg = ActuatorConfig(type="net", path=NET, pd_blend_iterations=400)
    assert [cfg.pd_weight(i) for i in (0, 100, 400, 1000)] == [1.0, 0.75, 0.0, 0.0]
    assert ActuatorConfig(type="net", path=NET).pd_weight(0) == 0.0
