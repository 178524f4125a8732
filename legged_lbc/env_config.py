"""Configuration of the locomotion environment (every field can be set from YAML or `env.key=value`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from legged_lbc.actuators import ActuatorConfig
from legged_lbc.config import ConfigError
from legged_lbc.mdp.ftg import FTGConfig
from legged_lbc.mdp.latency import LatencyConfig
from legged_lbc.mdp.randomization import RandomizationConfig
from legged_lbc.sim.robot import SimConfig


@dataclass
class CommandConfig:
    """Velocity commands (vx, vy, ωz) in the base's heading frame."""

    lin_vel_x: list[float] = field(default_factory=lambda: [-1.0, 1.0])
    lin_vel_y: list[float] = field(default_factory=lambda: [-0.5, 0.5])
    ang_vel_z: list[float] = field(default_factory=lambda: [-1.0, 1.0])
    resample_time_s: list[float] = field(default_factory=lambda: [4.0, 8.0])
    """Each env draws a new command after a time uniform in this range."""
    zero_prob: float = 0.1
    """Share of commands that are exactly zero (stand still)."""
    heading_gain: float = 0.5
    """Steering envs (stairs, `heading_prob` commands, straight evaluations) get ωz = gain × heading error (rad/s
    per rad), clipped to `ang_vel_z` (legged_gym's heading command); 0 leaves their ωz at 0."""
    heading_prob: float = 0.0
    """Share of the other commands whose ωz steers (by `heading_gain`) to a heading drawn uniform in [-π, π]
    instead of being drawn itself (legged_gym's heading commands): drift from the heading costs tracking reward."""

    def validate(self) -> None:
        for key in ("lin_vel_x", "lin_vel_y", "ang_vel_z", "resample_time_s"):
            lo_hi = getattr(self, key)
            if len(lo_hi) != 2 or lo_hi[0] > lo_hi[1]:
                raise ConfigError(f"commands.{key} must be [low, high] with low <= high, got {lo_hi}")
        if not 0.0 <= self.zero_prob <= 1.0:
            raise ConfigError(f"commands.zero_prob must be in [0, 1], got {self.zero_prob}")
        if self.heading_gain < 0.0:
            raise ConfigError(f"commands.heading_gain must be >= 0, got {self.heading_gain}")
        if not 0.0 <= self.heading_prob <= 1.0:
            raise ConfigError(f"commands.heading_prob must be in [0, 1], got {self.heading_prob}")


@dataclass
class ActionConfig:
    """How the 16-d (ftg) or 12-d (joint) policy action becomes joint targets."""

    type: str = "ftg"
    """ftg: FTG + foot-position residuals + IK (Lee et al.); ftg_joint_residual: FTG + IK + joint residuals;
    joint_target: default pose + scaled joint offsets."""
    ftg: FTGConfig = field(default_factory=FTGConfig)
    joint_scale: float = 0.2
    """rad per action unit for the joint-space action types."""
    clip: float = 5.0

    def validate(self) -> None:
        valid = ("ftg", "ftg_joint_residual", "joint_target")
        if self.type not in valid:
            raise ConfigError(f"actions.type '{self.type}' is unknown; valid: {list(valid)}")


@dataclass
class TerminationConfig:
    base_contact: bool = True
    thigh_contact: bool = True
    max_tilt_rad: float = 1.0
    """Terminate when the base is tilted more than this from upright."""


@dataclass
class InitStateConfig:
    """Randomization of the state an episode starts from."""

    drop_height: float = 0.03
    """Feet start this far above the ground."""
    joint_pos_noise: float = 0.1
    base_lin_vel_noise: float = 0.2
    base_ang_vel_noise: float = 0.2
    random_yaw: bool = True


@dataclass
class RewardConfig:
    """Reward term weights (terms are the functions in legged_lbc/mdp/rewards.py) and their shape parameters."""

    weights: dict[str, float] = field(default_factory=dict)
    tracking_sigma: float = 0.25
    foot_clearance_height: float = 0.08
    """Swing feet should be at least this high above the ground under them."""


@dataclass
class EnvConfig:
    robot: str = "anymal_c"
    num_envs: int = 256
    num_threads: int = 0
    """Physics threads; 0 = one per core."""
    episode_length_s: float = 20.0
    decimation: int = 4
    """Physics steps per policy step (policy dt = decimation × sim.timestep)."""
    seed: int = 0
    sim: SimConfig = field(default_factory=SimConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    commands: CommandConfig = field(default_factory=CommandConfig)
    actions: ActionConfig = field(default_factory=ActionConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    terminations: TerminationConfig = field(default_factory=TerminationConfig)
    init_state: InitStateConfig = field(default_factory=InitStateConfig)
    terrain: str = "flat"
    """flat (a plane), a terrain spec `TYPE[:key=value,...]` (e.g. 'stairs:step_height=0.12,step_width=0.3'),
    `curriculum:TYPE,TYPE,...` (particle-filter curriculum per type) or `rough` (= curriculum:hills,steps,stairs);
    see legged_lbc/mdp/terrain_stage.py."""
    terrain_edge_margin: float = 0.5
    """On heightfields an episode ends (as a time-out) when the base is this close to its tile's edge (m)."""
    curriculum: dict[str, Any] = field(default_factory=dict)
    """Overrides of terrains/curriculum.yaml (e.g. {n_evaluate: 5})."""
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    latency: LatencyConfig = field(default_factory=LatencyConfig)
    """Action and observation delays in physics steps (legged_lbc/mdp/latency.py); off by default."""
    evaluation: bool = False
    """Evaluation layout: unfixed categorical terrain parameters alternate over envs (stairs half up, half down)."""
    terrain_nominal_friction: bool = False
    """Every tile's ground friction at its type's mean (nominal-dynamics evaluations); False: drawn per tile."""
    student_history: int | None = None
    """Past policy steps of the `student` observation group kept per env (the student's window is this + 1 frames,
    e.g. 100: 2 s at 50 Hz; 0: the current frame only); None: no `student` group (teacher training)."""
    privileged_body: bool = False
    """The privileged group ends with the body's drawn parameters: added base mass, CoM offset, motor strength and
    encoder offset per joint (`observation_terms.body_terms`; docs/design.md §5.2). Off: the layout of 79 values."""

    def validate(self) -> None:
        if self.num_envs < 1:
            raise ConfigError(f"env.num_envs must be >= 1, got {self.num_envs}")
        if self.decimation < 1:
            raise ConfigError(f"env.decimation must be >= 1, got {self.decimation}")
        self.latency.validate()
        if self.student_history is not None and self.student_history < 0:
            raise ConfigError(f"env.student_history must be >= 0, got {self.student_history}")

    @property
    def policy_dt(self) -> float:
        return self.decimation * self.sim.timestep
