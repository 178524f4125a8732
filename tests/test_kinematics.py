"""LegKinematics against Pinocchio (the kinematics source of truth) for ANYmal C and the Unitree A1."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from legged_lbc.sim.kinematics import LegKinematics
from legged_lbc.sim.robot import load_robot

ROBOTS = ("anymal_c", "a1")


@pytest.fixture(scope="module", params=ROBOTS)
def setup(request):
    robot = load_robot(request.param)
    return robot, LegKinematics.from_robot(robot)


def pin_feet(robot, q: np.ndarray) -> np.ndarray:
    """Pinocchio foot positions (N, 4, 3) in the base frame (free flyer at identity)."""
    model, data = robot.pinocchio, robot.pinocchio.createData()
    frames = [model.getFrameId(f, pin.FrameType.BODY) for f in robot.cfg.foot_frames]
    out = np.zeros((len(q), 4, 3))
    for i, qi in enumerate(q):
        qp = pin.neutral(model)
        qp[robot.pin_q_idx] = qi
        pin.forwardKinematics(model, data, qp)
        pin.updateFramePlacements(model, data)
        out[i] = [data.oMf[f].translation for f in frames]
    return out


def random_configs(robot, kin: LegKinematics, n: int, rng: np.random.Generator) -> np.ndarray:
    """Joint configs inside the joint range, near the default pose, on the default knee branch."""
    lo, hi = robot.joint_range[:, 0], robot.joint_range[:, 1]
    q_def = robot.default_joint_pos
    span = np.tile([0.8, 1.0, 0.5], 4)
    q = np.clip(q_def + rng.uniform(-span, span, (n, 12)), lo, hi)
    # Keep the relative knee angle at least 0.15 rad away from the straight (singular) leg, same branch.
    beta = kin.kfe_sign * q[:, 2::3] + kin.a2 - kin.a1
    bad = kin.knee_sign * beta < 0.15
    q[:, 2::3] = np.where(bad, q_def[2::3], q[:, 2::3])
    return q


def test_geometry_is_derived(setup):
    robot, kin = setup
    assert np.allclose(kin.nominal_foot_pos(), pin_feet(robot, robot.default_joint_pos[None])[0], atol=1e-12)
    # Left legs have +y hips, front legs +x hips: the geometry comes out of the URDF, not a table.
    assert np.all(np.sign(kin.hip_pos[:, 0]) == [1, 1, -1, -1])
    assert np.all(np.sign(kin.hip_pos[:, 1]) == [1, -1, 1, -1])


def test_knee_branch_from_default_pose(setup):
    robot, kin = setup
    expected = {"anymal_c": [-1, -1, 1, 1], "a1": [-1, -1, -1, -1]}[robot.cfg.name]  # ANYmal: X-config knees
    assert kin.knee_sign.tolist() == expected


def test_forward_matches_pinocchio(setup):
    robot, kin = setup
    q = random_configs(robot, kin, 40, np.random.default_rng(0))
    assert np.abs(kin.forward(q) - pin_feet(robot, q)).max() < 1e-9


def test_inverse_round_trip(setup):
    robot, kin = setup
    q = random_configs(robot, kin, 40, np.random.default_rng(1))
    feet = pin_feet(robot, q)
    q_ik = kin.inverse(feet)
    assert np.abs(pin_feet(robot, q_ik) - feet).max() < 1e-6  # mm requirement; ~1e-12 in practice
    assert np.abs(q_ik - q).max() < 1e-6  # on the default branch the solution is unique


def test_knee_sign_override_gives_other_branch(setup):
    robot, kin = setup
    feet = kin.forward(random_configs(robot, kin, 10, np.random.default_rng(2)))
    q_flip = kin.inverse(feet, knee_sign=-kin.knee_sign)
    assert np.abs(kin.forward(q_flip) - feet).max() < 1e-9
    beta = kin.kfe_sign * q_flip[:, 2::3] + kin.a2 - kin.a1
    assert np.all(np.sign(np.sin(beta)) == -kin.knee_sign)


def _workspace_distance(kin: LegKinematics, leg: int, targets: np.ndarray) -> np.ndarray:
    """Brute-force distance (M,) from base-frame targets of one leg to its workspace.

    With the HAA unlimited the workspace is a solid of revolution about the HAA axis, so the distance
    from a target to it equals the 2-D distance, in the (axial, radial) half plane, from the target to
    the set swept by (HFE, KFE) alone. That set is sampled densely (600 × 600) with `forward`, which
    the test above checks against Pinocchio.
    """
    g = np.linspace(-np.pi, np.pi, 600)
    q = np.zeros((g.size ** 2, 12))
    q[:, 3 * leg + 1], q[:, 3 * leg + 2] = np.repeat(g, g.size), np.tile(g, g.size)
    pts = (kin.forward(q)[:, leg] - kin.hip_pos[leg]) @ kin.leg_rot[leg].T
    tgt = (targets - kin.hip_pos[leg]) @ kin.leg_rot[leg].T
    s_ax, s_rad = pts[:, 0], np.hypot(pts[:, 1], pts[:, 2])
    t_ax, t_rad = tgt[:, 0], np.hypot(tgt[:, 1], tgt[:, 2])
    return np.sqrt((s_ax[None] - t_ax[:, None]) ** 2 + (s_rad[None] - t_rad[:, None]) ** 2).min(axis=1)


def test_out_of_reach_targets_go_to_nearest_reachable_point(setup):
    robot, kin = setup
    rng = np.random.default_rng(3)
    direction = rng.normal(size=(8, 4, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    far = kin.hip_pos + 2.0 * direction                   # well beyond full stretch
    near = kin.hip_pos + 0.02 * direction                 # inside the body, next to the HAA joint
    targets = np.concatenate([far, near, kin.hip_pos[None]])  # the hip itself: on the HAA axis
    q = kin.inverse(targets)
    assert np.isfinite(q).all()
    reached = pin_feet(robot, q)
    dist = np.linalg.norm(reached - targets, axis=-1)
    for leg in range(4):
        brute = _workspace_distance(kin, leg, targets[:, leg])
        # At least as close as every sampled reachable point, and not implausibly closer than the best
        # sample (the 600² grid resolves the boundary to ~1e-5 m here; the reached point is Pinocchio FK).
        assert np.all(dist[:, leg] <= brute + 1e-9)
        assert np.all(dist[:, leg] >= brute - 1e-3)
    # Far targets: the foot lands on the reach sphere about the HAA axis point level with the HFE, on the
    # straight line to the target, whenever that point is reachable (not in the cylinder r < |w|).
    center = kin.hip_pos + kin.c_x[:, None] * kin.leg_rot[:, 0]
    radius = np.sqrt((kin.l1 + kin.l2) ** 2 + kin.w ** 2)
    proj = center + (far - center) * (radius[:, None] / np.linalg.norm(far - center, axis=-1, keepdims=True))
    rad = np.linalg.norm(np.cross(proj - kin.hip_pos, kin.leg_rot[:, 0]), axis=-1)
    ok = rad >= np.abs(kin.w) + 1e-3
    assert ok.sum() > 10
    assert np.abs(reached[:8] - proj)[ok].max() < 1e-6
