"""The observation contract, written once as data: each group is an ordered list of named terms with their
size, scale, noise amplitude and clip. The env assembles groups from it, the noise model reads its amplitudes,
tests slice by term name, and exports (ONNX metadata, the deploy runner) copy it.

Groups (docs/design.md §5):
    policy      o_t, what the robot measures: command, gravity in the base frame, base velocities, joint
                positions (minus the default pose) and velocities, joint position errors and velocity history,
                FTG phases and frequencies, the last action. Noise is added to this group only.
    privileged  x_t, what only the simulator knows: terrain heights around each foot, terrain normals, contact
                forces and states, foot friction, the external push on the base; with `privileged_body` also the
                body's drawn parameters (added base mass, centre-of-mass offset, motor strength, encoder offsets).
    critic      policy (without noise) + privileged.
    student     the policy terms, as the robot measures them (the same noisy frame as `policy`); the env also
                keeps the last `EnvConfig.student_history` frames of it (`mdp/history.py`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from legged_lbc.config import ConfigError

SCAN_RADIUS = 0.12
"""Radius (m) of the circle of height samples around each foot."""
SCAN_POINTS = 8
"""Height samples on that circle (plus one under the foot)."""
JOINT_POS_ERROR_STEPS = 3
"""Joint position error now and at the 2 previous policy steps."""
JOINT_VEL_HISTORY_STEPS = 2
"""Joint velocities of the 2 previous policy steps."""


@dataclass(frozen=True)
class ObsTerm:
    """One named slice of an observation group: value = clip(raw × scale) (+ noise, policy group only)."""

    name: str
    size: int
    scale: float = 1.0
    noise: float = 0.0
    """Default amplitude of uniform ± noise (before scale): the default of randomization.observation_noise.scales."""
    clip: float | None = None
    """Symmetric clip of the scaled value; None: unclipped."""


DEFAULT_NOISE = {"gravity": 0.05, "lin_vel": 0.05, "ang_vel": 0.1, "joint_pos": 0.01, "joint_vel": 1.0,
                 "joint_pos_error": 0.01, "joint_vel_history": 1.0}
"""Default noise amplitude per policy term (Lee et al. 2020's student noise)."""


def policy_terms(num_joints: int, num_feet: int, num_actions: int) -> tuple[ObsTerm, ...]:
    """The policy group o_t, in order."""
    j, f = num_joints, num_feet
    sizes = [("commands", 3), ("gravity", 3), ("lin_vel", 3), ("ang_vel", 3), ("joint_pos", j), ("joint_vel", j),
             ("joint_pos_error", JOINT_POS_ERROR_STEPS * j), ("joint_vel_history", JOINT_VEL_HISTORY_STEPS * j),
             ("phase", 2 * f), ("frequency", f), ("last_actions", num_actions)]
    return tuple(ObsTerm(name, size, noise=DEFAULT_NOISE.get(name, 0.0)) for name, size in sizes)


def privileged_terms(num_feet: int) -> tuple[ObsTerm, ...]:
    """The privileged group x_t, in order."""
    f = num_feet
    return (ObsTerm("foot_scan", f * (SCAN_POINTS + 1), clip=1.0), ObsTerm("foot_normals", 3 * f),
            ObsTerm("foot_force", 3 * f, scale=0.01), ObsTerm("foot_contact", f), ObsTerm("thigh_contact", f),
            ObsTerm("shank_contact", f), ObsTerm("friction", f), ObsTerm("external_force", 3, scale=0.01))


def body_terms(num_joints: int) -> tuple[ObsTerm, ...]:
    """The body's per-episode randomization (docs/design.md §5.2), appended to x_t with `EnvConfig.privileged_body`:
    added base mass (kg), base centre-of-mass offset (m, base frame), motor strength and encoder offset (rad) per
    joint. Nominal values (0, 0, 1, 0) where a term is not randomized."""
    return (ObsTerm("added_mass", 1, scale=0.1), ObsTerm("com_offset", 3, scale=10.0),
            ObsTerm("motor_strength", num_joints), ObsTerm("encoder_offset", num_joints, scale=10.0))


@dataclass(frozen=True)
class ObservationLayout:
    """Every observation group as an ordered tuple of terms."""

    groups: dict[str, tuple[ObsTerm, ...]]

    @classmethod
    def build(cls, num_joints: int, num_feet: int, num_actions: int, student: bool = False,
              privileged_body: bool = False) -> "ObservationLayout":
        """The groups; `student`: with the student group (envs that keep a student history); `privileged_body`:
        x_t ends with the body's drawn parameters (`body_terms`)."""
        policy, privileged = policy_terms(num_joints, num_feet, num_actions), privileged_terms(num_feet)
        if privileged_body:
            privileged = privileged + body_terms(num_joints)
        groups = {"policy": policy, "privileged": privileged, "critic": policy + privileged}
        if student:
            groups["student"] = policy
        return cls(groups)

    def size(self, group: str) -> int:
        return sum(t.size for t in self.groups[group])

    def names(self, group: str) -> list[str]:
        return [t.name for t in self.groups[group]]

    def slice(self, group: str, term: str) -> slice:
        """Where `term` sits in `group`'s vector."""
        start = 0
        for t in self.groups[group]:
            if t.name == term:
                return slice(start, start + t.size)
            start += t.size
        raise KeyError(f"observation group '{group}' has no term '{term}'; terms: {self.names(group)}")

    def noise_amplitude(self, group: str, amplitudes: dict[str, float]) -> np.ndarray:
        """(size,) per-element noise amplitude from per-term `amplitudes` (the config's; terms it does not name
        get none)."""
        unknown = sorted(set(amplitudes) - set(self.names(group)))
        if unknown:
            raise ConfigError(f"randomization.observation_noise.scales: unknown terms {unknown}; "
                              f"valid: {self.names(group)}")
        return np.concatenate([np.full(t.size, float(amplitudes.get(t.name, 0.0))) * t.scale
                               for t in self.groups[group]])

    def assemble(self, group: str, values: dict[str, np.ndarray]) -> np.ndarray:
        """(N, size) float64 group vector from raw (N, term size) arrays keyed by term name."""
        parts = []
        for t in self.groups[group]:
            a = values[t.name] if t.scale == 1.0 else values[t.name] * t.scale
            parts.append(a if t.clip is None else np.clip(a, -t.clip, t.clip))
        return np.concatenate(parts, axis=1)

    def as_dict(self) -> dict[str, list[dict]]:
        """JSON-able form (for checkpoints and export metadata)."""
        return {g: [asdict(t) for t in terms] for g, terms in self.groups.items()}
