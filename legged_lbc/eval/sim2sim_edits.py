"""Edits of the other model's physics for sim-to-sim ablations (`scripts/sim2sim.py --edit KEY=VALUE`): which of
its properties makes a policy track worse there. Applied to the compiled model of `load_foreign_robot` (feet and
policy joints as it found them) before any env copies it; the file on disk is never changed.

Keys (`MODEL_EDITS`): foot.friction (slide, torsional [m], rolling [m]), foot.solimp (5 numbers, or 'default':
MuJoCo's 0.9 0.95 0.001 0.5 2), joint.damping, joint.frictionloss, joint.armature (the policy joints),
option.cone (pyramidal | elliptic), option.impratio."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from legged_lbc.config import ConfigError

MUJOCO_DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}


@dataclass(frozen=True)
class ModelEdit:
    size: int
    """How many numbers the value holds (0: a name)."""
    apply: Callable[[object, object], None]
    """(ForeignRobot, parsed value) → None: writes the value into robot.model."""


def _set_feet(field: str):
    def apply(robot, value) -> None:
        getattr(robot.model, field)[robot.foot_geoms] = value
    return apply


def _set_joints(field: str):
    def apply(robot, value) -> None:
        getattr(robot.model, field)[robot.qvel_idx] = value[0]
    return apply


def _set_cone(robot, value) -> None:
    robot.model.opt.cone = CONES[value]


def _set_impratio(robot, value) -> None:
    robot.model.opt.impratio = value[0]


MODEL_EDITS: dict[str, ModelEdit] = {
    "foot.friction": ModelEdit(3, _set_feet("geom_friction")),
    "foot.solimp": ModelEdit(5, _set_feet("geom_solimp")),
    "joint.damping": ModelEdit(1, _set_joints("dof_damping")),
    "joint.frictionloss": ModelEdit(1, _set_joints("dof_frictionloss")),
    "joint.armature": ModelEdit(1, _set_joints("dof_armature")),
    "option.cone": ModelEdit(0, _set_cone),
    "option.impratio": ModelEdit(1, _set_impratio),
}


def parse_edits(items: list[str]) -> dict[str, str]:
    """['KEY=VALUE', ...] → {KEY: VALUE}, every key and value checked (ConfigError, one line)."""
    edits = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--edit '{item}': expected KEY=VALUE, e.g. foot.friction=0.8,0.005,0.0001")
        _parse_value(key.strip(), value.strip())
        edits[key.strip()] = value.strip()
    return edits


def _parse_value(key: str, value: str):
    if key not in MODEL_EDITS:
        raise ConfigError(f"--edit: unknown key '{key}'; valid: {', '.join(MODEL_EDITS)}")
    edit = MODEL_EDITS[key]
    if edit.size == 0:
        if value not in CONES:
            raise ConfigError(f"--edit {key}: '{value}' is not one of {', '.join(CONES)}")
        return value
    if key == "foot.solimp" and value == "default":
        return np.array(MUJOCO_DEFAULT_SOLIMP)
    try:
        numbers = np.array([float(x) for x in value.split(",")])
    except ValueError:
        numbers = np.array([])
    if numbers.size != edit.size or not np.all(np.isfinite(numbers)) or np.any(numbers < 0):
        raise ConfigError(f"--edit {key}: expected {edit.size} comma-separated non-negative number(s), got '{value}'")
    return numbers


def apply_edits(robot, edits: dict[str, str]) -> dict[str, str]:
    """Write `edits` into `robot.model` (a `ForeignRobot`); returns them, for the report."""
    for key, value in edits.items():
        MODEL_EDITS[key].apply(robot, _parse_value(key, value))
    return dict(edits)
