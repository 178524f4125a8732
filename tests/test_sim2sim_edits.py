"""Physics edits of the other model for sim-to-sim ablations (`scripts/sim2sim.py --edit`,
legged_lbc/eval/sim2sim_edits.py): each edit lands on the parts it names and nothing else, bad edits are refused
with one line, and an edit changes behaviour as the ablation says (Menagerie's foot friction is its yaw gap)."""

from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np
import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError
from legged_lbc.eval.sim2sim import MENAGERIE_ANYMAL_C, Sim2SimEnv, run_sim2sim
from legged_lbc.eval.sim2sim_edits import MODEL_EDITS, parse_edits

STUDENT_ONNX = REPO_ROOT / "export" / "anymal_c" / "student.onnx"


def test_each_edit_writes_only_the_feet_or_policy_joints_it_names():
    plain = Sim2SimEnv(STUDENT_ONNX, MENAGERIE_ANYMAL_C, num_envs=1, num_threads=1)
    edited = Sim2SimEnv(STUDENT_ONNX, MENAGERIE_ANYMAL_C, num_envs=1, num_threads=1, edits=parse_edits([
        "foot.friction=0.7,0.001,0.0002", "foot.solimp=default", "joint.damping=0.3", "joint.frictionloss=0",
        "joint.armature=0.05", "option.cone=pyramidal", "option.impratio=10"]))
    try:
        a, b, r = plain.robot.model, edited.robot.model, edited.robot
        feet, dofs = r.foot_geoms, r.qvel_idx
        others = np.setdiff1d(np.arange(a.ngeom), feet)
        assert np.allclose(b.geom_friction[feet], [0.7, 0.001, 0.0002])
        assert np.allclose(b.geom_solimp[feet], [0.9, 0.95, 0.001, 0.5, 2.0])
        assert np.array_equal(b.geom_friction[others], a.geom_friction[others])
        assert np.allclose(b.dof_damping[dofs], 0.3) and np.allclose(b.dof_frictionloss[dofs], 0.0)
        assert np.allclose(b.dof_armature[dofs], 0.05) and np.array_equal(b.dof_damping[:6], a.dof_damping[:6])
        assert b.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and b.opt.impratio == 10.0
        assert a.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC   # Menagerie's own
        # every env's physics copy has them, and the report says so
        assert edited.robot.info["cone"] == "pyramidal" and edited.robot.info["edits"]["joint.damping"] == "0.3"
        assert np.allclose(edited.sim.models[0].dof_damping[dofs], 0.3)
    finally:
        plain.close()
        edited.close()


@pytest.mark.parametrize("item, message", [
    ("foot.colour=1", "unknown key 'foot.colour'; valid: " + ", ".join(MODEL_EDITS)),
    ("foot.friction=0.8", "foot.friction: expected 3 comma-separated non-negative number(s), got '0.8'"),
    ("joint.damping=-1", "joint.damping: expected 1 comma-separated non-negative number(s), got '-1'"),
    ("option.cone=round", "option.cone: 'round' is not one of pyramidal, elliptic"),
    ("joint.damping", "expected KEY=VALUE"),
])
def test_bad_edits_are_refused_with_one_line(item, message):
    with pytest.raises(ConfigError) as exc:
        parse_edits([item])
    assert message in str(exc.value)
    proc = subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "sim2sim.py"), "--policy", str(STUDENT_ONNX),
                           "--edit", item], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_menagerie_feet_with_mujocos_default_torsion_and_rolling_track_yaw_better():
    """Measured (AMD EPYC, 16 episodes x 10 s, seeds 1 / 2): the shipped student's yaw error 0.215 / 0.187 rad/s in
    Menagerie as it is, 0.144 / 0.130 with torsional 0.005 and rolling 0.0001 m instead of 0.02 / 0.01."""
    kw = dict(episodes=16, seconds=10.0, seed=1, num_threads=1)
    as_is = run_sim2sim(STUDENT_ONNX, MENAGERIE_ANYMAL_C, **kw)
    feet = run_sim2sim(STUDENT_ONNX, MENAGERIE_ANYMAL_C, edits={"foot.friction": "0.8,0.005,0.0001"}, **kw)
    assert as_is.fall_rate == 0.0 and feet.fall_rate == 0.0
    assert feet.mean_yaw_rate_error < as_is.mean_yaw_rate_error - 0.03, (as_is.mean_yaw_rate_error,
                                                                         feet.mean_yaw_rate_error)
