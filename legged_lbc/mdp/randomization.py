"""Domain randomization (all off by default): foot friction, base mass and CoM, foot contact softness and
torsional / rolling friction, joint damping and frictionloss per episode (written into each env's own MjModel),
motor strength, joint encoder offsets, random pushes on the base, policy-observation noise.

The stage owns `friction` (N, 4) and `external_force` (N, 3), which the privileged observations show.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from legged_lbc.config import ConfigError
from legged_lbc.mdp.env_random import EnvRandom
from legged_lbc.mdp.observation_terms import DEFAULT_NOISE
from legged_lbc.sim.legs import LEGS, NUM_JOINTS

if TYPE_CHECKING:
    from legged_lbc.sim.batched import BatchedSim


def _check_range(name: str, lo_hi: list[float], positive: bool | None = None) -> None:
    """[low, high] with low <= high; `positive`: True needs low > 0, False low >= 0."""
    if len(lo_hi) != 2 or lo_hi[0] > lo_hi[1]:
        raise ConfigError(f"randomization.{name} must be [low, high] with low <= high, got {lo_hi}")
    if positive is not None and (lo_hi[0] <= 0 if positive else lo_hi[0] < 0):
        raise ConfigError(f"randomization.{name} must be {'> 0' if positive else '>= 0'}, got {lo_hi}")


@dataclass
class FrictionRandomization:
    """Foot friction per episode ~ N(mean, std) clipped >= min (Lee et al. 2020; docs/design.md §5.5)."""

    enabled: bool = False
    mean: float = 0.7
    std: float = 0.2
    min: float = 0.1
    per_foot: bool = True
    """One draw per foot (else one per env for all four)."""


@dataclass
class FootContactRandomization:
    """The feet's contact with the ground, drawn per foot and episode (all off by default). The ranges suggested
    here are what rubber feet span (ANYmal C: a 3 cm rubber sphere), not a model's values (MuJoCo Menagerie's soft
    feet use timeconst 0.02, solimp width 3.1 cm and torsional / rolling 0.02 / 0.01, far beyond them):

    - `timeconst_s` [0.01, 0.02] s: solref[0], the contact's stiffness as a time constant (ω ≈ 1/τ). A rubber
      sphere of 3 cm radius with E ≈ 5–10 MPa (Hertz) under 130–500 N (standing to trot impacts) is
      1e5–2.5e5 N/m; with 13–26 kg on a stance foot that is τ ≈ 7–16 ms, and MuJoCo clamps τ to ≥ 2 × timestep
      (10 ms at 5 ms);
    - `solimp_width_m` [0.001, 0.004] m: solimp[2], the penetration over which the impedance rises from dmin to
      dmax: the pad's 2–3 mm compression under the stance load (same Hertz estimate);
    - `torsional_friction_m` [0.002, 0.01] m: friction[1], torque per normal force about the contact normal,
      ≈ (2/3) μ a for a contact patch of radius a = 0.5–1.5 cm and μ = 0.5–1.0 (needs `condim` >= 4);
    - `rolling_friction_m` [0.0001, 0.001] m: friction[2], rolling resistance 0.003–0.03 (solid rubber) × 3 cm
      radius (needs `condim` 6).

    When any of them is on, the foot geoms get priority 1 (as friction randomization does), so their own
    parameters decide the contact; parameters not randomized keep the foot's values, and the foot's sliding
    friction becomes max(foot, ground), the coefficient the contact had before."""

    condim: int = 3
    """Contact dimension of the foot geoms, fixed for a run (3: sliding friction only, as built; 4: + torsional;
    6: + rolling), written into every env's model at its resets. MuJoCo 4.0.1 allocates contacts per step, so it
    could change per episode, but a foot either resists twisting and rolling or it does not: the coefficients
    are what varies."""
    timeconst_s: list[float] | None = None
    solimp_width_m: list[float] | None = None
    torsional_friction_m: list[float] | None = None
    rolling_friction_m: list[float] | None = None

    @property
    def enabled(self) -> bool:
        return self.condim != 3 or any(getattr(self, k) is not None for k in _CONTACT_RANGES)

    def validate(self) -> None:
        if self.condim not in (1, 3, 4, 6):
            raise ConfigError(f"randomization.foot_contact.condim must be 1, 3, 4 or 6, got {self.condim}")
        for key in _CONTACT_RANGES:
            if getattr(self, key) is not None:
                _check_range(f"foot_contact.{key}", getattr(self, key), positive=key != "rolling_friction_m")
        if self.torsional_friction_m is not None and self.condim < 4:
            raise ConfigError("randomization.foot_contact.torsional_friction_m acts only with condim >= 4 "
                              f"(set randomization.foot_contact.condim=4 or 6), got condim {self.condim}")
        if self.rolling_friction_m is not None and self.condim < 6:
            raise ConfigError("randomization.foot_contact.rolling_friction_m acts only with condim 6 "
                              f"(set randomization.foot_contact.condim=6), got condim {self.condim}")


_CONTACT_RANGES = ("timeconst_s", "solimp_width_m", "torsional_friction_m", "rolling_friction_m")


@dataclass
class PushConfig:
    """Random horizontal pushes on the base: a force held for a duration, then a pause."""

    enabled: bool = False
    interval_s: list[float] = field(default_factory=lambda: [4.0, 10.0])
    """Time from the end of one push (or the episode start) to the next, uniform."""
    duration_s: list[float] = field(default_factory=lambda: [0.2, 2.0])
    force_n: list[float] = field(default_factory=lambda: [20.0, 150.0])
    """Horizontal force magnitude (N), uniform; direction uniform in the plane."""


@dataclass
class ObservationNoiseConfig:
    """Uniform ± noise added to the policy group (the critic and privileged groups stay clean)."""

    enabled: bool = False
    scales: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_NOISE))


@dataclass
class RandomizationConfig:
    """Per-episode randomization; neutral ranges mean off."""

    friction: FrictionRandomization = field(default_factory=FrictionRandomization)
    added_mass_kg: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Mass added to the base, uniform (kg)."""
    com_offset_m: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Base centre-of-mass shift per axis, uniform (m)."""
    motor_strength: list[float] = field(default_factory=lambda: [1.0, 1.0])
    """Per-joint torque scale, uniform."""
    joint_pos_offset_rad: float = 0.0
    """Encoder bias per joint, uniform ±, added to the observed joint positions."""
    foot_contact: FootContactRandomization = field(default_factory=FootContactRandomization)
    joint_damping: list[float] | None = None
    """Viscous joint damping per joint and episode, uniform [N·m·s/rad], replacing the model's (None: off).
    Suggested [0.0, 0.5]: output-side losses of a series-elastic joint (bearings, seals after the spring), which
    the drive's torque loop does not compensate; the gear's friction is inside the actuator model already (the
    SEA proxy: 1 N·m Coulomb, 0.1 N·m·s/rad viscous). Plausible values, not a datasheet."""
    joint_frictionloss: list[float] | None = None
    """Dry (Coulomb) joint friction per joint and episode, uniform [N·m], MuJoCo's frictionloss, replacing the
    model's (None: off). Suggested [0.0, 0.5]: below 1 % of ANYmal C's 80 N·m peak torque, for the same output-side
    losses."""
    push: PushConfig = field(default_factory=PushConfig)
    observation_noise: ObservationNoiseConfig = field(default_factory=ObservationNoiseConfig)

    def validate(self) -> None:
        for key in ("added_mass_kg", "com_offset_m", "motor_strength"):
            _check_range(key, getattr(self, key))
        for key in ("interval_s", "duration_s", "force_n"):
            _check_range(f"push.{key}", getattr(self.push, key))
        if self.joint_pos_offset_rad < 0:
            raise ConfigError(f"randomization.joint_pos_offset_rad must be >= 0, got {self.joint_pos_offset_rad}")
        for key in ("joint_damping", "joint_frictionloss"):
            if getattr(self, key) is not None:
                _check_range(key, getattr(self, key), positive=False)
        self.foot_contact.validate()

    @property
    def needs_models(self) -> bool:
        """True if some randomization writes into the MjModel (each env then needs its own copy); motor
        strength does when MuJoCo's position servos are the PD drive (their gains are scaled per env)."""
        return self.friction.enabled or self.added_mass_kg != [0.0, 0.0] or self.com_offset_m != [0.0, 0.0] \
            or self.motor_strength != [1.0, 1.0] or self.foot_contact.enabled or self.joint_damping is not None \
            or self.joint_frictionloss is not None


class Randomizer:
    """Draws the per-episode parameters at reset and runs the push schedule; holds `friction` (N, 4),
    `external_force` (N, 3), `motor_scale` (N, 12) or None, `q_offset` (N, 12) or None."""

    def __init__(self, cfg: RandomizationConfig, num_envs: int, rng: EnvRandom, model: mujoco.MjModel,
                 base_body: str, default_friction: float, per_env_friction: bool,
                 foot_geoms: np.ndarray | None = None) -> None:
        """`per_env_friction`: the env's models are separate and the foot geoms' friction is written per
        episode (set when friction is randomized or a heightfield terrain supplies it). `foot_geoms`: the feet's
        geom ids, LF, RF, LH, RH (default: the geoms named foot_<leg>, as robot.py names them)."""
        self.cfg, self.rng, self.n = cfg, rng, num_envs
        self.base_id = model.body(base_body).id
        self.foot_geoms = (np.array([model.geom(f"foot_{leg}").id for leg in LEGS]) if foot_geoms is None
                           else np.asarray(foot_geoms, dtype=np.int64))
        self.nominal_mass = float(model.body_mass[self.base_id])
        self.nominal_ipos = model.body_ipos[self.base_id].copy()
        self.per_env_friction = per_env_friction or cfg.friction.enabled
        self.friction = np.full((num_envs, 4), default_friction)
        self.external_force = np.zeros((num_envs, 3))
        self.motor_scale = np.ones((num_envs, NUM_JOINTS)) if cfg.motor_strength != [1.0, 1.0] else None
        self.q_offset = np.zeros((num_envs, NUM_JOINTS)) if cfg.joint_pos_offset_rad > 0 else None
        self._mass_on = cfg.added_mass_kg != [0.0, 0.0] or cfg.com_offset_m != [0.0, 0.0]
        self.added_mass = np.zeros(num_envs)
        """(N,) mass added to the base this episode [kg]."""
        self.com_offset = np.zeros((num_envs, 3))
        """(N, 3) the base's centre-of-mass shift this episode [m, base frame]."""
        fc = cfg.foot_contact
        self._contact_on = fc.enabled
        ground = np.flatnonzero((model.geom_bodyid == 0) & ((model.geom_contype != 0) | (model.geom_conaffinity != 0)))
        # the sliding / torsional / rolling coefficients the foot contacts have without priority: max(foot, ground)
        self._contact_friction = model.geom_friction[self.foot_geoms].copy()
        if ground.size:
            self._contact_friction = np.maximum(self._contact_friction, model.geom_friction[ground].max(axis=0))
        self.foot_solref = np.broadcast_to(model.geom_solref[self.foot_geoms], (num_envs, 4, 2)).copy() \
            if fc.timeconst_s is not None else None
        """(N, 4, 2) the feet's solref (timeconst, dampratio) of the current episode, or None (not randomized)."""
        self.foot_solimp = np.broadcast_to(model.geom_solimp[self.foot_geoms], (num_envs, 4, 5)).copy() \
            if fc.solimp_width_m is not None else None
        """(N, 4, 5) the feet's solimp of the current episode, or None."""
        self.foot_spin_roll = np.broadcast_to(self._contact_friction[:, 1:], (num_envs, 4, 2)).copy() \
            if fc.torsional_friction_m is not None or fc.rolling_friction_m is not None else None
        """(N, 4, 2) the feet's torsional and rolling friction of the current episode, or None."""
        hinge_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        self.dof_ids = np.array([model.jnt_dofadr[j] for j in range(model.njnt)
                                 if int(model.jnt_type[j]) in hinge_slide], dtype=np.int64)
        """The robot's joint dofs (MuJoCo order): the columns of `joint_damping` and `joint_frictionloss`."""
        nj = len(self.dof_ids)
        self.joint_damping = np.zeros((num_envs, nj)) if cfg.joint_damping is not None else None
        """(N, joints) joint damping of the current episode [N·m·s/rad], or None."""
        self.joint_frictionloss = np.zeros((num_envs, nj)) if cfg.joint_frictionloss is not None else None
        """(N, joints) joint frictionloss of the current episode [N·m], or None."""
        self._next_push = np.full(num_envs, np.inf)
        self._push_left = np.zeros(num_envs)

    def reset(self, env_ids: np.ndarray, models: list[mujoco.MjModel], datas: list[mujoco.MjData],
              terrain_friction: np.ndarray | None = None) -> None:
        """New episode parameters for `env_ids` (call before the sim state is reset). `terrain_friction` (n,)
        is the tile's friction, used for all feet unless friction is randomized."""
        n, c = len(env_ids), self.cfg
        if c.friction.enabled:
            cols = 4 if c.friction.per_foot else 1
            mu = np.maximum(self.rng.normal(env_ids, c.friction.mean, c.friction.std, (cols,)), c.friction.min)
            self.friction[env_ids] = np.broadcast_to(mu, (n, 4))
        elif terrain_friction is not None:
            self.friction[env_ids] = np.asarray(terrain_friction)[:, None]
        if self.motor_scale is not None:
            self.motor_scale[env_ids] = self.rng.uniform(env_ids, *c.motor_strength, (NUM_JOINTS,))
        if self.q_offset is not None:
            self.q_offset[env_ids] = self.rng.uniform(env_ids, -c.joint_pos_offset_rad, c.joint_pos_offset_rad, (NUM_JOINTS,))
        mass = com = None
        if self._mass_on:
            self.added_mass[env_ids] = self.rng.uniform(env_ids, *c.added_mass_kg)
            self.com_offset[env_ids] = self.rng.uniform(env_ids, *c.com_offset_m, (3,))
            mass, com = self.nominal_mass + self.added_mass[env_ids], self.nominal_ipos + self.com_offset[env_ids]
        self._draw_contacts_and_joints(env_ids)   # after the draws above: with these options off, nothing changes
        for k, i in enumerate(env_ids):  # per-env model writes (resets only)
            m = models[i]
            if self._contact_on:
                self._write_contact(m, i)
            if self.per_env_friction:
                m.geom_priority[self.foot_geoms] = 1   # the foot's friction decides the contact's
                m.geom_friction[self.foot_geoms, 0] = self.friction[i]
            if self.joint_damping is not None:
                m.dof_damping[self.dof_ids] = self.joint_damping[i]
            if self.joint_frictionloss is not None:
                m.dof_frictionloss[self.dof_ids] = self.joint_frictionloss[i]
            if mass is not None:
                m.body_mass[self.base_id] = mass[k]
                m.body_ipos[self.base_id] = com[k]
                mujoco.mj_setConst(m, datas[i])
        self.external_force[env_ids] = 0.0   # mj_resetData clears xfrc_applied
        self._push_left[env_ids] = 0.0
        if c.push.enabled:
            self._next_push[env_ids] = self.rng.uniform(env_ids, *c.push.interval_s)

    def body_parameters(self) -> dict[str, np.ndarray]:
        """The episode's body draws as the privileged `body_terms` (observation_terms.py): added mass (N, 1), CoM
        offset (N, 3), motor strength and encoder offset (N, joints); nominal where not randomized."""
        return {"added_mass": self.added_mass[:, None], "com_offset": self.com_offset,
                "motor_strength": self.motor_scale if self.motor_scale is not None else np.ones((self.n, NUM_JOINTS)),
                "encoder_offset": self.q_offset if self.q_offset is not None else np.zeros((self.n, NUM_JOINTS))}

    def _draw_contacts_and_joints(self, env_ids: np.ndarray) -> None:
        """This episode's foot contact parameters and joint damping / frictionloss for `env_ids` (only those on)."""
        fc, c = self.cfg.foot_contact, self.cfg
        if self.foot_solref is not None:
            self.foot_solref[env_ids, :, 0] = self.rng.uniform(env_ids, *fc.timeconst_s, (4,))
        if self.foot_solimp is not None:
            self.foot_solimp[env_ids, :, 2] = self.rng.uniform(env_ids, *fc.solimp_width_m, (4,))
        if fc.torsional_friction_m is not None:
            self.foot_spin_roll[env_ids, :, 0] = self.rng.uniform(env_ids, *fc.torsional_friction_m, (4,))
        if fc.rolling_friction_m is not None:
            self.foot_spin_roll[env_ids, :, 1] = self.rng.uniform(env_ids, *fc.rolling_friction_m, (4,))
        if self.joint_damping is not None:
            self.joint_damping[env_ids] = self.rng.uniform(env_ids, *c.joint_damping, (len(self.dof_ids),))
        if self.joint_frictionloss is not None:
            self.joint_frictionloss[env_ids] = self.rng.uniform(env_ids, *c.joint_frictionloss, (len(self.dof_ids),))

    def _write_contact(self, m: mujoco.MjModel, i: int) -> None:
        """Env i's foot contact parameters into its model; with priority 1 the foot's own parameters decide, so
        the coefficients not randomized are set to those the contact had (max(foot, ground))."""
        feet = self.foot_geoms
        m.geom_priority[feet] = 1
        m.geom_condim[feet] = self.cfg.foot_contact.condim
        m.geom_friction[feet] = self._contact_friction
        if self.foot_spin_roll is not None:
            m.geom_friction[feet, 1:] = self.foot_spin_roll[i]
        if self.foot_solref is not None:
            m.geom_solref[feet] = self.foot_solref[i]
        if self.foot_solimp is not None:
            m.geom_solimp[feet] = self.foot_solimp[i]

    def step_pushes(self, dt: float, sim: BatchedSim) -> None:
        """Advance the push schedule by one policy step; touches the sim only when a push starts or stops."""
        if not self.cfg.push.enabled:
            return
        p = self.cfg.push
        active = self._push_left > 0
        self._push_left[active] -= dt
        self._next_push[~active] -= dt
        stop = active & (self._push_left <= 0)
        start = ~active & (self._next_push <= 0)
        if not (stop.any() or start.any()):
            return
        self.external_force[stop] = 0.0
        self._next_push[stop] = self.rng.uniform(stop, *p.interval_s)
        k = int(start.sum())
        if k:
            ang, mag = self.rng.uniform(start, [-np.pi, p.force_n[0]], [np.pi, p.force_n[1]], (2,)).T
            self.external_force[start] = np.stack([mag * np.cos(ang), mag * np.sin(ang), np.zeros(k)], axis=1)
            self._push_left[start] = self.rng.uniform(start, *p.duration_s)
            self._next_push[start] = np.inf
        sim.set_body_force(self.base_id, self.external_force)

    def set_external_force(self, force: np.ndarray, sim: BatchedSim) -> None:
        """Hold a world-frame force (N, 3) on every base until changed (evaluation pushes)."""
        self.external_force[:] = force
        sim.set_body_force(self.base_id, self.external_force)
