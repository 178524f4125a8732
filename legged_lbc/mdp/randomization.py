"""Domain randomization (all off by default): foot friction, base mass and CoM per episode (written into each
env's own MjModel), motor strength, joint encoder offsets, random pushes on the base, policy-observation noise.

The stage owns `friction` (N, 4) and `external_force` (N, 3), which the privileged observations show.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from legged_lbc.config import ConfigError
from legged_lbc.mdp.observation_terms import DEFAULT_NOISE
from legged_lbc.sim.robot import LEGS



def _check_range(name: str, lo_hi: list[float]) -> None:
    if len(lo_hi) != 2 or lo_hi[0] > lo_hi[1]:
        raise ConfigError(f"randomization.{name} must be [low, high] with low <= high, got {lo_hi}")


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
    push: PushConfig = field(default_factory=PushConfig)
    observation_noise: ObservationNoiseConfig = field(default_factory=ObservationNoiseConfig)

    def validate(self) -> None:
        for key in ("added_mass_kg", "com_offset_m", "motor_strength"):
            _check_range(key, getattr(self, key))
        for key in ("interval_s", "duration_s", "force_n"):
            _check_range(f"push.{key}", getattr(self.push, key))
        if self.joint_pos_offset_rad < 0:
            raise ConfigError(f"randomization.joint_pos_offset_rad must be >= 0, got {self.joint_pos_offset_rad}")

    @property
    def needs_models(self) -> bool:
        """True if some randomization writes into the MjModel (each env then needs its own copy); motor
        strength does when MuJoCo's position servos are the PD drive (their gains are scaled per env)."""
        return self.friction.enabled or self.added_mass_kg != [0.0, 0.0] or self.com_offset_m != [0.0, 0.0] \
            or self.motor_strength != [1.0, 1.0]


class Randomizer:
    """Draws the per-episode parameters at reset and runs the push schedule; holds `friction` (N, 4),
    `external_force` (N, 3), `motor_scale` (N, 12) or None, `q_offset` (N, 12) or None."""

    def __init__(self, cfg: RandomizationConfig, num_envs: int, rng: np.random.Generator, model: mujoco.MjModel,
                 base_body: str, default_friction: float, per_env_friction: bool) -> None:
        """`per_env_friction`: the env's models are separate and the foot geoms' friction is written per
        episode (set when friction is randomized or a heightfield terrain supplies it)."""
        self.cfg, self.rng, self.n = cfg, rng, num_envs
        self.base_id = model.body(base_body).id
        self.foot_geoms = np.array([model.geom(f"foot_{leg}").id for leg in LEGS])
        self.nominal_mass = float(model.body_mass[self.base_id])
        self.nominal_ipos = model.body_ipos[self.base_id].copy()
        self.per_env_friction = per_env_friction or cfg.friction.enabled
        self.friction = np.full((num_envs, 4), default_friction)
        self.external_force = np.zeros((num_envs, 3))
        self.motor_scale = np.ones((num_envs, 12)) if cfg.motor_strength != [1.0, 1.0] else None
        self.q_offset = np.zeros((num_envs, 12)) if cfg.joint_pos_offset_rad > 0 else None
        self._mass_on = cfg.added_mass_kg != [0.0, 0.0] or cfg.com_offset_m != [0.0, 0.0]
        self._next_push = np.full(num_envs, np.inf)
        self._push_left = np.zeros(num_envs)

    def reset(self, env_ids: np.ndarray, models: list[mujoco.MjModel], datas: list[mujoco.MjData],
              terrain_friction: np.ndarray | None = None) -> None:
        """New episode parameters for `env_ids` (call before the sim state is reset). `terrain_friction` (n,)
        is the tile's friction, used for all feet unless friction is randomized."""
        n, c = len(env_ids), self.cfg
        if c.friction.enabled:
            cols = 4 if c.friction.per_foot else 1
            mu = np.maximum(self.rng.normal(c.friction.mean, c.friction.std, (n, cols)), c.friction.min)
            self.friction[env_ids] = np.broadcast_to(mu, (n, 4))
        elif terrain_friction is not None:
            self.friction[env_ids] = np.asarray(terrain_friction)[:, None]
        if self.motor_scale is not None:
            self.motor_scale[env_ids] = self.rng.uniform(*c.motor_strength, (n, 12))
        if self.q_offset is not None:
            self.q_offset[env_ids] = self.rng.uniform(-c.joint_pos_offset_rad, c.joint_pos_offset_rad, (n, 12))
        mass = self.nominal_mass + self.rng.uniform(*c.added_mass_kg, n) if self._mass_on else None
        com = self.nominal_ipos + self.rng.uniform(*c.com_offset_m, (n, 3)) if self._mass_on else None
        for k, i in enumerate(env_ids):  # per-env model writes (resets only)
            m = models[i]
            if self.per_env_friction:
                m.geom_priority[self.foot_geoms] = 1   # the foot's friction decides the contact's
                m.geom_friction[self.foot_geoms, 0] = self.friction[i]
            if mass is not None:
                m.body_mass[self.base_id] = mass[k]
                m.body_ipos[self.base_id] = com[k]
                mujoco.mj_setConst(m, datas[i])
        self.external_force[env_ids] = 0.0   # mj_resetData clears xfrc_applied
        self._push_left[env_ids] = 0.0
        if c.push.enabled:
            self._next_push[env_ids] = self.rng.uniform(*c.push.interval_s, n)

    def step_pushes(self, dt: float, sim) -> None:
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
        self._next_push[stop] = self.rng.uniform(*p.interval_s, int(stop.sum()))
        k = int(start.sum())
        if k:
            ang = self.rng.uniform(-np.pi, np.pi, k)
            mag = self.rng.uniform(*p.force_n, k)
            self.external_force[start] = np.stack([mag * np.cos(ang), mag * np.sin(ang), np.zeros(k)], axis=1)
            self._push_left[start] = self.rng.uniform(*p.duration_s, k)
            self._next_push[start] = np.inf
        sim.set_body_force(self.base_id, self.external_force)

    def set_external_force(self, force: np.ndarray, sim) -> None:
        """Hold a world-frame force (N, 3) on every base until changed (evaluation pushes)."""
        self.external_force[:] = force
        sim.set_body_force(self.base_id, self.external_force)
