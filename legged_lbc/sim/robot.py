"""Robot descriptions: one YAML per robot → a MuJoCo model (via MjSpec) and a Pinocchio model of one URDF.

The canonical joint order everywhere in legged_lbc is the YAML's `joint_names`: legs LF, RF, LH, RH,
joints HAA, HFE, KFE. `Robot` holds the index maps from that order to MuJoCo qpos/qvel/ctrl and to
Pinocchio q/v, so no other module needs to know how either library orders joints.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from legged_lbc import REPO_ROOT
from legged_lbc.sim.assets import find_urdf
from legged_lbc.config import ConfigError, load_config
from legged_lbc.sim.batched import CALLBACK_USERDATA
from legged_lbc.sim.legs import LEGS

if TYPE_CHECKING:
    import pinocchio

ROBOTS_DIR = REPO_ROOT / "robots"

# Collision filtering: robot geoms collide with the world only, never with each other.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 2


@dataclass
class RobotConfig:
    """What legged_lbc needs to know about a quadruped beyond its URDF."""

    name: str
    urdf: str
    """Path of the URDF relative to example-robot-data's robots/ folder."""
    joint_names: list[str]
    """12 actuated joints in canonical order (LF, RF, LH, RH) × (HAA, HFE, KFE)."""
    foot_frames: list[str]
    """4 foot links (canonical leg order); a site is put at each link's origin."""
    base_body: str
    """Root link: gets the free joint."""
    base_collision_bodies: list[str] = field(default_factory=list)
    """Links whose geoms are kept as the base's collision set (default: base_body)."""
    thigh_bodies: list[str] = field(default_factory=list)
    shank_bodies: list[str] = field(default_factory=list)
    default_joint_pos: list[float] = field(default_factory=lambda: [0.0] * 12)
    init_base_height: float = 0.5
    kp: float = 80.0
    kd: float = 2.0
    armature: float = 0.0
    joint_damping: float = 0.0

    def validate(self) -> None:
        """Check list lengths; the message names the key."""
        for key, n in (("joint_names", 12), ("foot_frames", 4), ("default_joint_pos", 12)):
            if len(getattr(self, key)) != n:
                raise ConfigError(f"robot '{self.name}': '{key}' must have {n} entries, got {len(getattr(self, key))}")
        for key in ("thigh_bodies", "shank_bodies"):
            if getattr(self, key) and len(getattr(self, key)) != 4:
                raise ConfigError(f"robot '{self.name}': '{key}' must list 4 bodies (LF, RF, LH, RH)")


@dataclass
class SimConfig:
    """Physics settings applied to the compiled MuJoCo model."""

    timestep: float = 0.005
    iterations: int = 50
    ls_iterations: int = 50
    """Newton line search: with 10 iterations loaded feet sank through the floor (measured); at 50 the
    solver converges in ~1 iteration and the robot stands steady to 0.1 mm."""
    impratio: float = 10.0
    """Friction-to-normal impedance ratio. Pyramidal cones, measured: at 1 the standing robot's feet creep
    outwards (2.4 cm in 4 s), at 10 it drifts 6.6 mm, at 100 0.75 mm; but at 100 the flat teacher (trained
    with elliptic cones) no longer walked on a heightfield with the rough config's randomization (0 % vs 31 %
    success at 10 and 56 % with elliptic cones, hills amplitude 0.2)."""
    cone: str = "pyramidal"
    """On heightfields (4-8 contacts per foot) the elliptic cone spent 246 of 273 us per step in the
    constraint solver; pyramidal at impratio 10 steps 3.5x faster there (3.3k -> 11.4k steps/s on a stairs
    tile, 4.7k -> 17.4k on hills); on the plane the flat teacher tracks as well (0.126 vs 0.124 m/s)."""
    foot_friction: float = 0.8
    ground_friction: float = 1.0
    tolerance: float = 1e-8
    """The constraint solver stops once its cost improves by less than this (MuJoCo's `opt.tolerance`)."""
    body_condim: int = 3
    """Contact dimensionality of the non-foot collision geoms (base, thighs, shanks) against the ground: 3
    (friction) or 1 (frictionless: 1 row per contact point instead of 4 pyramid edges). At 1 these geoms get
    priority 1, since MuJoCo otherwise takes the larger condim of the two geoms (the ground's 3)."""
    multiccd: bool = True
    """MuJoCo's multi-point convex collision (on by default in MuJoCo 4; false sets `mjDSBL_MULTICCD`): several
    contact points per convex pair instead of one."""

    def validate(self) -> None:
        if self.cone not in ("elliptic", "pyramidal"):
            raise ConfigError(f"sim.cone must be 'elliptic' or 'pyramidal', got '{self.cone}'")
        if self.body_condim not in (1, 3):
            raise ConfigError(f"sim.body_condim must be 1 (frictionless) or 3 (friction), got {self.body_condim}")
        if not 0.0 <= self.tolerance < 1.0:
            raise ConfigError(f"sim.tolerance must be in [0, 1), got {self.tolerance}")


def available_robots() -> list[str]:
    """Names of the robot YAMLs in robots/."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.yaml"))


def load_robot_config(name_or_path: str) -> RobotConfig:
    """Load robots/<name>.yaml (or a YAML path); unknown names list the available robots."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = ROBOTS_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ConfigError(f"unknown robot '{name_or_path}'; available robots: {available_robots()} "
                          f"(or pass the path of a robot YAML)")
    return load_config(RobotConfig, path)


def _repair_inertia(body: mujoco.MjsBody) -> bool:
    """Make a body's URDF inertia physical; return True if it was changed.

    Some links of the ANYmal C URDF in example-robot-data (the `hatch`, the depth cameras) declare full
    inertia tensors that are not positive definite (e.g. all six entries 0.001), which MuJoCo rightly
    refuses. Such a tensor is replaced by its diagonal, raised where needed to satisfy the triangle
    inequality. The links are tiny; this changes no dynamics that matter.
    """
    if not body.explicitinertial or np.isnan(body.fullinertia[0]):
        return False
    ixx, iyy, izz, ixy, ixz, iyz = body.fullinertia
    full = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    eig = np.linalg.eigvalsh(full)
    if eig.min() > 0 and eig[0] + eig[1] >= eig[2]:
        return False
    diag = np.maximum(np.array([ixx, iyy, izz]), 1e-6)
    diag = np.maximum(diag, 0.5 * diag.max())  # triangle inequality
    body.fullinertia = [np.nan, 0, 0, 0, 0, 0]
    body.inertia = diag
    body.quat = [1, 0, 0, 0]
    return True


def build_spec(cfg: RobotConfig, sim: SimConfig, with_floor: bool = True) -> mujoco.MjSpec:
    """Return an MjSpec of the robot: no visuals, repaired inertias, free base, torque motors,
    foot sites, simplified collisions (foot spheres, base/thigh/shank shapes, no self-collision)."""
    spec = mujoco.MjSpec.from_file(str(find_urdf(cfg.urdf)))  # the URDF parser drops <visual> (.dae meshes)
    if spec.meshes:
        raise ConfigError(f"robot '{cfg.name}': {cfg.urdf} has mesh collision geometry; legged_lbc needs primitives")
    spec.compiler.discardvisual = False  # keep our own rendering materials (see _add_visual_style)
    spec.compiler.fusestatic = True
    # Inertias come from the URDF only: links without <inertial> (e.g. ANYmal's `base`) must not get
    # a mass computed from their collision geoms.
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = sim.timestep
    spec.option.iterations = sim.iterations
    spec.option.ls_iterations = sim.ls_iterations
    spec.option.impratio = sim.impratio
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if sim.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.option.tolerance = sim.tolerance
    if not sim.multiccd:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_MULTICCD

    bodies = {b.name: b for b in spec.bodies}
    for name in [cfg.base_body, *cfg.foot_frames, *cfg.thigh_bodies, *cfg.shank_bodies, *cfg.base_collision_bodies]:
        if name not in bodies:
            raise ConfigError(f"robot '{cfg.name}': body '{name}' is not a link of {cfg.urdf}")
    for body in spec.bodies:
        _repair_inertia(body)

    keep: dict[str, str] = {}  # body name -> collision group name prefix
    for b in cfg.base_collision_bodies or [cfg.base_body]:
        keep[b] = "base"
    for leg, b in zip(LEGS, cfg.thigh_bodies):
        keep[b] = f"thigh_{leg}"
    for leg, b in zip(LEGS, cfg.shank_bodies):
        keep[b] = f"shank_{leg}"
    feet = dict(zip(cfg.foot_frames, LEGS))
    for body in spec.bodies:
        for i, geom in enumerate(list(body.geoms)):
            if body.name in feet and geom.type == mujoco.mjtGeom.mjGEOM_SPHERE:
                geom.name = f"foot_{feet[body.name]}"
                geom.friction = [sim.foot_friction, 0.005, 0.0001]
            elif body.name in keep:
                geom.name = f"{keep[body.name]}_{i}"
                geom.condim = sim.body_condim
                geom.priority = 1 if sim.body_condim != 3 else 0
            else:  # not in the simplified collision set: kept for rendering only, collides with nothing
                geom.contype, geom.conaffinity, geom.group = 0, 0, 1
                geom.rgba = [0.9, 0.45, 0.1, 1.0] if body.name in feet else [0.3, 0.3, 0.33, 1.0]
                continue
            geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
        if body.name in feet:
            body.add_site(name=f"foot_{feet[body.name]}", pos=[0, 0, 0])

    _add_contact_sensors(spec)
    base = bodies[cfg.base_body]
    base.add_freejoint(name="root")
    base.pos = [0, 0, cfg.init_base_height]
    joints = {j.name: j for j in spec.joints}
    for name in cfg.joint_names:
        if name not in joints:
            raise ConfigError(f"robot '{cfg.name}': joint '{name}' is not in {cfg.urdf}; joints: {sorted(joints)}")
        joints[name].armature = cfg.armature
        joints[name].damping = [cfg.joint_damping, 0.0, 0.0]
    limits = _urdf_effort_limits(find_urdf(cfg.urdf))
    for name in cfg.joint_names:
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.ctrllimited = True
        act.ctrlrange = [-limits[name], limits[name]]
    _add_visual_style(spec)
    spec.nuserdata = CALLBACK_USERDATA   # per-env tags for physics-step callbacks (legged_lbc/sim/batched.py)
    if with_floor:
        floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                                        material="grid")
        floor.contype, floor.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
        floor.friction = [sim.ground_friction, 0.005, 0.0001]
    spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    return spec


def _add_visual_style(spec: mujoco.MjSpec) -> None:
    """Rendering settings only (no effect on physics): a soft checker floor material with 1 m lines, a sky,
    lights, grey base, orange legs; and what keeps a 640x480 frame cheap on software EGL (llvmpipe).

    Measured with mujoco.Renderer at 640x480 on the 2-core CPU's llvmpipe, beside a training run (ms per
    frame, flat / stairs): the former style (4x multisampling, floor reflectance 0.1, a shadow-casting sun with
    a 4096² map) 197 / 135; without multisampling 121 / 85; without the shadow 77 / 49; with a 1024² map
    136 / 106; without reflection 165 / 138; without all three 19 / 22 (Menagerie's ANYmal C, no floor: 8).
    Shadows and MSAA are whole extra passes over every pixel (and over the heightfield's 51k triangles) on a
    software rasterizer, so: no multisampling, no reflection, no shadows."""
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 1024          # used only where a renderer turns shadows back on
    spec.default.light.castshadow = False          # lights added after this (build_spec's sun) cast none
    spec.default.light.diffuse = [0.6, 0.6, 0.6]
    spec.default.light.specular = [0.1, 0.1, 0.1]
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.05, 0.05, 0.05]
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.62, 0.64, 0.66], rgb2=[0.53, 0.55, 0.58], mark=mujoco.mjtMark.mjMARK_EDGE,
                     markrgb=[0.78, 0.8, 0.82], width=256, height=256)
    spec.add_material(name="grid", textures=["", "grid"], texrepeat=[1, 1], texuniform=True, reflectance=0.0,
                      specular=0.1, shininess=0.1)
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.55, 0.7, 0.9], rgb2=[0.92, 0.94, 0.97], width=128, height=128)
    for geom in [g for b in spec.bodies for g in b.geoms]:
        if geom.name.startswith("base"):
            geom.rgba = [0.25, 0.25, 0.28, 1.0]
        elif geom.name.startswith(("thigh", "shank")):
            geom.rgba = [0.9, 0.45, 0.1, 1.0]
        elif geom.name.startswith("foot"):
            geom.rgba = [0.1, 0.1, 0.1, 1.0]


def _add_contact_sensors(spec: mujoco.MjSpec) -> None:
    """One MuJoCo contact sensor per kept collision geom: feet report found + net force (4 values),
    base/thigh/shank geoms report whether they touch anything (1 value)."""
    found, force, netforce, mindist = 1, 2, 3, 1
    for geom in [g for b in spec.bodies for g in b.geoms]:
        if not geom.name:
            continue
        is_foot = geom.name.startswith("foot_")
        spec.add_sensor(name=f"contact_{geom.name}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=geom.name,
                        intprm=[found | force if is_foot else found, netforce if is_foot else mindist, 1])


def _urdf_effort_limits(urdf: Path) -> dict[str, float]:
    """Joint name → effort limit [N·m] read from the URDF's <limit effort=...>."""
    import xml.etree.ElementTree as ET

    out = {}
    for joint in ET.parse(urdf).getroot().iter("joint"):
        limit = joint.find("limit")
        if limit is not None and "effort" in limit.attrib:
            out[joint.attrib["name"]] = float(limit.attrib["effort"])
    return out


@dataclass
class Robot:
    """A compiled robot: MuJoCo model, Pinocchio model and the canonical-order index maps."""

    cfg: RobotConfig
    sim_cfg: SimConfig
    model: mujoco.MjModel
    spec: mujoco.MjSpec = dataclasses.field(repr=False)

    @cached_property
    def qpos_idx(self) -> np.ndarray:
        """MuJoCo qpos index of each canonical joint."""
        return np.array([self.model.jnt_qposadr[self.model.joint(n).id] for n in self.cfg.joint_names])

    @cached_property
    def qvel_idx(self) -> np.ndarray:
        """MuJoCo qvel index of each canonical joint."""
        return np.array([self.model.jnt_dofadr[self.model.joint(n).id] for n in self.cfg.joint_names])

    @cached_property
    def ctrl_idx(self) -> np.ndarray:
        """MuJoCo actuator index of each canonical joint (actuators are created in canonical order)."""
        return np.array([self.model.actuator(n).id for n in self.cfg.joint_names])

    @property
    def num_joints(self) -> int:
        return len(self.cfg.joint_names)

    @property
    def num_feet(self) -> int:
        return len(LEGS)

    @cached_property
    def foot_clearance(self) -> float:
        """Height of a foot frame's origin above the bottom of its collision sphere, at the default pose."""
        m, d = self.model, mujoco.MjData(self.model)
        d.qpos[self.qpos_idx] = self.default_joint_pos
        mujoco.mj_kinematics(m, d)
        g = m.geom(f"foot_{LEGS[0]}").id
        return float(d.site_xpos[self.foot_site_ids[0], 2] - (d.geom_xpos[g, 2] - m.geom_size[g, 0]))

    @cached_property
    def foot_site_ids(self) -> np.ndarray:
        return np.array([self.model.site(f"foot_{leg}").id for leg in LEGS])

    @cached_property
    def effort_limit(self) -> np.ndarray:
        """Torque limit [N·m] per canonical joint."""
        return self.model.actuator_ctrlrange[self.ctrl_idx, 1].copy()

    @cached_property
    def default_joint_pos(self) -> np.ndarray:
        return np.asarray(self.cfg.default_joint_pos, dtype=np.float64)

    @cached_property
    def joint_range(self) -> np.ndarray:
        """(12, 2) joint limits in canonical order."""
        return np.array([self.model.jnt_range[self.model.joint(n).id] for n in self.cfg.joint_names])

    @cached_property
    def pinocchio(self) -> pinocchio.Model:
        """Pinocchio model of the same URDF with a free-flyer root."""
        import pinocchio as pin

        return pin.buildModelFromUrdf(str(find_urdf(self.cfg.urdf)), pin.JointModelFreeFlyer())

    @cached_property
    def pin_q_idx(self) -> np.ndarray:
        """Pinocchio q index of each canonical joint."""
        m = self.pinocchio
        return np.array([m.joints[m.getJointId(n)].idx_q for n in self.cfg.joint_names])

    @cached_property
    def foot_force_adr(self) -> np.ndarray:
        """(4,) sensordata address of each foot's [found, fx, fy, fz] (canonical leg order)."""
        return np.array([self.model.sensor_adr[self.model.sensor(f"contact_foot_{leg}").id] for leg in LEGS])

    @cached_property
    def body_contact_adr(self) -> dict[str, np.ndarray]:
        """Sensordata addresses of the 'found' flags of base, thigh and shank geoms, by group;
        `<group>_leg` gives the leg index of each thigh/shank entry."""
        out: dict[str, list] = {"base": [], "thigh": [], "shank": [], "thigh_leg": [], "shank_leg": []}
        for i in range(self.model.nsensor):
            name = self.model.sensor(i).name
            group = name.split("_")[1]
            if group in ("base", "thigh", "shank"):
                out[group].append(self.model.sensor_adr[i])
                if group != "base":
                    out[group + "_leg"].append(LEGS.index(name.split("_")[2]))
        return {k: np.array(v, dtype=int) for k, v in out.items()}


def set_native_pd(model: mujoco.MjModel, ctrl_idx: np.ndarray, kp: np.ndarray, kd: np.ndarray,
                  effort_limit: np.ndarray) -> None:
    """Turn the torque motors into MuJoCo position servos: τ = kp (ctrl − q) − kd q̇, clamped to the
    effort limit, evaluated by MuJoCo at every physics step (ctrl then holds joint targets)."""
    model.actuator_gaintype[ctrl_idx] = mujoco.mjtGain.mjGAIN_FIXED
    model.actuator_biastype[ctrl_idx] = mujoco.mjtBias.mjBIAS_AFFINE
    model.actuator_gainprm[ctrl_idx] = 0.0
    model.actuator_biasprm[ctrl_idx] = 0.0
    model.actuator_gainprm[ctrl_idx, 0] = kp
    model.actuator_biasprm[ctrl_idx, 1] = -kp
    model.actuator_biasprm[ctrl_idx, 2] = -kd
    model.actuator_ctrllimited[ctrl_idx] = 0
    model.actuator_forcelimited[ctrl_idx] = 1
    model.actuator_forcerange[ctrl_idx] = np.stack([-effort_limit, effort_limit], axis=-1)


def load_robot(name_or_path: str = "anymal_c", sim: SimConfig | None = None, with_floor: bool = True) -> Robot:
    """Load a robot by name (robots/<name>.yaml) and compile its MuJoCo model."""
    cfg = load_robot_config(name_or_path)
    sim = sim or SimConfig()
    spec = build_spec(cfg, sim, with_floor=with_floor)
    model = spec.compile()
    return Robot(cfg=cfg, sim_cfg=sim, model=model, spec=spec)
