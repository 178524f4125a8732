"""The target world in another MuJoCo model of the robot (e.g. MuJoCo Menagerie's ANYmal C): a training `VecEnv`
in which the deployed student keeps learning with only what a robot measures (`target_world.py`).

`MjcfWorldEnv` is an `EstimateRewardEnv` (so a `LeggedEnv`) built around the other model instead of ours:
- the model: `eval/sim2sim_model.py:load_foreign_robot` (the policy's joints by name, our base frame fitted from
  the hips, its actuators replaced by our torque motors, contact sensors, our terrain stage's heightfield), with
  its own physics: bodies, masses, inertias, joint damping and frictionloss, collision geoms, foot contacts,
  solver options and timestep (a policy step is policy_dt / timestep physics steps: 10 × 2 ms in Menagerie's);
- its state, read in our base frame and canonical joint order (`eval/sim2sim.py:foreign_state`);
- resets as `LeggedEnv`'s (the same draws from the same keyed streams, `mdp/env_random.py`), the robot standing
  on the other model's own feet: every foot sphere `init_state.drop_height` or more above the ground under it.
Everything else is `LeggedEnv`'s own code, inherited unchanged: the policy's actuator model on the other model's
joints, FTG + IK with our leg kinematics, commands, the observation frame the student was trained on (the
`policy` / `student` groups with their noise and encoder offsets), the student history, the rewards from the state
estimate (`ROBOT_REWARDS` only), terminations, randomization, pushes, the terrain curriculum and the episode logs.
The privileged groups are still assembled (so checkpoints keep the student's observation groups), from the other
model's contact sensors, but nothing reads them: the critic is on the student's history.

Latency is refused (its delays count our model's physics steps, and a delayed reading would need the other
model's frame). Randomization acts on the other model as configured: friction writes its feet (replacing its own
contact rules for the episode), mass and centre of mass shift its base, motor strength scales our actuator, joint
damping and frictionloss replace its own; with friction not randomized its own contact rules decide (Menagerie: its
feet, priority 1, 0.8) and the terrain tiles' friction is not applied (as in `eval/sim2sim.py`); in our own model
(`OURS`) the tiles' friction is applied as `LeggedEnv` applies it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import torch

from legged_lbc.actuators.base import resolve_path
from legged_lbc.actuators.stage import ActuatorStage
from legged_lbc.config import ConfigError
from legged_lbc.deploy.contract import PolicyMetadata
from legged_lbc.env import env_terrain_stage
from legged_lbc.env_config import EnvConfig
from legged_lbc.eval.sim2sim import OURS, contact_friction, foreign_state
from legged_lbc.eval.sim2sim_model import ForeignRobot, load_foreign_robot
from legged_lbc.eval.sim2sim_spec import Sim2SimError, check_joints, read_spec
from legged_lbc.learning.target_world import EstimateRewardEnv, check_robot_rewards
from legged_lbc.mdp.actions import ActionStage
from legged_lbc.mdp.commands import CommandSampler
from legged_lbc.mdp.env_random import STREAM_ENV, STREAM_ESTIMATE, STREAM_RANDOMIZATION, EnvRandom
from legged_lbc.mdp.history import ObservationHistory
from legged_lbc.mdp.observation_terms import ObservationLayout
from legged_lbc.mdp.observations import ObservationBuilder
from legged_lbc.mdp.randomization import Randomizer
from legged_lbc.mdp.rewards import RewardTerms
from legged_lbc.sim.batched import BatchedSim
from legged_lbc.sim.kinematics import LegKinematics
from legged_lbc.sim.robot import Robot, build_spec, load_robot, load_robot_config

MAX_NATIVE_SUBSTEPS = 16
"""The compiled actuator net logs at most this many physics steps per call (`actuators/native_net.py`); beyond
it the net runs in numpy."""


def resolve_mjcf(mjcf: str) -> str:
    """`target.mjcf` as a path (relative to the repository root unless it exists here or is absolute), or OURS;
    a missing file is refused with one line."""
    if mjcf == OURS:
        return OURS
    path = resolve_path(str(mjcf))
    if not Path(path).is_file():
        raise ConfigError(f"target.mjcf '{mjcf}' does not exist (a path to an MJCF file, relative to the repository "
                          f"root or absolute, or '{OURS}' for our own model)")
    return path


def check_mjcf_world(env_cfg: EnvConfig, mjcf: str) -> None:
    """Before building anything: the MJCF exists, has the policy's joints, steps the policy in whole physics steps,
    and the env asks for nothing this world does not do (latency). One-line `ConfigError`s."""
    _check_latency(env_cfg)
    path = resolve_mjcf(mjcf)
    if path == OURS:
        return
    try:
        spec, name = read_spec(path)
        check_joints(spec, list(load_robot_config(env_cfg.robot).joint_names), name)
    except Sim2SimError as exc:
        raise ConfigError(f"target.mjcf: {exc}") from None
    _substeps(env_cfg.policy_dt, float(spec.option.timestep), path)


def _check_latency(env_cfg: EnvConfig) -> None:
    if env_cfg.latency.enabled:
        raise ConfigError(f"target.mjcf: latency is not supported in another MJCF (env.latency = "
                          f"{dataclasses.asdict(env_cfg.latency)}); set env.latency.action_steps=[0,0] "
                          f"env.latency.observation_steps=[0,0]")


def _substeps(policy_dt: float, timestep: float, name: str) -> int:
    k = int(round(policy_dt / timestep))
    if k < 1 or abs(k * timestep - policy_dt) > 1e-9:
        raise ConfigError(f"target.mjcf '{name}': the policy runs every {policy_dt:g} s, not a whole number of the "
                          f"model's {timestep:g} s timesteps")
    return k


def robot_contract(robot: Robot, kin: LegKinematics) -> PolicyMetadata:
    """What `load_foreign_robot` takes from a policy's contract, from our robot (as the ONNX export writes it)."""
    n = robot.num_joints
    return PolicyMetadata({
        "robot": robot.cfg.name, "joint_names": list(robot.cfg.joint_names),
        "default_joint_pos": robot.default_joint_pos, "joint_range": robot.joint_range,
        "effort_limit": robot.effort_limit, "kp": np.full(n, float(robot.cfg.kp)), "kd": np.full(n, float(robot.cfg.kd)),
        "leg_kinematics": {f.name: getattr(kin, f.name) for f in dataclasses.fields(LegKinematics)}},
        source=f"robots/{robot.cfg.name}.yaml")


class MjcfWorldEnv(EstimateRewardEnv):
    """`num_envs` robots of another MuJoCo model (`mjcf`: a path, an MjSpec or OURS) with the student's env around
    them and rewards from the state estimate. `robot` is the fitted other model (`ForeignRobot`), `cfg` the env
    config with the other model's timestep and physics steps per policy step."""

    robot: ForeignRobot

    def __init__(self, cfg: EnvConfig, mjcf: str | Path | mujoco.MjSpec = OURS, device: str = "cpu") -> None:
        """Builds the stages `LeggedEnv.__init__` builds (same attributes), around the other model."""
        check_robot_rewards(cfg.rewards.weights)
        _check_latency(cfg)
        self.device = device
        self.num_envs = n = cfg.num_envs
        self.rng = EnvRandom(cfg.seed, STREAM_ENV, n)
        self._estimate_rng = EnvRandom(cfg.seed, STREAM_ESTIMATE, n)
        self.terrain_stage = env_terrain_stage(cfg)
        hfield = self.terrain_stage.heightfield
        ours = load_robot(cfg.robot, cfg.sim)                # the policy's robot: joints, pose, gains, kinematics
        kin = LegKinematics.from_robot(ours)
        self.ours = isinstance(mjcf, str) and mjcf == OURS
        source = build_spec(ours.cfg, cfg.sim, with_floor=not hfield) if self.ours else mjcf
        if isinstance(source, (str, Path)):
            source = resolve_mjcf(str(source))
        try:
            self.robot = r = load_foreign_robot(source, robot_contract(ours, kin), self.terrain_stage)
        except Sim2SimError as exc:
            raise ConfigError(f"target.mjcf: {exc}") from None
        if self.ours:
            r.info["mjcf"] = f"{OURS} (robots/{cfg.robot}.yaml)"
        if hfield:
            self.terrain_stage.bind(r.model)
        h = float(r.model.opt.timestep)
        self.dt = cfg.policy_dt
        substeps = _substeps(self.dt, h, str(r.path))
        self.cfg = cfg = dataclasses.replace(cfg, decimation=substeps, sim=dataclasses.replace(cfg.sim, timestep=h))
        act = cfg.actuator
        if act.type == "net" and act.native and substeps > MAX_NATIVE_SUBSTEPS:
            act = dataclasses.replace(act, native=False)
        self.actuator = ActuatorStage(act, r, n, strength=cfg.randomization.motor_strength != [1.0, 1.0])
        self.sim = BatchedSim(r.model, n, cfg.num_threads or None, separate_models=hfield or cfg.randomization.needs_models)
        torch.set_num_threads(1)     # as LeggedEnv: the physics threads get the cores while the policy acts
        self.max_episode_length = int(round(cfg.episode_length_s / self.dt))
        self.terrain = self.terrain_stage.query
        self.randomizer = Randomizer(cfg.randomization, n, EnvRandom(cfg.seed, STREAM_RANDOMIZATION, n), r.model,
                                     r.info["base_body"], cfg.sim.foot_friction, per_env_friction=hfield and self.ours,
                                     foot_geoms=r.foot_geoms)
        self.actions_stage = ActionStage(cfg.actions, kin, ours.default_joint_pos, ours.joint_range, n, self.dt)
        self.num_actions = self.actions_stage.num_actions
        self.actuator.attach(self.sim)
        self.action_delay = self.obs_delay = None
        self.commands = CommandSampler(cfg.commands, n, self.dt, self.rng)
        if self.terrain_stage.directional.any():
            self.commands.forward_only = self.terrain_stage.directional
        self.obs_layout = ObservationLayout.build(ours.num_joints, ours.num_feet, self.num_actions,
                                                  student=cfg.student_history is not None)
        self.history = (ObservationHistory(n, cfg.student_history + 1, self.obs_layout.size("student"))
                        if cfg.student_history is not None else None)
        self.obs_builder = ObservationBuilder(n, ours.default_joint_pos, self.obs_layout)
        self.rewards = RewardTerms(cfg.rewards, self.dt)
        self.joint_targets = np.broadcast_to(ours.default_joint_pos, (n, ours.num_joints)).copy()
        self.actions = np.zeros((n, self.num_actions))
        self.last_actions = np.zeros_like(self.actions)
        self.last_last_actions = np.zeros_like(self.actions)
        self.friction = self.randomizer.friction
        self.external_force = self.randomizer.external_force
        self.episode_length_buf = torch.zeros(n, dtype=torch.long)
        self._ep_len = np.zeros(n, dtype=np.int64)
        self._ep_sums = {k: np.zeros(n) for k in self.rewards.weights}
        self._ep_lin_err = np.zeros(n)
        self._ep_yaw_err = np.zeros(n)
        self.diverged_total = 0
        noise = cfg.randomization.observation_noise
        self._noise_amp = self.obs_layout.noise_amplitude("policy", noise.scales) if noise.enabled else None
        m = r.model
        self._ground_geoms = np.flatnonzero((m.geom_bodyid == 0) & ((m.geom_contype != 0) | (m.geom_conaffinity != 0)))
        self.reset_envs(np.arange(n))
        self.refresh_observations()
        self._init_estimate_noise()

    def reset_envs(self, env_ids: np.ndarray) -> None:
        """New episodes in `env_ids`, drawn as `LeggedEnv.reset_envs` draws them (tile, episode parameters, joints
        ±noise around the default pose, yaw, base velocities, FTG phases, commands), the other model's lowest foot
        `init_state.drop_height` above the spawn point's ground, raised where a foot stands over higher ground."""
        ids = np.asarray(env_ids, dtype=np.int64)
        if ids.size == 0:
            return
        r, init = self.robot, self.cfg.init_state
        spawn = self.terrain_stage.reset(ids, self.sim.models)
        self.randomizer.reset(ids, self.sim.models, self.sim.datas, spawn.friction)
        if not self.ours and not self.randomizer.per_env_friction:   # its own contact rules decide
            for i in ids:
                self.friction[i] = contact_friction(self.sim.models[i], r.foot_geoms, self._ground_geoms)
        if self.actuator.strength is not None:
            self.actuator.set_strength(ids, self.randomizer.motor_scale[ids])
        q = r.default_joint_pos + self.rng.uniform(ids, -init.joint_pos_noise, init.joint_pos_noise, (r.num_joints,))
        q = np.clip(q, r.joint_range[:, 0], r.joint_range[:, 1])
        yaw = self.rng.uniform(ids, -np.pi, np.pi) if init.random_yaw else np.zeros(ids.size)
        yaw[spawn.directional] = spawn.yaw[spawn.directional]
        self.commands.heading[ids[spawn.directional]] = spawn.yaw[spawn.directional]
        qpos = r.standing_qpos(yaw, q, init.drop_height, spawn.z, spawn.xy)
        if self.terrain_stage.heightfield:   # a foot beyond the spawn footprint may stand over higher ground (steps)
            qpos[:, r.base_qpos + 2] += self._lift_over_ground(ids, qpos, init.drop_height)
        qvel = np.zeros((ids.size, r.model.nv))
        qvel[:, r.base_qvel:r.base_qvel + 3] = self.rng.uniform(ids, -init.base_lin_vel_noise, init.base_lin_vel_noise,
                                                                (3,))
        ang = self.rng.uniform(ids, -init.base_ang_vel_noise, init.base_ang_vel_noise, (3,))
        qvel[:, r.base_qvel + 3:r.base_qvel + 6] = ang @ r.rot      # our base frame → theirs (Rᵀ ω)
        self.sim.set_state(ids, qpos, qvel)
        self._start_episodes(ids, q)

    def _lift_over_ground(self, ids: np.ndarray, qpos: np.ndarray, drop: float) -> np.ndarray:
        """(n,) how far to raise the standing states `qpos` (n, nq) of envs `ids` so that every foot sphere's bottom is `drop` above
        the highest tile point under it (its centre and four rim points), else 0."""
        r, d = self.robot, mujoco.MjData(self.robot.model)
        centre = np.empty((len(qpos), r.num_feet, 3))
        for k, row in enumerate(qpos):
            d.qpos[:] = row
            mujoco.mj_kinematics(r.model, d)
            centre[k] = d.geom_xpos[r.foot_geoms]
        ground = self.terrain_stage.query.ground_under(ids, centre[:, :, :2], r.foot_radius)
        return np.maximum((ground + drop - (centre[..., 2] - r.foot_radius)).max(axis=1), 0.0)

    def _read_state(self, env_ids: np.ndarray | None = None) -> None:
        """The other model's state in our base frame (what the robot senses: no delay), our kinematic foot points
        and the terrain scan around them (`env_ids`: only theirs is redone, as `LeggedEnv._read_state`)."""
        self.state = self.sensed = foreign_state(self.sim, self.robot)
        feet_b = self.actions_stage.kin.forward(self.state.q)
        self.foot_pos_w = feet_b @ self.state.base_rot.transpose(0, 2, 1) + self.state.base_pos[:, None]
        self._scan_terrain(env_ids)
