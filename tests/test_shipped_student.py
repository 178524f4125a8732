"""Regression tests of the shipped blind student (DAgger, TCN over 2 s of proprioception): it climbs 10 cm stairs,
walks on flat ground to the walking criterion, survives a 50 N lateral push, and its ONNX export walks through
the torch-free deploy runner."""

from __future__ import annotations

import numpy as np
import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.eval.evaluation import evaluate_checkpoint
from legged_lbc.learning.checkpoint import Checkpoint
from legged_lbc.learning.policy import checkpoint_train_config

STUDENT = REPO_ROOT / "export" / "anymal_c" / "student.pt"
STUDENT_ONNX = REPO_ROOT / "export" / "anymal_c" / "student.onnx"


def test_shipped_student_is_a_small_blind_student():
    ckpt = Checkpoint.load(STUDENT)
    assert ckpt.kind == "student" and STUDENT.stat().st_size < 3e6
    assert "optimizer_state_dict" not in ckpt.data and "teacher_state_dict" not in ckpt.data
    cfg = checkpoint_train_config(STUDENT)
    assert cfg.model.encoder == "tcn" and cfg.model.history == 100 and cfg.algorithm.mode == "dagger"


def test_shipped_student_climbs_stairs():
    cfg = checkpoint_train_config(STUDENT).env
    r = evaluate_checkpoint(STUDENT, cfg, 16, 10.0, seed=5, terrain="stairs:step_height=0.10,step_width=0.3,direction=up")
    assert r.success_rate >= 0.8 and r.mean_progress_m > 3.0, r.as_dict()


@pytest.mark.parametrize("push", [0.0, 50.0], ids=["no_push", "push_50N"])
def test_shipped_student_walks_on_flat(push):
    """Nominal dynamics, random commands (flat) / 0.6 m/s forward with a 50 N lateral push held for 5 s."""
    cfg = checkpoint_train_config(STUDENT).env
    if push:
        r = evaluate_checkpoint(STUDENT, cfg, 16, 10.0, seed=5, terrain="flat", command=(0.6, 0.0, 0.0), push=push,
                                nominal=True)
        assert r.fall_rate == 0.0, r.as_dict()
    else:
        r = evaluate_checkpoint(STUDENT, cfg, 16, 10.0, seed=5, terrain="flat", nominal=True)
        assert r.walks(), r.as_dict()


def test_shipped_onnx_student_walks_through_the_deploy_runner():
    """The ONNX student, run by the torch-free runner from raw readings (joint state, IMU, base velocity,
    command), drives the training env (nominal, random commands) for 5 s: no fall, and the runner's joint targets
    are the env's."""
    import torch

    from legged_lbc.deploy.runner import PolicyRunner
    from legged_lbc.env import LeggedEnv
    from legged_lbc.eval.evaluation import eval_env_config

    env = LeggedEnv(eval_env_config(checkpoint_train_config(STUDENT).env, 8, 5.0, seed=3, terrain="flat", nominal=True))
    runner = PolicyRunner(STUDENT_ONNX, num_robots=8, expected_layout=env.observation_layout(), expected_history=100)
    runner.reset(phases=env.actions_stage.ftg.phase)
    fell, worst = np.zeros(8, dtype=bool), 0.0
    try:
        for _ in range(250):
            s = env.state
            targets = runner.step(s.q, s.qd, s.base_quat, s.ang_vel_b, s.lin_vel_b, env.commands.commands)
            _, _, dones, extras = env.step(torch.from_numpy(runner.raw_actions))
            fell |= dones.numpy() & ~extras["time_outs"].numpy()
            worst = max(worst, float(np.abs(targets - env.joint_targets)[~dones.numpy()].max(initial=0.0)))
    finally:
        env.close()
    assert not fell.any() and worst <= 1e-5


@pytest.mark.skipif(not (REPO_ROOT.parent / "shared" / "reference").is_dir(),
                    reason="needs ../shared/reference/ beside the repository")
def test_shipped_onnx_student_walks_in_menagerie_anymal_c():
    """Sim-to-sim: the ONNX student through the deploy runner in MuJoCo Menagerie's ANYmal C (another author's
    masses, inertias, soft feet with rolling friction, joint damping), our actuator net on its joints: 5 s at
    0.6 m/s on flat ground without a fall."""
    from legged_lbc.eval.sim2sim import MENAGERIE_ANYMAL_C, run_sim2sim

    r = run_sim2sim(str(STUDENT_ONNX), MENAGERIE_ANYMAL_C, episodes=4, seconds=5.0, command=(0.6, 0.0, 0.0))
    assert r.fall_rate == 0.0, r.as_dict()
