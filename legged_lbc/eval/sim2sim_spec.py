"""MjSpec edits that prepare another MuJoCo model of the policy's robot for sim-to-sim evaluation
(`legged_lbc/eval/sim2sim_model.py` fits it to the policy, `legged_lbc/eval/sim2sim.py` runs it). The file on
disk is never changed.

- every actuator of a policy joint becomes a torque motor `lbc_<joint>` (gain 1, no bias, gear 1), the control
  range ± the policy's effort limit, in canonical order (the env's `ActuatorStage` then drives them: MuJoCo servos
  for ideal PD, the compiled net callback, or numpy models between physics steps); other actuators are made inert;
- `nuserdata` for the net callback's per-env tags; contact sensors on the base, feet, thighs and shanks against
  the world body only (self-contacts the other model allows are not falls);
- on flat ground a plane is added if the model has none; on terrain the model's planes are switched off and the
  terrain stage's heightfield geom is added (one tile per env, written per episode as the env does).

Nothing is deleted: `MjSpec.delete` corrupted the heap on URDF-built specs in MuJoCo 4.0.1 (deleting one of
`build_spec`'s actuators, then compiling: "corrupted size vs. prev_size"), so actuators are edited in place and
unwanted planes switched off (no contacts, invisible).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from legged_lbc.sim.batched import CALLBACK_USERDATA
from legged_lbc.sim.legs import LEGS

_FREE, _HINGE = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_HINGE)


class Sim2SimError(ValueError):
    """The other model cannot run the policy (missing joints, no free base, another leg layout, ...)."""


def colliding(model: mujoco.MjModel, g: int) -> bool:
    return bool(model.geom_contype[g] or model.geom_conaffinity[g])


def _free_base(spec: mujoco.MjSpec, path: Path) -> mujoco.MjsBody:
    free = [j for j in spec.joints if int(j.type) == _FREE]
    if len(free) != 1:
        raise Sim2SimError(f"{path}: the robot needs exactly one free joint (its floating base); found {len(free)}")
    return free[0].parent


def check_joints(spec: mujoco.MjSpec, joint_names: list[str], path: Path | str) -> None:
    """Raise Sim2SimError listing the policy joints the model lacks (by name) or has as non-hinge joints."""
    have = {j.name: j for j in spec.joints}
    missing = [n for n in joint_names if n not in have]
    if missing:
        raise Sim2SimError(f"{path} lacks the policy's joints {missing} (policy joints, canonical order: "
                           f"{joint_names}; the model's joints: {sorted(n for n in have if n)})")
    wrong = [n for n in joint_names if int(have[n].type) != _HINGE]
    if wrong:
        raise Sim2SimError(f"{path}: the policy's joints {wrong} are not hinge joints there")


def read_spec(source: str | Path | mujoco.MjSpec) -> tuple[mujoco.MjSpec, str]:
    """(spec, its name for messages) from an MJCF path or an MjSpec (used as it is, and edited)."""
    if isinstance(source, mujoco.MjSpec):
        return source, source.modelname or "the given MjSpec"
    path = Path(source)
    if not path.is_file():
        raise Sim2SimError(f"MJCF file '{path}' does not exist")
    try:
        return mujoco.MjSpec.from_file(str(path)), str(path)
    except Exception as exc:   # MuJoCo raises ValueError with the parser's message
        raise Sim2SimError(f"cannot read MJCF '{path}': {exc}") from None


def _torque_motors(spec: mujoco.MjSpec, joint_names: list[str], effort_limit: np.ndarray) -> None:
    """Turn the model's actuators into torque motors: the first actuator of each policy joint becomes the motor
    `lbc_<joint>` (gain 1, no bias or dynamics, gear 1, control range ± the effort limit), every other actuator
    is made inert (zero gain and bias); a policy joint without an actuator gets a new one. (Actuators are edited,
    not deleted: `MjSpec.delete` of an actuator corrupts the heap in MuJoCo 4.0.1 on URDF-built specs.)"""
    limits = dict(zip(joint_names, (float(x) for x in effort_limit)))
    for act in spec.actuators:
        name = act.target if int(act.trntype) == int(mujoco.mjtTrn.mjTRN_JOINT) else None
        taken = any(a.name == f"lbc_{name}" for a in spec.actuators)
        motor = name in limits and (act.name == f"lbc_{name}" or not taken)
        act.dyntype, act.gaintype, act.biastype = (mujoco.mjtDyn.mjDYN_NONE, mujoco.mjtGain.mjGAIN_FIXED,
                                                   mujoco.mjtBias.mjBIAS_NONE)
        act.dynprm = np.zeros(len(act.dynprm))
        act.gainprm = np.zeros(len(act.gainprm))
        act.biasprm = np.zeros(len(act.biasprm))
        act.actlimited, act.forcelimited = False, False
        if motor:
            act.name = f"lbc_{name}"
            act.gainprm = np.eye(1, len(act.gainprm)).ravel()
            act.gear = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            act.ctrllimited = True
            act.ctrlrange = [-limits[name], limits[name]]
        else:
            act.ctrllimited = False
    have = {a.name for a in spec.actuators}
    for name in joint_names:
        if f"lbc_{name}" not in have:
            act = spec.add_actuator(name=f"lbc_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.ctrllimited = True
            act.ctrlrange = [-limits[name], limits[name]]


def build_foreign_spec(source: str | Path | mujoco.MjSpec, joint_names: list[str], effort_limit: np.ndarray,
                       terrain_stage=None, timestep: float | None = None) -> tuple[mujoco.MjSpec, str, bool]:
    """The other model's MjSpec with our actuators, ground (a plane, or `terrain_stage`'s heightfield geom) and
    `nuserdata`; returns (spec, the base body's name, whether a floor plane was added)."""
    spec, path = read_spec(source)
    check_joints(spec, joint_names, path)
    base = _free_base(spec, path)
    if timestep is not None:
        spec.option.timestep = float(timestep)
    spec.nuserdata = max(int(spec.nuserdata), CALLBACK_USERDATA)
    _torque_motors(spec, joint_names, effort_limit)
    if not any(m.name == "grid" for m in spec.materials):     # the terrain stage's hfield geom names it
        spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                         rgb1=[0.62, 0.64, 0.66], rgb2=[0.53, 0.55, 0.58], mark=mujoco.mjtMark.mjMARK_EDGE,
                         markrgb=[0.78, 0.8, 0.82], width=256, height=256)
        spec.add_material(name="grid", textures=["", "grid"], texrepeat=[1, 1], texuniform=True, reflectance=0.0)
    # world geoms collide with every robot geom that collides with anything
    robot_bits = 0
    for g in spec.geoms:
        if g.parent.name != "world":
            robot_bits |= int(g.contype) | int(g.conaffinity)
    robot_bits = robot_bits or 1
    planes = [g for g in spec.worldbody.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
    added = False
    if terrain_stage is not None and terrain_stage.heightfield:
        for g in planes:    # switched off rather than deleted (MjSpec.delete corrupts URDF-built specs in 4.0.1)
            g.contype, g.conaffinity, g.rgba = 0, 0, [0.0, 0.0, 0.0, 0.0]
        terrain_stage.add_to_spec(spec)
        ground = [g for g in spec.worldbody.geoms if g.type == mujoco.mjtGeom.mjGEOM_HFIELD]
    elif planes:
        ground = planes
    else:
        ground = [spec.worldbody.add_geom(name="lbc_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                                          material="grid")]
        added = True
    for g in ground:
        g.contype = g.conaffinity = robot_bits
    if not any(int(light.type) == int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL) for light in spec.lights):
        spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                                 castshadow=False)
    if not base.name:
        base.name = "lbc_base"
    free = [j for j in base.joints if int(j.type) == _FREE][0]
    if not free.name:     # renderers map joints by name
        free.name = "lbc_root"
    return spec, base.name, added


def show_collision_geoms(spec: mujoco.MjSpec) -> None:
    """For videos of another model: its colliding robot geoms in visible group 0, coloured like ours (dark grey
    base, orange legs, black spheres)."""
    base = _free_base(spec, spec.modelname).name
    for g in spec.geoms:
        if g.parent.name == "world" or not (int(g.contype) or int(g.conaffinity)):
            continue
        g.group = 0
        g.material = ""
        if g.parent.name == base:
            g.rgba = [0.25, 0.25, 0.28, 1.0]
        elif g.type == mujoco.mjtGeom.mjGEOM_SPHERE:
            g.rgba = [0.1, 0.1, 0.1, 1.0]
        else:
            g.rgba = [0.9, 0.45, 0.1, 1.0]


def _name_geom(spec: mujoco.MjSpec, model: mujoco.MjModel, g: int, default: str) -> str:
    """The name of compiled geom `g` in `spec` (given `default` if it has none): found as the k-th geom of its body."""
    if model.geom(g).name:
        return model.geom(g).name
    b = int(model.geom_bodyid[g])
    body = spec.body(model.body(b).name) if model.body(b).name else None
    if body is None:
        raise Sim2SimError(f"geom {g} of an unnamed body cannot be given a contact sensor; name its body")
    body.geoms[g - int(model.body_geomadr[b])].name = default
    return default


def add_contact_sensors(spec: mujoco.MjSpec, model: mujoco.MjModel, base: int, foot_geoms: np.ndarray,
                         leg_bodies: dict[str, list[int]]) -> None:
    """Contact sensors against the world body: base (found), feet (found + net force), and each other colliding
    geom of the thigh and shank bodies (found). Geoms are named first where they have no name."""
    world = dict(reftype=mujoco.mjtObj.mjOBJ_BODY, refname="world")
    spec.add_sensor(name="lbc_contact_base", type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_BODY,
                    objname=model.body(base).name, intprm=[1, 1, 1], **world)
    for leg, g in zip(LEGS, foot_geoms):
        name = _name_geom(spec, model, g, f"lbc_foot_{leg}")
        spec.add_sensor(name=f"lbc_contact_foot_{leg}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=name, intprm=[1 | 2, 3, 1], **world)
    for part in ("thigh", "shank"):
        for leg, b in zip(LEGS, leg_bodies[part]):
            for g in np.flatnonzero(model.geom_bodyid == b):
                if g in foot_geoms or not colliding(model, g):
                    continue
                name = _name_geom(spec, model, g, f"lbc_{part}_{leg}_{g}")
                spec.add_sensor(name=f"lbc_contact_{part}_{leg}_{g}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                                objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=name, intprm=[1, 1, 1], **world)
