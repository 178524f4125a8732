"""Mirror copies of the observation groups and the actions, for rsl_rl's symmetry extension
(`algorithm.symmetry_cfg`: data augmentation and/or the mirror loss; Mittal et al. 2024).

A mirror reflects the whole world, robot and terrain, about a vertical plane through the world origin:
left–right (`lr`) about the world x–z plane (y → −y), front–back (`fb`) about the y–z plane (x → −x). Under
the reflection S a polar vector v (velocity, gravity, force, terrain normal, foot residual) becomes S v in the
world frame and, since the base frame turns into S R S, also in the base and heading frames; an axial vector
(angular velocity) becomes −S v; the yaw flips. So world-axes terms (foot scans, normals, contact forces, the
external force) mirror exactly like base-frame ones, with the same S, whatever the heading: no yaw is needed.
Legs swap (lr: LF↔RF, LH↔RH; fb: LF↔LH, RF↔RH); joints swap with them, lr negating HAA and fb negating HFE
and KFE (ANYmal's axis conventions and X-knee layout: the default pose maps to itself, checked at `bind`).
The foot scan's circle (world axes) maps onto itself with its points permuted.

The mirror is data: `MIRROR_RULES` gives every observation term a rule (kind, stacked copies); a term without
a rule, or whose size the rule does not cover, is refused by name. Modes (`ppo.symmetry`): `off`; `lr` (×2
samples per update); `lr_fb` (×4: identity, lr, fb, both). Front–back is invalid where the task is not
front–back symmetric: stairs are forward-only, and a front–back copy of a climb is backward climbing, a task
never trained or evaluated; `bind` refuses lr_fb in an env with directional terrain.

Where a mirrored sample is not exactly a sample of the mirrored world: MuJoCo splits each heightfield cell along one
diagonal, so the mirrored heightfield's contact surface is not the mirror of the original (the observations
use the bilinear surface, which is mirror-exact); the actuator net is not an odd function, so a mirrored
joint under the net is not driven exactly as mirrored; the observation normalizer is fitted on the unmirrored
samples only (rsl_rl); rsl_rl reuses the original samples' log-probabilities for the mirrored copies, which
presumes a mirror-symmetric policy (`policy_asymmetry` measures how far one is).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch
from tensordict import TensorDict

from legged_lbc.config import ConfigError
from legged_lbc.mdp.observation_terms import (JOINT_POS_ERROR_STEPS, JOINT_VEL_HISTORY_STEPS, SCAN_POINTS,
                                              SCAN_RADIUS, ObservationLayout)
from legged_lbc.sim.legs import JOINTS_PER_LEG, LEGS
from legged_lbc.terrain.queries import scan_offsets

MODES: dict[str, tuple[str, ...]] = {"off": (), "lr": ("lr",), "lr_fb": ("lr", "fb", "lr+fb")}
"""`ppo.symmetry` → the mirror copies appended after the original samples (a composite is applied left to right)."""


@dataclass(frozen=True)
class Reflection:
    """One elementary mirror: the negated axis, the leg permutation and the per-joint signs (HAA, HFE, KFE)."""

    axis: int
    legs: tuple[int, ...]
    """Mirrored leg i takes the values of leg legs[i] (canonical order LF, RF, LH, RH)."""
    joint_sign: tuple[float, ...]


REFLECTIONS = {"lr": Reflection(1, (1, 0, 3, 2), (-1.0, 1.0, 1.0)),
               "fb": Reflection(0, (2, 3, 0, 1), (1.0, -1.0, -1.0))}

MIRROR_RULES: dict[str, tuple[str, int]] = {
    "commands": ("command", 1), "gravity": ("polar", 1), "lin_vel": ("polar", 1), "ang_vel": ("axial", 1),
    "joint_pos": ("joints", 1), "joint_vel": ("joints", 1),
    "joint_pos_error": ("joints", JOINT_POS_ERROR_STEPS), "joint_vel_history": ("joints", JOINT_VEL_HISTORY_STEPS),
    "phase": ("leg_scalar", 2), "frequency": ("leg_scalar", 1), "last_actions": ("actions", 1),
    "foot_scan": ("leg_scan", 1), "foot_normals": ("leg_vector", 1), "foot_force": ("leg_vector", 1),
    "foot_contact": ("leg_scalar", 1), "thigh_contact": ("leg_scalar", 1), "shank_contact": ("leg_scalar", 1),
    "friction": ("leg_scalar", 1), "external_force": ("polar", 1),
    "added_mass": ("scalar", 1), "com_offset": ("polar", 1), "motor_strength": ("joint_scalar", 1),
    "encoder_offset": ("joints", 1),
}
"""Observation term → (rule kind, stacked copies). Kinds: scalar (unchanged); command (vx, vy, ωz in the heading
frame); polar / axial 3-vectors; joints (12 angles, canonical order); joint_scalar (12 unsigned per-joint values);
leg_scalar (one value per leg); leg_vector (a polar 3-vector per leg); leg_scan (the 9 scan heights per foot);
actions (the action space's own mirror, `ACTION_RULES`)."""

ACTION_RULES: dict[str, tuple[str, ...]] = {"ftg": ("leg_scalar", "leg_vector"),
                                            "ftg_joint_residual": ("leg_scalar", "joints"), "joint_target": ("joints",)}
"""actions.type → its parts in order: 4 frequency offsets (per leg), then the foot residuals (x, y, z in each leg's
horizontal frame: a polar vector) or the joint offsets."""

Perm = tuple[np.ndarray, np.ndarray]
"""(index, sign): mirrored x' = x[..., index] * sign."""


def check_mode(mode: Any) -> str:
    """The mode name; `False` (YAML's bare `off`) is 'off'; anything else unknown → ConfigError (one line)."""
    if mode is False:
        return "off"
    if not isinstance(mode, str) or mode not in MODES:
        raise ConfigError(f"ppo.symmetry: unknown mode {mode!r}; valid: {', '.join(MODES)}")
    return mode


def _signs(r: Reflection, axial: bool = False) -> np.ndarray:
    s = np.ones(3)
    s[r.axis] = -1.0
    return -s if axial else s


def _per_leg(r: Reflection, index: np.ndarray, sign: np.ndarray) -> Perm:
    """A per-leg block (index, sign of one leg's k values) → the 4 legs permuted."""
    k = len(index)
    return (np.concatenate([r.legs[i] * k + index for i in range(len(LEGS))]), np.tile(sign, len(LEGS)))


def _scan_index(r: Reflection) -> np.ndarray:
    """Scan point k of a mirrored foot sees what the original foot's point at S·offset_k saw."""
    off = scan_offsets(SCAN_RADIUS, SCAN_POINTS)
    mirrored = off * np.delete(_signs(r), 2)
    dist = np.linalg.norm(mirrored[:, None] - off[None], axis=2)
    if not np.all(dist.min(axis=1) < 1e-9):
        raise ConfigError("symmetry: the foot scan pattern is not mirror-symmetric (terrain/queries.py scan_offsets)")
    return dist.argmin(axis=1)


def block(kind: str, r: Reflection, action_type: str = "ftg") -> Perm:
    """(index, sign) of one copy of a rule kind under reflection `r`."""
    if kind == "scalar":
        return np.arange(1), np.ones(1)
    if kind == "command":
        s = _signs(r)
        s[2] = -1.0    # ωz is axial
        return np.arange(3), s
    if kind in ("polar", "axial"):
        return np.arange(3), _signs(r, axial=kind == "axial")
    if kind == "joints":
        return _per_leg(r, np.arange(JOINTS_PER_LEG), np.asarray(r.joint_sign))
    if kind == "joint_scalar":
        return _per_leg(r, np.arange(JOINTS_PER_LEG), np.ones(JOINTS_PER_LEG))
    if kind == "leg_scalar":
        return _per_leg(r, np.zeros(1, dtype=np.int64), np.ones(1))
    if kind == "leg_vector":
        return _per_leg(r, np.arange(3), _signs(r))
    if kind == "leg_scan":
        return _per_leg(r, _scan_index(r), np.ones(SCAN_POINTS + 1))
    if kind == "actions":
        if action_type not in ACTION_RULES:
            raise ConfigError(f"symmetry: actions.type '{action_type}' has no mirror; valid: {list(ACTION_RULES)}")
        return concat([block(k, r) for k in ACTION_RULES[action_type]])
    raise ConfigError(f"symmetry: unknown mirror rule kind '{kind}'")


def concat(parts: list[Perm]) -> Perm:
    """Blocks side by side (each block's indices shifted past the previous ones)."""
    index, sign, start = [], [], 0
    for i, s in parts:
        index.append(i + start)
        sign.append(s)
        start += len(i)
    return np.concatenate(index).astype(np.int64), np.concatenate(sign)


def compose(first: Perm, second: Perm) -> Perm:
    """`second` applied after `first`: x[i1][i2] · s1[i2] · s2."""
    return first[0][second[0]], first[1][second[0]] * second[1]


def group_perm(layout: ObservationLayout, group: str, r: Reflection, action_type: str,
               rules: dict[str, tuple[str, int]]) -> Perm:
    """(index, sign) over a whole group; a term without a rule or of a size its rule does not cover → ConfigError."""
    parts = []
    for term in layout.groups[group]:
        if term.name not in rules:
            raise ConfigError(f"symmetry: observation term '{group}.{term.name}' has no mirror rule "
                              f"(legged_lbc/learning/symmetry.py MIRROR_RULES)")
        kind, copies = rules[term.name]
        one = block(kind, r, action_type)
        if len(one[0]) * copies != term.size:
            raise ConfigError(f"symmetry: observation term '{group}.{term.name}' has size {term.size}, its mirror "
                              f"rule '{kind}' x {copies} covers {len(one[0]) * copies}")
        parts.extend([one] * copies)
    return concat(parts)


def transform_block(kind: str, name: str, action_type: str = "ftg") -> Perm:
    """(index, sign) of one copy of a rule kind under a transform name ('lr', 'fb', 'lr+fb')."""
    return _transform(name, lambda r: block(kind, r, action_type))


def _transform(name: str, make: Callable[[Reflection], Perm]) -> Perm:
    """A (possibly composite, 'lr+fb') transform from its elementary reflections."""
    steps = [make(REFLECTIONS[n]) for n in name.split("+")]
    out = steps[0]
    for nxt in steps[1:]:
        out = compose(out, nxt)
    return out


class ObservationMirror:
    """The mirror copies of every observation group of a layout and of the actions, as index/sign arrays."""

    def __init__(self, layout: ObservationLayout, action_type: str, mode: str,
                 rules: dict[str, tuple[str, int]] | None = None) -> None:
        self.mode = check_mode(mode)
        self.transforms = MODES[self.mode]
        rules = MIRROR_RULES if rules is None else rules
        self.groups: dict[str, list[Perm]] = {
            g: [_transform(t, lambda r, g=g: group_perm(layout, g, r, action_type, rules)) for t in self.transforms]
            for g in layout.groups}
        self.actions = [transform_block("actions", t, action_type) for t in self.transforms]
        self._torch: dict = {}

    @property
    def copies(self) -> int:
        """Samples per original sample after augmentation (the original included)."""
        return 1 + len(self.transforms)

    def mirror(self, x: np.ndarray, perm: Perm) -> np.ndarray:
        """One mirror copy of (..., size) numpy values."""
        return x[..., perm[0]] * perm[1]

    def _apply(self, x: torch.Tensor, perm: Perm) -> torch.Tensor:
        key = (id(perm), x.dtype, x.device)
        if key not in self._torch:
            self._torch[key] = (torch.from_numpy(perm[0]).to(x.device), torch.from_numpy(perm[1]).to(x.device, x.dtype))
        index, sign = self._torch[key]
        return x[..., index] * sign

    def augment_obs(self, obs: TensorDict) -> TensorDict:
        """(B) groups → (copies × B): the originals first, then each mirror copy."""
        out = {}
        for key in obs.keys():
            if key not in self.groups:
                raise ConfigError(f"symmetry: observation group '{key}' has no mirror (layout groups: "
                                  f"{list(self.groups)})")
            v = obs[key]
            out[key] = torch.cat([v] + [self._apply(v, p) for p in self.groups[key]], dim=0)
        return TensorDict(out, batch_size=[obs.batch_size[0] * self.copies], device=obs.device)

    def augment_actions(self, actions: torch.Tensor) -> torch.Tensor:
        return torch.cat([actions] + [self._apply(actions, p) for p in self.actions], dim=0)


class SymmetryAugmentation:
    """rsl_rl's `data_augmentation_func(env, obs, actions) -> (obs, actions)` (either may be None) for a mode;
    the mirror is built from the env's observation layout and action type by `bind` (or at the first call)."""

    def __init__(self, mode: str) -> None:
        self.mode = check_mode(mode)
        self.mirror: ObservationMirror | None = None

    def bind(self, env) -> ObservationMirror:
        """Build and check the mirror for `env` (a LeggedEnv): its default pose must map to itself, and a
        front–back mode is refused in an env with directional (forward-only) terrain."""
        if "fb" in self.mode and bool(np.any(env.terrain_stage.directional)):
            raise ConfigError(f"ppo.symmetry={self.mode}: front–back mirrors are invalid on directional terrain "
                              f"('{env.cfg.terrain}': stairs are forward-only, a mirrored climb is backward); use lr")
        mirror = ObservationMirror(env.observation_layout(), env.cfg.actions.type, self.mode)
        q0 = np.asarray(env.robot.default_joint_pos, dtype=np.float64)
        for name in mirror.transforms:
            joints = transform_block("joints", name)
            if not np.allclose(mirror.mirror(q0, joints), q0, atol=1e-9):
                raise ConfigError(f"symmetry: the {name} mirror does not map robot '{env.cfg.robot}''s default pose "
                                  f"to itself (joint sign conventions differ from ANYmal's)")
        self.mirror = mirror
        return mirror

    def __call__(self, env=None, obs: TensorDict | None = None,
                 actions: torch.Tensor | None = None) -> tuple[TensorDict | None, torch.Tensor | None]:
        mirror = self.mirror if self.mirror is not None else self.bind(env)
        return (None if obs is None else mirror.augment_obs(obs),
                None if actions is None else mirror.augment_actions(actions))


def policy_asymmetry(policy: Callable[[TensorDict], torch.Tensor], obs: TensorDict,
                     mirror: ObservationMirror) -> dict[str, float]:
    """‖π(M o) − M π(o)‖ / ‖π(o)‖ over the batch, per transform (0: a mirror-symmetric policy); with FTG actions
    also for the frequency offsets (first 4) and the foot residuals apart."""
    b = obs.batch_size[0]
    with torch.inference_mode():
        act = policy(obs)
        on_mirrored = policy(mirror.augment_obs(obs))[b:]
    mirrored = mirror.augment_actions(act)[b:]
    out: dict[str, float] = {}
    for k, name in enumerate(mirror.transforms):
        diff, ref = on_mirrored[k * b:(k + 1) * b] - mirrored[k * b:(k + 1) * b], act
        out[name] = float(diff.norm() / ref.norm().clamp_min(1e-12))
        if act.shape[1] == 16:
            out[f"{name}_frequency"] = float(diff[:, :4].norm() / ref[:, :4].norm().clamp_min(1e-12))
            out[f"{name}_residual"] = float(diff[:, 4:].norm() / ref[:, 4:].norm().clamp_min(1e-12))
    return out
