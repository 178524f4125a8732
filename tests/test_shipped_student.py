"""Regression tests of the shipped blind student (DAgger, TCN over 2 s of proprioception): it climbs 10 cm stairs,
walks on flat ground to the walking criterion, survives a 50 N lateral push, its ONNX export acts as student.pt
and tracks commands through the torch-free deploy runner, also in Menagerie's ANYmal C; and the shipped DAgger
baseline beats the behaviour-cloning one at equal budget on 12 cm stairs down."""

from __future__ import annotations

import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.eval.evaluation import evaluate_checkpoint
from legged_lbc.learning.checkpoint import Checkpoint
from legged_lbc.learning.policy import checkpoint_train_config

from artifact_checks import RunnerDriver  # noqa: E402

STUDENT = REPO_ROOT / "export" / "anymal_c" / "student.pt"
STUDENT_ONNX = REPO_ROOT / "export" / "anymal_c" / "student.onnx"
BASELINES = REPO_ROOT / "export" / "anymal_c" / "baselines"
RUNNER_LIN_ERR_MAX, RUNNER_YAW_ERR_MAX = 0.145, 0.12
"""Flat, nominal, random commands, 16 robots × 10 s, seed 3 (measured on the shipped student.onnx: 0.111, 0.091)."""
MENAGERIE_LIN_ERR_MAX, MENAGERIE_YAW_ERR_MAX = 0.20, 0.085
"""Menagerie's ANYmal C, 0.6 m/s forward, 4 robots × 5 s (measured: 0.171-0.172, 0.056-0.057)."""
STAIRS_DOWN = "stairs:step_height=0.12,step_width=0.3,direction=down"
DAGGER_MIN_SUCCESS, DAGGER_MIN_LEAD = 0.9, 0.2
"""Stairs 0.12 m down, training randomization, 32 episodes × 10 s, seed 123; measured (3 seeds × 32 episodes, 6
seeds × 16): DAgger 0.97-1.00, BC 0.50-0.81, DAgger's lead 0.25-0.41 (32 episodes)."""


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


def test_shipped_onnx_student_tracks_through_the_deploy_runner():
    """The ONNX student, run by the torch-free runner from raw readings (joint state, IMU, base velocity,
    command), drives the training env (nominal, flat, random commands, 16 robots × 10 s) through `evaluate`: no
    fall, tracking within bounds measured on the shipped file (seed 3: lin err 0.111 m/s, yaw err 0.091 rad/s;
    seed 5: 0.118, 0.088; bounds: those + 0.03), its actions at every step those of student.pt on the env's window
    (to 1e-5: a perturbed ONNX file fails here even where tracking does not show it), and its joint targets the
    env's."""
    from legged_lbc.deploy.export import load_torch_policy
    from legged_lbc.deploy.runner import PolicyRunner
    from legged_lbc.env import LeggedEnv
    from legged_lbc.eval.evaluation import eval_env_config, evaluate

    env = LeggedEnv(eval_env_config(checkpoint_train_config(STUDENT).env, 16, 10.0, seed=3, terrain="flat",
                                    nominal=True))
    runner = PolicyRunner(STUDENT_ONNX, num_robots=16, expected_layout=env.observation_layout(), expected_history=100)
    driver = RunnerDriver(runner, env, check=load_torch_policy(STUDENT))
    try:
        r = evaluate(env, driver, 10.0, on_step=driver.on_step)
    finally:
        env.close()
    print("runner", r.as_dict(), "worst |runner - torch|", driver.worst_torch, "targets", driver.worst_targets)
    failures = [msg for bad, msg in [
        (driver.worst_torch > 1e-5, f"{STUDENT_ONNX.name} does not act as {STUDENT.name}: {driver.worst_torch:.3g}"),
        (driver.worst_targets > 1e-5, f"runner's joint targets off the env's by {driver.worst_targets:.3g}"),
        (r.fall_rate > 0.0, f"falls {r.fall_rate:.3f}"),
        (r.mean_lin_vel_error > RUNNER_LIN_ERR_MAX, f"lin err {r.mean_lin_vel_error:.3f} > {RUNNER_LIN_ERR_MAX}"),
        (r.mean_yaw_rate_error > RUNNER_YAW_ERR_MAX, f"yaw err {r.mean_yaw_rate_error:.3f} > {RUNNER_YAW_ERR_MAX}"),
    ] if bad]
    assert not failures, "; ".join(failures)


@pytest.mark.skipif(not (REPO_ROOT.parent / "shared" / "reference").is_dir(),
                    reason="needs ../shared/reference/ beside the repository")
def test_shipped_onnx_student_walks_in_menagerie_anymal_c():
    """Sim-to-sim: the ONNX student through the deploy runner in MuJoCo Menagerie's ANYmal C (another author's
    masses, inertias, soft feet with rolling friction, joint damping), our actuator net on its joints: 5 s at
    0.6 m/s on flat ground without a fall, tracking within bounds measured on the shipped file (seeds 0, 1, 2: lin
    err 0.171-0.172 m/s, yaw err 0.056-0.057 rad/s; bounds: those + 0.03)."""
    from legged_lbc.eval.sim2sim import MENAGERIE_ANYMAL_C, run_sim2sim

    r = run_sim2sim(str(STUDENT_ONNX), MENAGERIE_ANYMAL_C, episodes=4, seconds=5.0, command=(0.6, 0.0, 0.0))
    assert r.fall_rate == 0.0, r.as_dict()
    lin, yaw = r.mean_lin_vel_error, r.mean_yaw_rate_error
    assert lin <= MENAGERIE_LIN_ERR_MAX, f"lin err {lin:.3f} > {MENAGERIE_LIN_ERR_MAX}"
    assert yaw <= MENAGERIE_YAW_ERR_MAX, f"yaw err {yaw:.3f} > {MENAGERIE_YAW_ERR_MAX}"


def stairs_down_success(path) -> float:
    """Success rate of the student at `path` on 12 cm stairs down, 0.6 m/s, with its training randomization,
    32 episodes × 10 s, seed 123 (the README's DAgger-vs-BC row)."""
    r = evaluate_checkpoint(path, checkpoint_train_config(path).env, 32, 10.0, seed=123, terrain=STAIRS_DOWN)
    print(path.name, r.as_dict())
    return r.success_rate


def dagger_lead_failure(dagger, bc) -> str | None:
    """None if the student at `dagger` succeeds on stairs down at least DAGGER_MIN_SUCCESS and beats the one at
    `bc` by at least DAGGER_MIN_LEAD, else what fails."""
    ok, base = stairs_down_success(dagger), stairs_down_success(bc)
    if ok >= DAGGER_MIN_SUCCESS and ok - base >= DAGGER_MIN_LEAD:
        return None
    return (f"{dagger.name} succeeds {ok:.3f} on {STAIRS_DOWN} vs {base:.3f} for {bc.name}: needs >= "
            f"{DAGGER_MIN_SUCCESS} and a lead >= {DAGGER_MIN_LEAD}")


def test_dagger_beats_behaviour_cloning_at_equal_budget():
    """The shipped comparison students (301 iterations each from the shipped rough teacher, same config and seed):
    on-policy distillation (DAgger) crosses 12 cm stairs down where behaviour cloning (the teacher drives) often
    does not."""
    dagger, bc = BASELINES / "student_dagger_300.pt", BASELINES / "student_bc_300.pt"
    assert Checkpoint.load(dagger).iteration == Checkpoint.load(bc).iteration == 300
    assert checkpoint_train_config(dagger).algorithm.mode == "dagger"
    assert checkpoint_train_config(bc).algorithm.mode == "bc"
    failure = dagger_lead_failure(dagger, bc)
    assert failure is None, failure
