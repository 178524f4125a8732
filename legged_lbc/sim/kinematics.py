"""Vectorized analytic kinematics of a 3-DoF HAA–HFE–KFE leg, geometry taken from Pinocchio.

`LegKinematics.from_robot` reads, at the neutral configuration, each leg's joint origins, joint axes
and foot position from the Pinocchio model (Pinocchio is the source of truth, docs/design.md §3). Run time is
plain numpy over (N envs, 4 legs): no Pinocchio, no per-env loop.

Per leg we work in a *leg frame* fixed to the base: x = HAA axis, y = HFE axis (the KFE axis must be
parallel to it, of either sign), z = x × y, origin at the HAA joint. In it the leg is
    foot = Rx(q_haa) · (c_x + s_x, w, c_z + s_z),   (s_z, s_x) = L1·e(α1 + q_hfe) + L2·e(α2 + q_hfe + σ q_kfe)
with e(a) = (cos a, sin a) in the (z, x) plane, c the HFE position, w the constant lateral offset
(HAA → foot along y), L1/L2 thigh/shank lengths and α1/α2 their angles (this is how a shank with an
angular offset enters), σ = ±1 the sign of the KFE axis relative to the HFE axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from legged_lbc.sim.legs import JOINTS_PER_LEG, LEGS, NUM_JOINTS

if TYPE_CHECKING:
    from legged_lbc.sim.robot import Robot

TWO_PI = 2.0 * np.pi


def _wrap_near(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The angle equal to q modulo 2π that is closest to ref."""
    return ref + np.mod(q - ref + np.pi, TWO_PI) - np.pi


@dataclass
class LegKinematics:
    """Forward / inverse kinematics of 4 legs; all per-leg constants have leading dimension 4."""

    hip_pos: np.ndarray
    """(4, 3) HAA joint origins in the base frame."""
    leg_rot: np.ndarray
    """(4, 3, 3) rows = leg-frame axes (HAA axis, HFE axis, their cross product) in base coordinates."""
    c_x: np.ndarray
    c_z: np.ndarray
    """(4,) HFE axis position in the leg frame's x–z plane."""
    w: np.ndarray
    """(4,) lateral offset HAA → foot along the HFE axis (constant under all joint motions)."""
    l1: np.ndarray
    l2: np.ndarray
    """(4,) thigh (HFE → KFE) and shank (KFE → foot) lengths in the sagittal plane."""
    a1: np.ndarray
    a2: np.ndarray
    """(4,) thigh and shank angles in the (z, x) plane at zero joint angles."""
    kfe_sign: np.ndarray
    """(4,) +1 if the KFE axis equals the HFE axis, -1 if opposite."""
    vz_sign: np.ndarray
    """(4,) branch of the HAA solution: sign of the sagittal foot height at the default pose."""
    knee_sign: np.ndarray
    """(4,) knee branch of the default pose: sign of the relative knee angle in the sagittal plane."""
    default_joint_pos: np.ndarray
    """(12,) default pose; IK angles are wrapped to within π of it."""

    def __post_init__(self) -> None:
        # Block-diagonal (12, 12) base → leg rotation: one small GEMM instead of 4 stacked 3×3 products.
        self._to_leg = np.zeros((NUM_JOINTS, NUM_JOINTS))
        for leg in range(4):
            self._to_leg[3 * leg:3 * leg + 3, 3 * leg:3 * leg + 3] = self.leg_rot[leg].T

    @classmethod
    def from_robot(cls, robot: Robot) -> LegKinematics:
        """Derive the leg geometry from `robot.pinocchio` at the neutral configuration (base at identity)."""
        import pinocchio as pin

        model = robot.pinocchio
        data = model.createData()
        q = pin.neutral(model)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
        base_inv = data.oMf[model.getFrameId(robot.cfg.base_body, pin.FrameType.BODY)].inverse()

        def joint_point_axis(name: str) -> tuple[np.ndarray, np.ndarray]:
            jid = model.getJointId(name)
            axis = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.WORLD)[3:, model.joints[jid].idx_v]
            return base_inv.act(data.oMi[jid].translation), base_inv.rotation @ (axis / np.linalg.norm(axis))

        n = robot.cfg.joint_names
        geo = {k: np.zeros(4) for k in ("c_x", "c_z", "w", "l1", "l2", "a1", "a2", "kfe_sign")}
        hip_pos, leg_rot = np.zeros((4, 3)), np.zeros((4, 3, 3))
        for leg in range(4):
            (p0, ax0), (p1, ax1), (p2, ax2) = (joint_point_axis(n[3 * leg + j]) for j in range(3))
            p3 = base_inv.act(data.oMf[model.getFrameId(robot.cfg.foot_frames[leg], pin.FrameType.BODY)].translation)
            if abs(ax0 @ ax1) > 1e-6 or np.linalg.norm(np.cross(ax1, ax2)) > 1e-6:
                raise ValueError(f"leg {leg}: analytic IK needs HAA ⟂ HFE and KFE ∥ HFE axes, "
                                 f"got {ax0}, {ax1}, {ax2}")
            rot = np.stack([ax0, ax1, np.cross(ax0, ax1)])
            d1, d2, d3 = rot @ (p1 - p0), rot @ (p2 - p1), rot @ (p3 - p2)
            hip_pos[leg], leg_rot[leg] = p0, rot
            geo["c_x"][leg], geo["c_z"][leg] = d1[0], d1[2]
            geo["w"][leg] = d1[1] + d2[1] + d3[1]
            geo["l1"][leg], geo["l2"][leg] = np.hypot(d2[0], d2[2]), np.hypot(d3[0], d3[2])
            geo["a1"][leg], geo["a2"][leg] = np.arctan2(d2[0], d2[2]), np.arctan2(d3[0], d3[2])
            geo["kfe_sign"][leg] = np.sign(ax1 @ ax2)
        q_def = np.asarray(robot.default_joint_pos, dtype=np.float64).reshape(4, 3)
        knee = np.mod(geo["kfe_sign"] * q_def[:, 2] + geo["a2"] - geo["a1"] + np.pi, TWO_PI) - np.pi
        vz = geo["c_z"] + geo["l1"] * np.cos(geo["a1"] + q_def[:, 1]) \
            + geo["l2"] * np.cos(geo["a2"] + q_def[:, 1] + geo["kfe_sign"] * q_def[:, 2])
        return cls(hip_pos=hip_pos, leg_rot=leg_rot, **geo,
                   vz_sign=np.where(vz < 0, -1.0, 1.0), knee_sign=np.where(knee < 0, -1.0, 1.0),
                   default_joint_pos=q_def.reshape(NUM_JOINTS).copy())

    # ------------------------------------------------------------------ forward
    def forward(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (N, 12) in canonical order → foot positions (N, 4, 3) in the base frame."""
        q = np.asarray(q, dtype=np.float64).reshape(-1, 4, 3)
        q0, q1, q2 = q[..., 0], q[..., 1], q[..., 2]
        t1, t2 = self.a1 + q1, self.a2 + q1 + self.kfe_sign * q2
        sx = self.c_x + self.l1 * np.sin(t1) + self.l2 * np.sin(t2)
        sz = self.c_z + self.l1 * np.cos(t1) + self.l2 * np.cos(t2)
        c0, s0 = np.cos(q0), np.sin(q0)
        leg = np.stack([sx, self.w * c0 - sz * s0, self.w * s0 + sz * c0], axis=-1)
        return self.hip_pos + (leg.reshape(-1, NUM_JOINTS) @ self._to_leg.T).reshape(-1, len(LEGS), JOINTS_PER_LEG)

    def nominal_foot_pos(self) -> np.ndarray:
        """(4, 3) foot positions in the base frame at the default pose."""
        return self.forward(self.default_joint_pos[None])[0]

    # ------------------------------------------------------------------ inverse
    def clamp_to_workspace(self, t: np.ndarray) -> np.ndarray:
        """Leg-frame targets (N, 4, 3) → the nearest reachable points (joint limits not considered).

        With q_haa unlimited the workspace is a solid of revolution about the HAA axis. In the half plane
        (X = x − c_x, r = distance from the axis) it is {r ≥ |w|, ρ_in ≤ √(X² + r²) ≤ ρ_out} with
        ρ = √(sagittal reach² + w²) — exact when c_z = 0 (true for ANYmal C and A1; otherwise an
        approximation, and `inverse` still returns a valid solution). The nearest point is the target
        itself or the nearest of four boundary pieces: outer arc, inner arc, two segments on r = |w|.
        """
        w = np.abs(self.w)
        rho_out2, rho_in2 = (self.l1 + self.l2) ** 2 + w ** 2, (self.l1 - self.l2) ** 2 + w ** 2
        big_x = t[..., 0] - self.c_x
        r = np.hypot(t[..., 1], t[..., 2])
        rho2 = big_x ** 2 + r ** 2
        outside = (r < w) | (rho2 > rho_out2) | (rho2 < rho_in2)
        if not outside.any():
            return t
        env, leg = np.nonzero(outside)  # only the (few) unreachable targets are projected
        w, big_x, r, rho2 = w[leg], big_x[env, leg], r[env, leg], rho2[env, leg]
        seg_lo, seg_hi = np.abs(self.l1 - self.l2)[leg], (self.l1 + self.l2)[leg]  # |X| of the r = |w| segments
        rho = np.sqrt(np.maximum(rho2, 1e-24))
        cands = []  # (X, r) nearest points of the four boundary pieces; unusable ones pushed far away
        for rad in (np.sqrt(rho_out2[leg]), np.sqrt(rho_in2[leg])):
            k = rad / rho
            cands.append((np.where(r * k >= w, big_x * k, 1e9), r * k))
        for sgn in (1.0, -1.0):
            cands.append((sgn * np.clip(sgn * big_x, seg_lo, seg_hi), w))
        best_x, best_r, best_d = big_x, r, np.full_like(r, np.inf)
        for cx, cr in cands:
            d = (cx - big_x) ** 2 + (cr - r) ** 2
            better = d < best_d
            best_x, best_r, best_d = np.where(better, cx, best_x), np.where(better, cr, best_r), np.minimum(d, best_d)
        # Keep the target's direction about the axis (on the axis: straight along the default foot side).
        ty, tz = t[env, leg, 1], t[env, leg, 2]
        on_axis = r < 1e-12
        r_safe = np.where(on_axis, 1.0, r)
        out = t.copy()
        out[env, leg] = np.stack([best_x + self.c_x[leg], best_r * np.where(on_axis, 0.0, ty / r_safe),
                                  best_r * np.where(on_axis, self.vz_sign[leg], tz / r_safe)], axis=-1)
        return out

    def inverse(self, foot_pos_base: np.ndarray, knee_sign: np.ndarray | None = None) -> np.ndarray:
        """Foot positions (N, 4, 3) in the base frame → joint angles (N, 12), canonical order.

        Analytic: HAA from the y–z geometry, HFE/KFE from the law of cosines. `knee_sign` (4,) of ±1
        picks the knee branch per leg (default `self.knee_sign`, that of the default pose). Targets
        out of reach are replaced by the nearest reachable point (`clamp_to_workspace`); angles are
        wrapped to within π of the default pose. Joint limits are not applied.
        """
        kappa = self.knee_sign if knee_sign is None else np.asarray(knee_sign, dtype=np.float64)
        p = np.asarray(foot_pos_base, dtype=np.float64).reshape(-1, 4, 3) - self.hip_pos
        t = self.clamp_to_workspace((p.reshape(-1, NUM_JOINTS) @ self._to_leg).reshape(-1, len(LEGS), JOINTS_PER_LEG))
        ty, tz = t[..., 1], t[..., 2]
        vz = self.vz_sign * np.sqrt(np.maximum(ty ** 2 + tz ** 2 - self.w ** 2, 0.0))
        q0 = np.arctan2(tz, ty) - np.arctan2(vz, self.w)
        ux, uz = t[..., 0] - self.c_x, vz - self.c_z
        cos_b = (ux ** 2 + uz ** 2 - self.l1 ** 2 - self.l2 ** 2) / (2.0 * self.l1 * self.l2)
        beta = kappa * np.arccos(np.clip(cos_b, -1.0, 1.0))
        q1 = np.arctan2(ux, uz) - self.a1 - np.arctan2(self.l2 * np.sin(beta), self.l1 + self.l2 * np.cos(beta))
        q2 = self.kfe_sign * (beta - self.a2 + self.a1)
        q = np.stack([q0, q1, q2], axis=-1).reshape(-1, NUM_JOINTS)
        return _wrap_near(q, self.default_joint_pos)
