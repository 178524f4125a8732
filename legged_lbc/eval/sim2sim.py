"""Sim-to-sim: an exported ONNX policy run through the deploy runner (`deploy/runner.py`, batched over N robots)
in ANOTHER MuJoCo model of the robot (e.g. MuJoCo Menagerie's ANYmal C), with OUR actuator model on its joints,
evaluated with the protocol of `evaluate.py` (`eval/evaluation.py:evaluate`, the same code).

    readings (our base frame) → PolicyRunner.step → joint targets → our actuator (the policy's metadata names it:
    ideal PD as MuJoCo servos, the actuator net as the compiled callback, or numpy models) → the other model's
    physics (`mujoco.rollout` threads, `BatchedSim`) → readings ...

`Sim2SimEnv` quacks like the parts of `LeggedEnv` that `evaluate` reads, so the metrics and success definitions are
evaluate.py's own: flat ground, random commands from the evaluation ranges (a new one every 5 s, errors skipping
1 s after each change), fall = base contact with the ground or tilt > 1 rad; terrain, 0.6 m/s forward (ωz holding
the start heading), success = no fall and progress ≥ half the commanded speed × time. The robot model's
own physics is kept (`eval/sim2sim_model.py`); nothing is randomized (the nominal protocol, `--nominal`): the
runner adds no observation noise and the other model's contact rules decide the friction (Menagerie: its feet,
priority 1, 0.8). `mjcf=OURS` runs the same pipeline in our own model, where it reproduces `LeggedEnv`'s nominal
rollouts to float32 rounding (tests/test_sim2sim.py; the feet then take the tile's friction, as in the env).

Terrain: one MjModel per env, each with its own heightfield tile from the terrain stage (`mdp/terrain_stage.py`),
redrawn at every reset, exactly as in `LeggedEnv`. Teachers run too: their privileged group is computed from the
other model's state (terrain scan around our kinematic foot points, foot contact forces and flags from contact
sensors, thigh/shank contacts, the contacts' friction, no external force).

Measured (Intel Xeon, 2026-12-17; 8 robots x 10 s, seed 123): the shipped student and rough teacher succeed in
every episode in Menagerie's ANYmal C on flat ground (random commands) and on hills 1.0, steps 0.10 and stairs
0.12 up and down, but track worse than in our model (flat: the student's lin / yaw error 0.149 / 0.220 vs 0.102 /
0.092). Most of the yaw gap is Menagerie's torsional and rolling foot friction (condim 6, 0.02 / 0.01 m): with
condim 3 feet its yaw error is 0.132; without its joint damping and frictionloss the lin error is 0.133.

Call `run_sim2sim(policy, mjcf, ...)` (what `scripts/sim2sim.py` does), e.g. for a CI check:
    r = run_sim2sim("export/anymal_c/student.onnx", MENAGERIE_ANYMAL_C, episodes=4, seconds=5.0, command=(0.6, 0, 0))
    assert r.fall_rate == 0.0
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Callable

import mujoco
import numpy as np
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.actuators.base import ActuatorConfig
from legged_lbc.actuators.stage import ActuatorStage
from legged_lbc.deploy.contract import TEACHER
from legged_lbc.deploy.runner import PolicyRunner
from legged_lbc.env_config import CommandConfig, InitStateConfig
from legged_lbc.eval.evaluation import PUSH_DURATION_S, EvalResult, eval_commands, evaluate
from legged_lbc.eval.sim2sim_edits import apply_edits
from legged_lbc.eval.sim2sim_model import (ForeignRobot, contact_model, load_foreign_robot, matrix_to_quat,
                                           quat_multiply)
from legged_lbc.eval.sim2sim_spec import Sim2SimError, build_foreign_spec, show_collision_geoms
from legged_lbc.mdp.commands import CommandSampler
from legged_lbc.mdp.env_random import STREAM_ENV, EnvRandom
from legged_lbc.mdp.observation_terms import ObservationLayout, privileged_terms
from legged_lbc.mdp.observations import ObservationBuilder
from legged_lbc.mdp.randomization import RandomizationConfig
from legged_lbc.mdp.terrain_stage import make_terrain_stage
from legged_lbc.sim.assets import find_urdf
from legged_lbc.sim.batched import BatchedSim
from legged_lbc.sim.math3d import quat_to_matrix, rotate_inverse, yaw_of
from legged_lbc.sim.robot import SimConfig, build_spec, load_robot_config
from legged_lbc.sim.state import RobotState, _per_leg
from legged_lbc.terrain import load_curriculum_config

OURS = "ours"
"""`mjcf` value that runs the policy in our own model of its robot (built from robots/<robot>.yaml as the env does)."""
REFERENCE_DIR = next((d for d in (REPO_ROOT.parent / "shared" / "reference", REPO_ROOT / "shared" / "reference")
                      if d.is_dir()), REPO_ROOT.parent / "shared" / "reference")
"""The shared folder of reference files made by others (its README says what each is): ../shared/reference."""
MENAGERIE_ANYMAL_C = REFERENCE_DIR / "menagerie_anymal_c" / "anymal_c.xml"
"""MuJoCo Menagerie's ANYmal C (read from the shared reference folder, never copied into the repository)."""
FALL_TILT_RAD = 1.0


def our_spec(meta, with_floor: bool = True) -> mujoco.MjSpec:
    """Our own MuJoCo model of the policy's robot, at the policy's physics timestep, as the env builds it."""
    return build_spec(load_robot_config(meta["robot"]), SimConfig(timestep=float(meta["sim_timestep"])),
                      with_floor=with_floor)


class Sim2SimEnv:
    """`num_envs` robots of another model driven by one `PolicyRunner`; the `LeggedEnv` interface `evaluate` uses
    (`reset_envs`, `refresh_observations`, `step`, `state`, `commands`, `friction`, `terrain_stage`, `dt`, `cfg`).
    Observations are the runner's readings; `policy()` is the matching policy (readings → joint targets)."""

    def __init__(self, policy: str | Path, mjcf: str | Path | mujoco.MjSpec = OURS, num_envs: int = 1,
                 terrain: str = "flat", seed: int = 0, timestep: float | None = None, num_threads: int | None = None,
                 edge_margin: float = 0.5, edits: dict[str, str] | None = None) -> None:
        self.num_envs = n = int(num_envs)
        self.runner = PolicyRunner(policy, num_robots=n, seed=seed)
        meta = self.meta = self.runner.meta
        self.dt = float(meta["policy_dt"])
        self.rng = EnvRandom(seed, STREAM_ENV, n, offset=0)
        self.terrain_stage = make_terrain_stage(terrain, n, seed, load_curriculum_config(),
                                                edge_margin, evaluation=True, policy_dt=self.dt, nominal_friction=True)
        self.ours = isinstance(mjcf, str) and mjcf == OURS
        self._source, self._timestep = mjcf, timestep
        source = our_spec(meta, not self.terrain_stage.heightfield) if self.ours else mjcf
        self.robot: ForeignRobot = load_foreign_robot(source, meta, self.terrain_stage, timestep)
        if self.ours:
            self.robot.info["mjcf"] = f"{OURS} (robots/{meta['robot']}.yaml)"
        if edits:   # ablations of the other model's physics (eval/sim2sim_edits.py), before any env copies it
            self.robot.info["edits"] = apply_edits(self.robot, edits)
            self.robot.info.update(contact_model(self.robot.model))
        if self.terrain_stage.heightfield:
            self.terrain_stage.bind(self.robot.model)
        r = self.robot
        h = r.model.opt.timestep
        self.substeps = int(round(self.dt / h))
        if self.substeps < 1 or abs(self.substeps * h - self.dt) > 1e-9:
            raise Sim2SimError(f"the policy runs every {self.dt:g} s, not a whole number of the model's {h:g} s "
                               f"timesteps; pass a timestep that divides it")
        act_cfg = ActuatorConfig(**meta["actuator"])
        if act_cfg.type == "net" and self.substeps > 16:   # the native net logs at most 16 physics steps per call
            act_cfg.native = False
        self.actuator = ActuatorStage(act_cfg, r, n, strength=False)
        self.sim = BatchedSim(r.model, n, num_threads, separate_models=self.terrain_stage.heightfield)
        self.actuator.attach(self.sim)
        self.commands = CommandSampler(eval_commands(CommandConfig()), n, self.dt, self.rng)
        if self.terrain_stage.directional.any():
            self.commands.forward_only = self.terrain_stage.directional
        self.cfg = SimpleNamespace(terrain=terrain, terrain_nominal_friction=True, randomization=RandomizationConfig())
        self.kin = meta.leg_kinematics()
        self.privileged_layout = ObservationLayout({"privileged": privileged_terms(4)})
        self.friction = np.zeros((n, 4))
        """(N, 4) the friction coefficient of each foot's ground contact (MuJoCo's rule: priority, else max)."""
        self._ground_geoms = np.flatnonzero((r.model.geom_bodyid == 0) & ((r.model.geom_contype != 0)
                                                                          | (r.model.geom_conaffinity != 0)))
        self.reset_envs(np.arange(n))

    # ------------------------------------------------------------------ the evaluate() interface
    def policy(self) -> Callable[[dict], np.ndarray]:
        """readings → (N, 12) joint targets, through the runner (what `evaluate` calls `policy(obs)`)."""
        return lambda obs: self.runner.step(**obs)

    def reset_envs(self, env_ids: np.ndarray) -> None:
        """New episodes in `env_ids`: new tiles, randomized standing states as `LeggedEnv` starts them (joints ±0.1 rad
        around the default pose, base velocities ±0.2, random yaw, feet 3 cm above the ground), runner reset."""
        ids = np.asarray(env_ids, dtype=np.int64)
        k, r, init = len(ids), self.robot, InitStateConfig()
        if k == 0:
            return
        spawn = self.terrain_stage.reset(ids, self.sim.models)
        if self.ours and spawn.friction is not None:   # as LeggedEnv's randomizer: the tile's friction on the feet
            for i, mu in zip(ids, spawn.friction):
                self.sim.models[i].geom_priority[r.foot_geoms] = 1
                self.sim.models[i].geom_friction[r.foot_geoms, 0] = mu
        q = r.default_joint_pos + self.rng.uniform(ids, -init.joint_pos_noise, init.joint_pos_noise, (r.num_joints,))
        q = np.clip(q, r.joint_range[:, 0], r.joint_range[:, 1])
        yaw = self.rng.uniform(ids, -np.pi, np.pi)
        yaw[spawn.directional] = spawn.yaw[spawn.directional]
        self.commands.heading[ids[spawn.directional]] = spawn.yaw[spawn.directional]
        qpos = r.standing_qpos(yaw, q, init.drop_height, spawn.z, spawn.xy)
        qvel = np.zeros((k, r.model.nv))
        lin = self.rng.uniform(ids, -init.base_lin_vel_noise, init.base_lin_vel_noise, (3,))
        ang = self.rng.uniform(ids, -init.base_ang_vel_noise, init.base_ang_vel_noise, (3,))
        qvel[:, r.base_qvel:r.base_qvel + 3] = lin
        qvel[:, r.base_qvel + 3:r.base_qvel + 6] = ang @ r.rot     # our base frame → theirs (Rᵀ ω)
        self.sim.set_state(ids, qpos, qvel)
        self.actuator.reset(ids)
        self.runner.reset(ids)
        self.commands.resample(ids)
        if self.ours:   # what LeggedEnv's privileged group shows: the tile's friction, else the feet's own
            self.friction[ids] = (spawn.friction[:, None] if spawn.friction is not None
                                  else r.model.geom_friction[r.foot_geoms, 0])
        else:
            for i in ids:
                self.friction[i] = self._contact_friction(self.sim.models[i])
        self.state = self._read_state()

    def refresh_observations(self) -> dict:
        self.obs = self._observe()
        return self.obs

    def step(self, joint_targets: np.ndarray):
        """Apply (N, 12) joint targets for one policy step; returns (readings, reward 0, dones, extras) as torch
        tensors where `evaluate` expects them. Falls and tile-edge time-outs reset their env (and its runner state)."""
        self.actuator.step(np.asarray(joint_targets, dtype=np.float64), self.substeps)
        self.state = self._read_state()
        s = self.state
        fell = (s.gravity_b[:, 2] > -np.cos(FALL_TILT_RAD)) | s.base_contact | self.sim.diverged
        time_out = self.terrain_stage.off_tile(s.base_pos[:, :2]) & ~fell
        self.commands.step(yaw_of(s.base_rot))
        done = fell | time_out
        if done.any():
            self.reset_envs(np.flatnonzero(done))
        obs = self.refresh_observations()
        return obs, torch.zeros(self.num_envs), torch.from_numpy(done), {"time_outs": torch.from_numpy(time_out)}

    def set_external_force(self, force: np.ndarray) -> None:
        """Hold a world-frame force (N, 3) on every base until changed (evaluation pushes)."""
        self.sim.set_body_force(self.robot.model.body(self.robot.info["base_body"]).id, np.asarray(force, float))

    def close(self) -> None:
        self.sim.close()

    def render_spec(self) -> tuple[mujoco.MjSpec, str | None]:
        """For `EnvRenderer` (legged_lbc/eval/video.py): a fresh spec of this model with its terrain geom, and the
        URDF whose meshes fit it (ours), else None and the other model's collision geoms shown, coloured like ours."""
        names, effort = self.robot.joint_names, self.robot.effort_limit
        if self.ours:
            spec = our_spec(self.meta, not self.terrain_stage.heightfield)
            urdf = str(find_urdf(load_robot_config(self.meta["robot"]).urdf))
        elif isinstance(self._source, mujoco.MjSpec):
            raise Sim2SimError("rendering another model needs it as an MJCF file (an MjSpec was given)")
        else:
            spec, urdf = self._source, None
        spec, _, _ = build_foreign_spec(spec, names, effort, self.terrain_stage, self._timestep)
        if not self.ours:
            show_collision_geoms(spec)
        return spec, urdf

    # ------------------------------------------------------------------ state in our base frame
    def _contact_friction(self, model: mujoco.MjModel) -> np.ndarray:
        """(4,) sliding friction of each foot's contact with the ground (`contact_friction`)."""
        return contact_friction(model, self.robot.foot_geoms, self._ground_geoms)

    def _read_state(self) -> RobotState:
        """The batch's state in our base frame and canonical joint order (`foreign_state`)."""
        return foreign_state(self.sim, self.robot)

    def _observe(self) -> dict:
        """The runner's readings (and a teacher's privileged group) from the current state."""
        s = self.state
        obs = {"joint_pos": s.q, "joint_vel": s.qd, "base_quat": s.base_quat, "base_ang_vel": s.ang_vel_b,
               "base_lin_vel": s.lin_vel_b, "command": self.commands.commands.copy()}
        if self.runner.kind == TEACHER:
            obs["privileged"] = self.privileged(s)
        return obs

    def privileged(self, s) -> np.ndarray:
        """(N, 79) the teacher's privileged group as the env computes it, from this model's state."""
        feet_b = self.kin.forward(s.q)
        foot_w = feet_b @ s.base_rot.transpose(0, 2, 1) + s.base_pos[:, None]
        scan, normals = ObservationBuilder.foot_scan(foot_w, self.terrain_stage.query)
        n = s.q.shape[0]
        values = {"foot_scan": scan, "foot_normals": normals, "foot_force": s.foot_force_w.reshape(n, -1),
                  "foot_contact": s.foot_contact, "thigh_contact": s.thigh_contact, "shank_contact": s.shank_contact,
                  "friction": self.friction, "external_force": np.zeros((n, 3))}
        return self.privileged_layout.assemble("privileged", values)


def contact_friction(model: mujoco.MjModel, feet: np.ndarray, ground: np.ndarray) -> np.ndarray:
    """(4,) sliding friction of each foot geom's contact with the `ground` geoms: the higher-priority geom's, else
    the max (MuJoCo's rule)."""
    gp, gf = model.geom_priority[ground].max(), model.geom_friction[ground, 0].max()
    fp, ff = model.geom_priority[feet], model.geom_friction[feet, 0]
    return np.where(fp > gp, ff, np.where(fp < gp, gf, np.maximum(ff, gf)))


def foreign_state(sim: BatchedSim, r: ForeignRobot) -> RobotState:
    """The batch's state in the other model as a `RobotState` of OUR base frame (origin, axes) and canonical joint
    order."""
    qpos, qvel, sens = sim.qpos, sim.qvel, sim.sensordata
    quat_t = qpos[:, r.base_qpos + 3:r.base_qpos + 7]
    quat_t = quat_t / np.linalg.norm(quat_t, axis=1, keepdims=True).clip(1e-9)
    rot_t = quat_to_matrix(quat_t)
    quat = quat_multiply(quat_t, _conjugate(matrix_to_quat(r.rot)))    # rot_ours = rot_theirs Rᵀ
    rot = quat_to_matrix(quat)
    omega_t = qvel[:, r.base_qvel + 3:r.base_qvel + 6]                  # their base frame
    offset_w = rot_t @ r.offset                                          # their origin → ours, world
    pos = qpos[:, r.base_qpos:r.base_qpos + 3] + offset_w
    vel_w = qvel[:, r.base_qvel:r.base_qvel + 3] + np.cross(np.einsum("nij,nj->ni", rot_t, omega_t), offset_w)
    fa = r.sensor_adr["foot"]
    n = qpos.shape[0]
    none = np.zeros((n, 4), dtype=bool)
    adr = r.sensor_adr
    thigh = _per_leg(sens[:, adr["thigh"]], adr["thigh_leg"]) if adr["thigh"].size else none
    shank = _per_leg(sens[:, adr["shank"]], adr["shank_leg"]) if adr["shank"].size else none
    return RobotState(
        base_pos=pos, base_quat=quat, base_rot=rot, lin_vel_w=vel_w, lin_vel_b=rotate_inverse(rot, vel_w),
        ang_vel_b=omega_t @ r.rot.T, gravity_b=-rot[:, 2, :], q=qpos[:, r.qpos_idx], qd=qvel[:, r.qvel_idx],
        torque=sim.actuator_force[:, r.ctrl_idx].copy(), foot_force_w=-sens[:, fa[:, None] + np.arange(1, 4)],
        foot_contact=sens[:, fa] > 0, thigh_contact=thigh, shank_contact=shank,
        base_contact=sens[:, r.sensor_adr["base"][0]] > 0)


def _conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


@dataclass
class Sim2SimResult(EvalResult):
    """evaluate.py's metrics, plus `model`: the other model's facts (frame fit, timestep, mass, actuator, ...)."""

    model: dict | None = None


def run_sim2sim(policy: str | Path, mjcf: str | Path | mujoco.MjSpec = OURS, terrain: str = "flat", episodes: int = 8,
                seconds: float = 10.0, seed: int = 0, command: tuple[float, float, float] | None = None,
                hold_heading: bool = True, timestep: float | None = None, num_threads: int | None = None,
                on_step: Callable[[Sim2SimEnv], None] | None = None, push: float = 0.0,
                push_duration_s: float = PUSH_DURATION_S, edits: dict[str, str] | None = None):
    """Evaluate the ONNX `policy` in the model `mjcf` (a path, an MjSpec or OURS) for `episodes` robots × `seconds`,
    with evaluate.py's protocol (`terrain`: 'flat' or one spec TYPE[:key=value,...]; `command`: fixed vx, vy, wz;
    `push`: a lateral force on the base for `push_duration_s` mid-episode [N]; `edits`: {KEY: VALUE} physics edits
    of the model, `eval/sim2sim_edits.py`). Returns a `Sim2SimResult` (an `EvalResult` with `model`: the other
    model's facts, the edits among them)."""
    env = Sim2SimEnv(policy, mjcf, episodes, terrain, seed, timestep, num_threads, edits=edits)
    try:
        result = evaluate(env, env.policy(), seconds, command, on_step=on_step, hold_heading=hold_heading, push=push,
                          push_duration_s=push_duration_s)
    finally:
        env.close()
    model = {**env.robot.info, "actuator": dict(env.meta["actuator"]), "substeps": env.substeps,
             "policy": str(policy), "policy_kind": env.runner.kind}
    return Sim2SimResult(**vars(result), model=model)
