"""Regression tests of the shipped teachers: the flat one walks forward and turns without falling; the rough one
crosses 10 cm blocks and 1 m hills and climbs and descends 10-12 cm stairs."""

from __future__ import annotations

import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.eval.evaluation import evaluate_checkpoint
from legged_lbc.learning.policy import checkpoint_train_config

TEACHER = REPO_ROOT / "export" / "anymal_c" / "teacher_flat.pt"


@pytest.mark.parametrize("command", [(0.6, 0.0, 0.0), (0.4, 0.0, 0.6)], ids=["forward", "turn"])
def test_shipped_teacher_tracks_command(command):
    result = evaluate_checkpoint(TEACHER, checkpoint_train_config(TEACHER).env, 8, 10.0, seed=5, command=command)
    assert result.fall_rate == 0.0
    assert result.mean_lin_vel_error < 0.15


ROUGH_TEACHER = REPO_ROOT / "export" / "anymal_c" / "teacher_rough.pt"


@pytest.mark.parametrize("terrain, min_success, min_progress", [
    ("steps:width=0.3,height=0.10", 0.8, 3.0),                           # measured 16/16 (32 episodes, seed 123: 1.00)
    ("stairs:step_height=0.10,step_width=0.3,direction=up", 0.8, 3.0),   # measured 16/16 (seed 123: 1.00)
    ("stairs:step_height=0.12,step_width=0.3,direction=up", 0.8, 3.0),   # measured 16/16 (seed 123: 1.00)
    ("stairs:step_height=0.12,step_width=0.3,direction=down", 0.8, 3.0),  # measured 16/16 (seed 123: 1.00)
    ("hills:amplitude=1.0,roughness=0.03,frequency=0.6", 0.6, 2.5),      # measured 11/16, 3.07 m (seed 123: 0.78)
], ids=["steps_10cm", "stairs_up_10cm", "stairs_up_12cm", "stairs_down_12cm", "hills_1m"])
def test_shipped_rough_teacher_crosses(terrain, min_success, min_progress):
    """The rough teacher (trained through the SEA-fitted actuator net) at 0.6 m/s forward, 16 episodes × 10 s,
    with its training randomization (friction per foot N(0.7, 0.2), mass, motor strength, noise)."""
    cfg = checkpoint_train_config(ROUGH_TEACHER)
    assert cfg.env.actuator.type == "net"
    result = evaluate_checkpoint(ROUGH_TEACHER, cfg.env, 16, 10.0, seed=5, terrain=terrain)
    assert result.success_rate >= min_success
    assert result.mean_progress_m > min_progress


def test_shipped_rough_teacher_nominal_hills_and_flat():
    """Nominal dynamics (no randomization, friction 0.7 on the tiles): 1 m hills at 0.6 m/s (measured 16/16,
    3.74 m; 32 episodes, seed 123: 0.97), and on flat ground the flat teacher's walking criterion (measured lin err
    0.115 m/s, yaw err 0.086 rad/s, no falls)."""
    cfg = checkpoint_train_config(ROUGH_TEACHER).env
    hills = evaluate_checkpoint(ROUGH_TEACHER, cfg, 16, 10.0, seed=5,
                                terrain="hills:amplitude=1.0,roughness=0.03,frequency=0.6", nominal=True)
    assert hills.nominal and hills.success_rate >= 0.8 and hills.mean_progress_m > 3.0
    flat = evaluate_checkpoint(ROUGH_TEACHER, cfg, 16, 10.0, seed=5, terrain="flat", nominal=True)
    assert flat.walks(), flat.as_dict()


def test_shipped_flat_teacher_stands_still_on_a_zero_command():
    """Zero command: the FTG stops stepping after 0.5 s and the robot stands: no fall, and once it has settled
    (after 2 s: episodes start with a random base velocity) the base creeps slowly: measured over 5 seeds x 8 episodes
    (2026-12-17), 8-s drifts of 0.5-13 cm, mean 5 cm; a stepping robot at the smallest command would move ~1 m."""
    import numpy as np

    from legged_lbc.env import LeggedEnv
    from legged_lbc.eval.evaluation import eval_env_config, evaluate
    from legged_lbc.learning.policy import load_policy

    env = LeggedEnv(eval_env_config(checkpoint_train_config(TEACHER).env, 8, 10.0, seed=5))
    try:
        policy = load_policy(TEACHER, env)
        positions = []
        result = evaluate(env, policy, 10.0, command=(0.0, 0.0, 0.0),
                          on_step=lambda e: positions.append(e.state.base_pos[:, :2].copy()))
        drift = np.linalg.norm(positions[-1] - positions[100], axis=1)
        assert result.fall_rate == 0.0
        assert drift.max() < 0.25 and drift.mean() < 0.08, drift
        assert (env.actions_stage.ftg.base_freq == 0).all()      # stopped stepping
    finally:
        env.close()
