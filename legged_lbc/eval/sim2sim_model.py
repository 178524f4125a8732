"""Another MuJoCo model of the policy's robot (e.g. MuJoCo Menagerie's ANYmal C) fitted to the policy for
sim-to-sim evaluation (`legged_lbc/eval/sim2sim.py`): the policy's joints found by name, the fixed transform
between that model's base frame and ours, its feet, and the maps the sim-to-sim loop needs; the MjSpec edits
(our torque motors, sensors, ground) are `legged_lbc/eval/sim2sim_spec.py`'s.

What is taken from the policy (its ONNX contract, `deploy/contract.py`): joint names (canonical order), the
default pose, effort limits, PD gains, the leg kinematics (hip positions and joint axes in our base frame).
What is taken from the other model: everything physical — bodies, masses, inertias, joint damping and
frictionloss, collision geoms, foot contact parameters (softness, condim, friction, priority), solver options
and its timestep (unless overridden).

Base frame: the transform (R, t) with p_ours = R p_theirs + t is fitted (Kabsch) to the four HAA joint anchors
in both base frames; the joints' axes must then agree in sign and the standing pose's feet within
`FOOT_TOLERANCE_M`. Menagerie's ANYmal C: R = identity and t = 0 (its hip anchors equal ours to 1e-4 m); its
180° yaw lies in the body's initial orientation (qpos0 quaternion 0 0 0 1), which a spawn must not inherit.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np

from legged_lbc.eval.sim2sim_spec import LEGS, Sim2SimError, add_contact_sensors, build_foreign_spec, colliding

__all__ = ["ForeignRobot", "load_foreign_robot", "fit_transform", "Sim2SimError", "LEGS"]

HIP_TOLERANCE_M = 0.02
"""Largest hip-anchor residual of the base-frame fit: beyond it the other model's legs are laid out otherwise."""
FOOT_TOLERANCE_M = 0.05
"""Largest distance between the other model's foot geom centre and our kinematic foot point at the default pose
(they are different points of the same foot: ANYmal C's sphere centre is ~2 cm above our foot frame)."""


def fit_transform(ours: np.ndarray, theirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Rigid (R, t), det R = +1, minimizing Σ |ours − (R theirs + t)|² over matched points (K, 3) (Kabsch);
    returns R, t and the largest residual."""
    mo, mt = ours.mean(axis=0), theirs.mean(axis=0)
    u, _, vt = np.linalg.svd((ours - mo).T @ (theirs - mt))
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    rot = u @ np.diag([1.0, 1.0, d]) @ vt
    t = mo - rot @ mt
    residual = float(np.linalg.norm(ours - (theirs @ rot.T + t), axis=1).max())
    return rot, t, residual


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(3, 3) rotation → (4,) wxyz unit quaternion."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=np.float64).ravel())
    return q


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of (N, 4) and (N, 4) or (4,) wxyz quaternions."""
    a, b = np.broadcast_arrays(np.atleast_2d(a), np.atleast_2d(b))
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=1)


@dataclass
class ForeignRobot:
    """A compiled other model with the maps the sim-to-sim loop needs. Also duck-types the parts of `Robot` that
    `ActuatorStage` reads (`model`, `cfg.kp/kd`, `sim_cfg.timestep`, `num_joints`, `effort_limit`, index maps)."""

    path: Path | str
    model: mujoco.MjModel
    spec: mujoco.MjSpec = field(repr=False)
    joint_names: list[str]
    qpos_idx: np.ndarray
    """(12,) qpos address of each policy joint (canonical order)."""
    qvel_idx: np.ndarray
    ctrl_idx: np.ndarray
    """(12,) the added torque motors (canonical order)."""
    base_id: int
    base_qpos: int
    """qpos address of the base's free joint (pos 3, quat 4); its qvel address is `base_qvel`."""
    base_qvel: int
    rot: np.ndarray
    """(3, 3) R: vectors in the other model's base frame → our base frame (p_ours = R p_theirs + t)."""
    offset: np.ndarray
    """(3,) our base origin in the other model's base frame (= −Rᵀ t)."""
    hip_residual_m: float
    foot_geoms: np.ndarray
    """(4,) the foot collision geom of each leg (LF, RF, LH, RH)."""
    foot_radius: np.ndarray
    foot_error_m: float
    """Largest |their foot geom centre − our kinematic foot| at the default pose, in our base frame."""
    default_joint_pos: np.ndarray
    joint_range: np.ndarray
    effort_limit: np.ndarray
    cfg: SimpleNamespace
    """kp, kd (the policy's PD gains), for ActuatorStage."""
    sim_cfg: SimpleNamespace
    """timestep, for ActuatorStage."""
    sensor_adr: dict[str, np.ndarray]
    """sensordata addresses: 'base' (1,), 'foot' (4,) [found, fx, fy, fz], 'thigh'/'shank' per geom with
    'thigh_leg'/'shank_leg' leg indices."""
    floor_added: bool = False
    info: dict = field(default_factory=dict)

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def num_feet(self) -> int:
        return len(self.foot_geoms)

    def standing_qpos(self, yaw: np.ndarray, q: np.ndarray, drop: float, ground_z: np.ndarray,
                      xy: np.ndarray) -> np.ndarray:
        """(n, nq) states with our base frame upright at heading `yaw` (n,), joints `q` (n, 12) canonical, our base
        origin above `xy` (n, 2) and the lowest foot sphere `drop` m above `ground_z` (n,)."""
        m = self.model
        d = mujoco.MjData(m)
        n = len(yaw)
        out = np.tile(m.qpos0, (n, 1))
        r_quat = matrix_to_quat(self.rot)              # their base → ours
        for k in range(n):
            c, s = np.cos(yaw[k]), np.sin(yaw[k])
            rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            rot_theirs = rz @ self.rot                  # rot_ours = rot_theirs Rᵀ
            quat = quat_multiply(matrix_to_quat(rz), r_quat)[0]
            origin = -rot_theirs @ self.offset          # their base origin relative to ours, world frame
            d.qpos[:] = out[k]
            d.qpos[self.base_qpos:self.base_qpos + 3] = [origin[0], origin[1], origin[2]]
            d.qpos[self.base_qpos + 3:self.base_qpos + 7] = quat / np.linalg.norm(quat)
            d.qpos[self.qpos_idx] = q[k]
            mujoco.mj_kinematics(m, d)
            lowest = float(np.min(d.geom_xpos[self.foot_geoms, 2] - self.foot_radius))
            out[k] = d.qpos
            out[k, self.base_qpos:self.base_qpos + 2] += xy[k]
            out[k, self.base_qpos + 2] += -lowest + drop + ground_z[k]
        return out


def _subtree(model: mujoco.MjModel, body: int) -> list[int]:
    out, stack = [], [body]
    while stack:
        b = stack.pop()
        out.append(b)
        stack.extend(int(c) for c in np.flatnonzero(model.body_parentid == b) if c != b)
    return out


def contact_model(model: mujoco.MjModel) -> dict:
    """The model's friction cone and impratio, as the sim-to-sim report states them."""
    return {"cone": "elliptic" if model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC else "pyramidal",
            "impratio": float(model.opt.impratio)}


def load_foreign_robot(source: str | Path | mujoco.MjSpec, meta, terrain_stage=None,
                       timestep: float | None = None) -> ForeignRobot:
    """The other model (an MJCF path or an MjSpec), prepared to run the policy whose contract is `meta`
    (`PolicyMetadata`); with a heightfield `terrain_stage`, its tile geom replaces the model's planes."""
    from legged_lbc.sim.kinematics import LegKinematics  # numpy only

    path = source.modelname if isinstance(source, mujoco.MjSpec) else Path(source)
    names = list(meta["joint_names"])
    effort = np.asarray(meta["effort_limit"], dtype=np.float64)
    spec, base_name, added = build_foreign_spec(source, names, effort, terrain_stage, timestep)
    try:
        model = spec.compile()
    except Exception as exc:
        raise Sim2SimError(f"{path} does not compile with the sim-to-sim edits: {exc}") from None
    base = model.body(base_name).id
    kin: LegKinematics = meta.leg_kinematics()
    q_def = np.asarray(meta["default_joint_pos"], dtype=np.float64)
    jids = np.array([model.joint(n).id for n in names])

    # base frame: fit to the HAA anchors at zero joint angles, base at the identity
    d = mujoco.MjData(model)
    fj = int(model.body_jntadr[base])
    qadr, vadr = int(model.jnt_qposadr[fj]), int(model.jnt_dofadr[fj])
    d.qpos[qadr:qadr + 7] = [0, 0, 0, 1, 0, 0, 0]
    d.qpos[model.jnt_qposadr[jids]] = 0.0
    mujoco.mj_kinematics(model, d)
    hips = d.xanchor[jids.reshape(4, 3)[:, 0]]
    rot, t, residual = fit_transform(kin.hip_pos, hips)
    if residual > HIP_TOLERANCE_M:
        raise Sim2SimError(f"{path}: the hip joints (HAA) are laid out differently from the policy's robot: after "
                           f"the best rigid fit a hip is {residual * 100:.1f} cm off (tolerance "
                           f"{HIP_TOLERANCE_M * 100:g} cm); joints mapped by name: {names}")
    # joint axes (at zero angles) must agree in sign with ours: HAA, HFE, KFE = kfe_sign x HFE
    ours = np.stack([kin.leg_rot[:, 0], kin.leg_rot[:, 1], kin.kfe_sign[:, None] * kin.leg_rot[:, 1]], 1).reshape(12, 3)
    theirs = d.xaxis[jids] @ rot.T
    flipped = [n for n, a, b in zip(names, ours, theirs) if a @ b < 0.9]
    if flipped:
        raise Sim2SimError(f"{path}: joints {flipped} turn about other axes (or the opposite sign) than the policy's "
                           f"(axes compared in our base frame at zero angles)")
    # feet: per leg the colliding geom of the KFE body's subtree farthest from the KFE axis, at the default pose
    d.qpos[model.jnt_qposadr[jids]] = q_def
    mujoco.mj_kinematics(model, d)
    feet, radius = np.zeros(4, dtype=int), np.zeros(4)
    legs = {"thigh": [], "shank": []}
    for leg in range(4):
        kfe = jids[3 * leg + 2]
        shank = int(model.jnt_bodyid[kfe])
        legs["thigh"].append(int(model.jnt_bodyid[jids[3 * leg + 1]]))
        legs["shank"].append(shank)
        cand = [g for b in _subtree(model, shank) for g in np.flatnonzero(model.geom_bodyid == b)
                if colliding(model, g)]
        if not cand:
            raise Sim2SimError(f"{path}: leg {LEGS[leg]} has no colliding geom below its KFE joint (no foot)")
        dist = [np.linalg.norm(np.cross(d.geom_xpos[g] - d.xanchor[kfe], d.xaxis[kfe])) for g in cand]
        feet[leg] = cand[int(np.argmax(dist))]
        g = feet[leg]
        sphere = model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        radius[leg] = model.geom_size[g, 0] if sphere else model.geom_rbound[g]
    base_rot = d.xmat[base].reshape(3, 3)
    foot_b = (d.geom_xpos[feet] - d.xpos[base]) @ base_rot @ rot.T + t   # their foot centres in our base frame
    foot_err = float(np.linalg.norm(foot_b - kin.forward(q_def[None])[0], axis=1).max())
    if foot_err > FOOT_TOLERANCE_M:
        raise Sim2SimError(f"{path}: at the policy's default pose a foot is {foot_err * 100:.1f} cm from where the "
                           f"policy's kinematics put it (tolerance {FOOT_TOLERANCE_M * 100:g} cm): joint zero angles "
                           f"or link lengths differ")

    add_contact_sensors(spec, model, base, feet, legs)
    model = spec.compile()
    sensor = {"base": np.array([model.sensor_adr[model.sensor("lbc_contact_base").id]]),
              "foot": np.array([model.sensor_adr[model.sensor(f"lbc_contact_foot_{leg}").id] for leg in LEGS])}
    for part in ("thigh", "shank"):
        adr, leg_of = [], []
        for i in range(model.nsensor):
            name = model.sensor(i).name
            if name.startswith(f"lbc_contact_{part}_"):
                adr.append(model.sensor_adr[i])
                leg_of.append(LEGS.index(name.split("_")[3]))
        sensor[part], sensor[f"{part}_leg"] = np.array(adr, dtype=int), np.array(leg_of, dtype=int)
    ctrl = np.array([model.actuator(f"lbc_{n}").id for n in names])
    info = {"mjcf": str(path), "base_body": base_name, "base_rotation": rot.round(6).tolist(),
            "base_offset_m": (-rot.T @ t).round(6).tolist(), "hip_residual_m": residual, "foot_error_m": foot_err,
            "timestep": float(model.opt.timestep), "mass_kg": float(model.body_subtreemass[base]),
            "floor_added": added, **contact_model(model)}
    return ForeignRobot(
        path=path, model=model, spec=spec, joint_names=names, qpos_idx=model.jnt_qposadr[jids].astype(int),
        qvel_idx=model.jnt_dofadr[jids].astype(int), ctrl_idx=ctrl, base_id=base, base_qpos=qadr, base_qvel=vadr,
        rot=rot, offset=-rot.T @ t, hip_residual_m=residual, foot_geoms=feet, foot_radius=radius,
        foot_error_m=foot_err, default_joint_pos=q_def,
        joint_range=np.asarray(meta["joint_range"], dtype=np.float64), effort_limit=effort,
        cfg=SimpleNamespace(kp=np.asarray(meta["kp"], float), kd=np.asarray(meta["kd"], float)),
        sim_cfg=SimpleNamespace(timestep=float(model.opt.timestep)), sensor_adr=sensor, floor_added=added, info=info)
