"""Robot loading: MuJoCo and Pinocchio agree, joint maps are consistent, bad names give clear errors."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from legged_lbc.config import ConfigError
from legged_lbc.sim.robot import LEGS, SimConfig, available_robots, load_robot


@pytest.mark.parametrize("name", ["anymal_c", "a1"])
def test_pinocchio_feet_equal_mujoco_sites(name):
    """1,000 random joint configurations and base poses: foot positions agree within 1e-6 m."""
    robot = load_robot(name)
    m, pm = robot.model, robot.pinocchio
    d, pd = mujoco.MjData(m), pm.createData()
    frames = [pm.getFrameId(f, pin.FrameType.BODY) for f in robot.cfg.foot_frames]
    rng = np.random.default_rng(0)
    lo, hi = robot.joint_range[:, 0], robot.joint_range[:, 1]
    worst = 0.0
    for _ in range(1000):
        d.qpos[:3] = rng.uniform(-2, 2, 3)
        quat = rng.normal(size=4)
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        d.qpos[robot.qpos_idx] = rng.uniform(np.maximum(lo, -3), np.minimum(hi, 3))
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(pm, pd, _pin_configuration(robot, d.qpos))
        for leg, fid in enumerate(frames):
            worst = max(worst, np.abs(pd.oMf[fid].translation - d.site_xpos[robot.foot_site_ids[leg]]).max())
    assert worst < 1e-6


@pytest.mark.parametrize("name", ["anymal_c", "a1"])
def test_joint_maps_are_consistent(name):
    """Canonical index i names the same joint in MuJoCo qpos/qvel/ctrl and Pinocchio q."""
    robot = load_robot(name)
    m, pm = robot.model, robot.pinocchio
    for i, jname in enumerate(robot.cfg.joint_names):
        jid = m.joint(jname).id
        assert m.jnt_qposadr[jid] == robot.qpos_idx[i]
        assert m.jnt_dofadr[jid] == robot.qvel_idx[i]
        assert m.actuator_trnid[robot.ctrl_idx[i], 0] == jid
        assert pm.joints[pm.getJointId(jname)].idx_q == robot.pin_q_idx[i]
    # legs in canonical order: LF, RF, LH, RH (left legs have positive y at the default pose)
    d = mujoco.MjData(m)
    d.qpos[3] = 1.0
    d.qpos[robot.qpos_idx] = robot.default_joint_pos
    mujoco.mj_kinematics(m, d)
    feet = d.site_xpos[robot.foot_site_ids]
    assert list(np.sign(feet[:, 0])) == [1, 1, -1, -1] and list(np.sign(feet[:, 1])) == [1, -1, 1, -1]


def test_anymal_model(anymal):
    m = anymal.model
    assert abs(m.body_subtreemass[1] - 52.1) < 0.1  # URDF mass; no inertia from collision geoms
    assert m.nu == 12 and np.allclose(anymal.effort_limit, 80.0)
    names = [m.geom(i).name for i in range(m.ngeom)]
    assert sum(n.startswith("foot_") for n in names) == 4
    assert all(m.geom_type[m.geom(f"foot_{leg}").id] == mujoco.mjtGeom.mjGEOM_SPHERE for leg in LEGS)
    robot_geoms = [i for i in range(m.ngeom) if m.geom_bodyid[i] != 0]
    assert all(m.geom_contype[i] & m.geom_conaffinity[j] == 0 for i in robot_geoms for j in robot_geoms)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and m.opt.impratio == 10.0


def test_second_robot_loads_from_yaml_alone(a1):
    """The A1 is only a YAML in robots/: same code path, its own URDF, 12 joints, 4 feet."""
    assert "a1" in available_robots()
    assert a1.model.nu == 12 and a1.foot_site_ids.shape == (4,)
    assert abs(a1.model.body_subtreemass[1] - 12.0) < 3.0


def test_unknown_robot_lists_available():
    with pytest.raises(ConfigError, match=r"unknown robot 'spot'.*anymal_c.*a1|unknown robot 'spot'.*a1.*anymal_c"):
        load_robot("spot")


def _pin_configuration(robot, qpos: np.ndarray) -> np.ndarray:
    """One MuJoCo qpos (free joint first) as a Pinocchio q."""
    q = np.zeros(robot.pinocchio.nq)
    q[:3] = qpos[:3]
    q[3:7] = qpos[[4, 5, 6, 3]]  # MuJoCo wxyz → Pinocchio xyzw
    q[robot.pin_q_idx] = qpos[robot.qpos_idx]
    return q


def test_physics_options_reach_the_compiled_model():
    """sim.body_condim 1 makes the base, thigh and shank contacts with the ground frictionless (the feet keep
    condim 3); tolerance and multi-CCD (off) reach the model's options; other condims are refused by name."""
    robot = load_robot("anymal_c", SimConfig(body_condim=1, tolerance=1e-6, multiccd=False))
    m, d = robot.model, mujoco.MjData(robot.model)
    assert m.opt.tolerance == 1e-6 and m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_MULTICCD
    d.qpos[2] = 0.12    # lying on the floor: base, legs and feet touch it
    d.qpos[robot.qpos_idx] = robot.default_joint_pos
    mujoco.mj_forward(m, d)
    dims = {}
    for c in d.contact[:d.ncon]:
        geom = c.geom1 if m.geom_bodyid[c.geom1] else c.geom2
        dims.setdefault("foot" if m.geom(geom).name.startswith("foot_") else "body", set()).add(int(c.dim))
    assert dims == {"foot": {3}, "body": {1}}
    default = load_robot("anymal_c").model
    assert (default.geom_condim[m.geom_bodyid > 0] == 3).all()
    assert not default.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_MULTICCD and default.opt.tolerance == 1e-8
    with pytest.raises(ConfigError, match="sim.body_condim must be 1 .* got 4"):
        SimConfig(body_condim=4).validate()
