"""The locomotion environment: rsl_rl's `VecEnv` over N MuJoCo quadrupeds stepped in threads.

One step, top to bottom (docs/design.md §1):
    command → policy action → FTG + IK → joint targets → pushes → action delay → actuator (every physics
    step; motor strength) → MuJoCo (threads) → robot state (and what the robot senses of it: its observation
    delay ago) → terrain queries → observations (encoder bias, noise), rewards, terminations (tile edge =
    time-out) → curriculum statistics → resets (new tile, randomized episode parameters) → extras.
Each stage is one object: terrain (`mdp/terrain_stage.py`; flat ground is a stage that does nothing),
actions (`mdp/actions.py`), latency (`mdp/latency.py`), actuator (`actuators/stage.py`), randomization
(`mdp/randomization.py`), observations (`mdp/observations.py`, laid out by `mdp/observation_terms.py`),
rewards, terminations.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from legged_lbc.actuators.stage import ActuatorStage
from legged_lbc.env_config import EnvConfig
from legged_lbc.mdp.actions import ActionStage
from legged_lbc.mdp.commands import CommandSampler, tracking_errors
from legged_lbc.mdp.env_random import STREAM_ENV, STREAM_LATENCY, STREAM_RANDOMIZATION, EnvRandom
from legged_lbc.mdp.history import ObservationHistory
from legged_lbc.mdp.latency import ActionDelay, ObservationDelay
from legged_lbc.mdp.observation_terms import ObservationLayout
from legged_lbc.mdp.observations import ObservationBuilder
from legged_lbc.mdp.randomization import Randomizer
from legged_lbc.mdp.rewards import RewardContext, RewardTerms
from legged_lbc.mdp.terminations import terminated as fell
from legged_lbc.mdp.terrain_stage import FlatStage, TerrainStage, make_terrain_stage
from legged_lbc.sim.batched import BatchedSim
from legged_lbc.sim.legs import LEGS
from legged_lbc.sim.math3d import yaw_of, yaw_quat
from legged_lbc.sim.state import RobotState
from legged_lbc.terrain import load_curriculum_config


def env_terrain_stage(cfg: EnvConfig) -> FlatStage | TerrainStage:
    """The terrain stage of an env config: its terrain, curriculum overrides, edge margin and protocol."""
    return make_terrain_stage(cfg.terrain, cfg.num_envs, cfg.seed,
                              load_curriculum_config(overrides=[f"{k}={v}" for k, v in cfg.curriculum.items()]),
                              cfg.terrain_edge_margin, evaluation=cfg.evaluation, policy_dt=cfg.policy_dt,
                              nominal_friction=cfg.terrain_nominal_friction)


class LeggedEnv(VecEnv):
    """Blind-terrain quadruped locomotion with privileged observations for a teacher."""

    def __init__(self, cfg: EnvConfig, device: str = "cpu") -> None:
        self.cfg, self.device = cfg, device
        self.num_envs = n = cfg.num_envs
        self.rng = EnvRandom(cfg.seed, STREAM_ENV, n)
        """Initial states, commands and FTG phases, keyed by global env index (mdp/env_random.py)."""
        self.terrain_stage = env_terrain_stage(cfg)
        self.robot = self.terrain_stage.build_robot(cfg.robot, cfg.sim)
        self.actuator = ActuatorStage(cfg.actuator, self.robot, n, strength=cfg.randomization.motor_strength != [1.0, 1.0])
        separate = self.terrain_stage.heightfield or cfg.randomization.needs_models
        self.sim = BatchedSim(self.robot.model, n, cfg.num_threads or None, separate_models=separate)
        # The policy runs between env steps (training rollouts, evaluation, play, benchmarks): torch's OpenMP
        # workers spin after each forward pass and took the cores from the physics threads (measured, 256 envs,
        # 2 cores: rollout 3.7 ms per step slower with 2 torch threads than with 1). The training runner gives
        # torch all cores for the PPO update only (learning/training.py).
        torch.set_num_threads(1)
        self.dt = cfg.policy_dt
        self.max_episode_length = int(round(cfg.episode_length_s / self.dt))
        self.terrain = self.terrain_stage.query
        self.randomizer = Randomizer(cfg.randomization, n, EnvRandom(cfg.seed, STREAM_RANDOMIZATION, n),
                                     self.robot.model, self.robot.cfg.base_body, cfg.sim.foot_friction,
                                     per_env_friction=self.terrain_stage.heightfield)
        self.actions_stage = ActionStage.from_robot(cfg.actions, self.robot, n, self.dt)
        self.num_actions = self.actions_stage.num_actions
        self.actuator.attach(self.sim)
        lat, lat_rng = cfg.latency, EnvRandom(cfg.seed, STREAM_LATENCY, n)
        lat.validate()
        self.action_delay = (ActionDelay(lat.action_steps, n, self.robot.num_joints, cfg.decimation, lat_rng)
                             if lat.action_steps != [0, 0] else None)
        self.obs_delay = (ObservationDelay(lat.observation_steps, n, self.robot.model.nq, self.robot.model.nv, lat_rng)
                          if lat.observation_steps != [0, 0] else None)
        self.sim.keep_substeps = self.obs_delay is not None
        self.commands = CommandSampler(cfg.commands, n, self.dt, self.rng)
        if self.terrain_stage.directional.any():
            self.commands.forward_only = self.terrain_stage.directional
        self.obs_layout = ObservationLayout.build(self.robot.num_joints, self.robot.num_feet, self.num_actions,
                                                  student=cfg.student_history is not None,
                                                  privileged_body=cfg.privileged_body)
        self.history = (ObservationHistory(n, cfg.student_history + 1, self.obs_layout.size("student"))
                        if cfg.student_history is not None else None)
        """The student group's last `student_history` + 1 frames per env (None without a student group)."""
        self.obs_builder = ObservationBuilder(n, self.robot.default_joint_pos, self.obs_layout)
        self.rewards = RewardTerms(cfg.rewards, self.dt)
        self.joint_targets = np.broadcast_to(self.robot.default_joint_pos, (n, self.robot.num_joints)).copy()
        self.actions = np.zeros((n, self.num_actions))
        self.last_actions = np.zeros_like(self.actions)
        self.last_last_actions = np.zeros_like(self.actions)
        self.friction = self.randomizer.friction              # (N, feet), shown in the privileged group
        self.external_force = self.randomizer.external_force  # (N, 3)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long)
        self._ep_len = np.zeros(n, dtype=np.int64)
        self._ep_sums: dict[str, np.ndarray] = {k: np.zeros(n) for k in self.rewards.weights}
        self._ep_lin_err = np.zeros(n)
        self._ep_yaw_err = np.zeros(n)
        self.diverged_total = 0
        noise = cfg.randomization.observation_noise
        self._noise_amp = self.obs_layout.noise_amplitude("policy", noise.scales) if noise.enabled else None
        self.reset_envs(np.arange(n))
        self.refresh_observations()

    # ------------------------------------------------------------------ VecEnv API
    def get_observations(self) -> TensorDict:
        return self._obs

    def observation_layout(self) -> ObservationLayout:
        """The observation groups' terms (names, sizes, scales, noise, clips), in order."""
        return self.obs_layout

    def observation_history(self) -> np.ndarray:
        """(N, student_history + 1, student size) the student group's recent frames, oldest first, the last
        being the current observation; padded at episode starts by repeating the first frame."""
        if self.history is None:
            raise RuntimeError("this env keeps no student history: set env.student_history (e.g. 100)")
        return self.history.window()

    def refresh_observations(self) -> TensorDict:
        """Observe the current state (after `reset_envs` from outside the step, e.g. an evaluation's start)."""
        self.episode_length_buf = torch.from_numpy(self._ep_len.copy())
        self._obs = self._observe()
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        self.last_last_actions, self.last_actions = self.last_actions, self.actions
        self.actions = self.actions_stage.clip(actions.detach().cpu().numpy().astype(np.float64))
        self.joint_targets = self.actions_stage.joint_targets(self.actions, self.sensed.base_quat,
                                                              self.commands.commands)
        self.randomizer.step_pushes(self.dt, self.sim)
        targets = self.joint_targets if self.action_delay is None else self.action_delay.per_substep(self.joint_targets)
        self.actuator.step(targets, self.cfg.decimation)
        if self.obs_delay is not None:
            self.obs_delay.push(*self.sim.substep_qpos_qvel())
        self._read_state()
        self.obs_builder.update_history(self._measured_q(), self.sensed.qd, self.joint_targets)
        self._ep_len += 1
        lin_err, yaw_err = tracking_errors(self.state.lin_vel_b, self.state.ang_vel_b, self.commands.commands)
        self._ep_lin_err += lin_err
        self._ep_yaw_err += yaw_err
        yaw = yaw_of(self.state.base_rot)
        self.terrain_stage.track(self.state.lin_vel_w, self.commands.drawn, yaw)
        self.commands.step(yaw)

        diverged = self.sim.diverged.copy()
        terminated = fell(self.state, self.cfg.terminations) | diverged
        time_out = (self._ep_len >= self.max_episode_length) | self.terrain_stage.off_tile(self.state.base_pos[:, :2])
        reward, terms = self.rewards.compute(self._reward_context(terminated))
        for k, v in terms.items():
            self._ep_sums[k] += v
        done = terminated | time_out
        extras = {"time_outs": torch.from_numpy(time_out & ~terminated), "log": {}}
        done_ids = np.flatnonzero(done)
        if done_ids.size:
            extras["log"] = self._episode_log(done_ids, terminated)
            self.terrain_stage.end_episodes(done_ids, terminated)
            extras["log"].update(self.terrain_stage.log())
            self.diverged_total += int(diverged.sum())
            self.reset_envs(done_ids)
        extras["log"]["/sim/diverged_total"] = float(self.diverged_total)
        self.refresh_observations()
        reward = np.nan_to_num(reward, nan=0.0, posinf=0.0, neginf=0.0)
        return self._obs, torch.from_numpy(reward.astype(np.float32)), torch.from_numpy(done), extras

    # ------------------------------------------------------------------ stages
    def _read_state(self, env_ids: np.ndarray | None = None) -> None:
        """Robot state, what the robot senses of it (`sensed`: the state its observation delay ago), foot positions
        (kinematic model + base pose) and terrain scan, once per step; `env_ids`: only these envs changed since
        the last read (their reset), so only their terrain scan is redone."""
        self.state = RobotState.from_sim(self.sim, self.robot)
        self.sensed = self.state if self.obs_delay is None else dataclasses.replace(
            self.state, **RobotState.proprioception(*self.obs_delay.delayed(), self.robot))
        feet_b = self.actions_stage.kin.forward(self.state.q)
        self.foot_pos_w = feet_b @ self.state.base_rot.transpose(0, 2, 1) + self.state.base_pos[:, None]
        self._scan_terrain(env_ids)

    def _scan_terrain(self, env_ids: np.ndarray | None = None) -> None:
        """`foot_scan` and `foot_normals` around the feet of all envs, or of `env_ids` (the others' are kept)."""
        if env_ids is None or len(env_ids) == self.num_envs:
            self.foot_scan, self.foot_normals = self.obs_builder.foot_scan(self.foot_pos_w, self.terrain)
            return
        scan, normals = self.obs_builder.foot_scan(self.foot_pos_w[env_ids], self.terrain, env_ids)
        self.foot_scan, self.foot_normals = self.foot_scan.copy(), self.foot_normals.copy()
        self.foot_scan[env_ids], self.foot_normals[env_ids] = scan, normals

    def _measured_q(self) -> np.ndarray:
        """Joint positions as the encoders report them (with the episode's bias, if randomized)."""
        off = self.randomizer.q_offset
        return self.sensed.q if off is None else self.sensed.q + off

    def _observe(self) -> TensorDict:
        state = self.sensed
        if self.randomizer.q_offset is not None:
            state = dataclasses.replace(state, q=self._measured_q())
        noise = None
        if self._noise_amp is not None:
            noise = self.randomizer.rng.uniform(None, -1.0, 1.0, (self._noise_amp.size,)) * self._noise_amp
        obs = self.obs_builder.compute(
            state, self.commands.commands, self.actions_stage.ftg.phase_features(),
            self.actions_stage.ftg.frequencies(), self.actions, self.foot_scan, self.foot_normals,
            self.friction, self.external_force, policy_noise=noise,
            body=self.randomizer.body_parameters() if self.cfg.privileged_body else None)
        if self.history is not None:   # the student measures what the policy group shows, noise included
            obs["student"] = obs["policy"]
            self.history.push(obs["student"], fresh=self._ep_len == 0)
        return TensorDict({k: torch.from_numpy(v) for k, v in obs.items()}, batch_size=[self.num_envs])

    def _reward_context(self, terminated: np.ndarray) -> RewardContext:
        feet = self.robot.num_feet
        clearance = self.foot_scan.reshape(-1, feet, self.foot_scan.shape[1] // feet).min(axis=2)  # above the highest point
        swing = self.actions_stage.ftg.phase >= np.pi
        return RewardContext(
            state=self.state, commands=self.commands.commands, actions=self.actions,
            last_actions=self.last_actions, last_last_actions=self.last_last_actions,
            foot_clearance=clearance, swing=swing, command_is_zero=self.commands.is_zero,
            terminated=terminated, default_q=self.robot.default_joint_pos, cfg=self.cfg.rewards)

    def _episode_log(self, ids: np.ndarray, terminated: np.ndarray) -> dict[str, float]:
        seconds = np.maximum(self._ep_len[ids], 1) * self.dt
        log = {f"/reward/{k}": float(np.mean(v[ids] / seconds)) for k, v in self._ep_sums.items()}
        log["/episode/length_s"] = float(np.mean(seconds))
        log["/episode/fall_rate"] = float(np.mean(terminated[ids]))
        log["/tracking/lin_vel_error"] = float(np.mean(self._ep_lin_err[ids] / np.maximum(self._ep_len[ids], 1)))
        log["/tracking/yaw_rate_error"] = float(np.mean(self._ep_yaw_err[ids] / np.maximum(self._ep_len[ids], 1)))
        return log

    # ------------------------------------------------------------------ resets
    def _feet_clear_height(self, env_ids: np.ndarray, xy: np.ndarray, yaw: np.ndarray, feet_b: np.ndarray) -> np.ndarray:
        """(n,) the lowest base height at which every foot sphere (at base-frame positions `feet_b` (n, 4, 3), the
        base at `xy` (n, 2) facing `yaw` (n,)) is above the ground under it (its centre and four rim points)."""
        r = self.robot.model.geom_size[self.robot.model.geom(f"foot_{LEGS[0]}").id, 0]
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        fx, fy = feet_b[:, :, 0], feet_b[:, :, 1]
        centre = np.stack([xy[:, None, 0] + c * fx - s * fy, xy[:, None, 1] + s * fx + c * fy], axis=-1)   # (n, 4, 2)
        ground = self.terrain_stage.query.ground_under(env_ids, centre, r)
        return (ground - feet_b[:, :, 2]).max(axis=1) + self.robot.foot_clearance

    def reset_envs(self, env_ids: np.ndarray) -> None:
        """Start new episodes in `env_ids` from randomized standing states."""
        n, m, r = len(env_ids), self.robot.model, self.robot
        init = self.cfg.init_state
        spawn = self.terrain_stage.reset(env_ids, self.sim.models)
        self.randomizer.reset(env_ids, self.sim.models, self.sim.datas, spawn.friction)
        if self.actuator.strength is not None:
            self.actuator.set_strength(env_ids, self.randomizer.motor_scale[env_ids])
        qpos = np.tile(m.qpos0, (n, 1))
        q = r.default_joint_pos + self.rng.uniform(env_ids, -init.joint_pos_noise, init.joint_pos_noise, (r.num_joints,))
        q = np.clip(q, r.joint_range[:, 0], r.joint_range[:, 1])
        qpos[:, r.qpos_idx] = q
        yaw = self.rng.uniform(env_ids, -np.pi, np.pi) if init.random_yaw else np.zeros(n)
        qpos[:, 3:7] = yaw_quat(yaw)
        feet_b = self.actions_stage.kin.forward(q)
        qpos[:, 2] = -feet_b[:, :, 2].min(axis=1) + r.foot_clearance + init.drop_height
        # on the tile's spawn point, facing along directional features (stairs)
        qpos[:, :2] = spawn.xy
        qpos[:, 2] += spawn.z
        qpos[spawn.directional, 3:7] = yaw_quat(spawn.yaw[spawn.directional])
        if self.terrain_stage.heightfield:   # a foot outside the spawn footprint may stand over higher ground (steps)
            yaw = np.where(spawn.directional, spawn.yaw, yaw)
            qpos[:, 2] = np.maximum(qpos[:, 2], self._feet_clear_height(env_ids, qpos[:, :2], yaw, feet_b) + init.drop_height)
        self.commands.heading[np.asarray(env_ids)[spawn.directional]] = spawn.yaw[spawn.directional]
        qvel = np.zeros((n, m.nv))
        qvel[:, :3] = self.rng.uniform(env_ids, -init.base_lin_vel_noise, init.base_lin_vel_noise, (3,))
        qvel[:, 3:6] = self.rng.uniform(env_ids, -init.base_ang_vel_noise, init.base_ang_vel_noise, (3,))
        self.sim.set_state(env_ids, qpos, qvel)
        if self.action_delay is not None:
            self.action_delay.reset(env_ids, q)
        if self.obs_delay is not None:
            self.obs_delay.reset(env_ids, qpos, qvel)
        self._start_episodes(env_ids, q)

    def _start_episodes(self, env_ids: np.ndarray, q: np.ndarray) -> None:
        """After the sim state of `env_ids` is set (standing at joint positions `q`): actuator, FTG, history,
        commands and episode counters start afresh, and the state is read."""
        self.actuator.reset(env_ids)
        self.actions_stage.reset(env_ids, self.rng)
        self.obs_builder.reset(env_ids)
        self.commands.resample(env_ids)
        self.joint_targets[env_ids] = q
        for buf in (self.actions, self.last_actions, self.last_last_actions):
            buf[env_ids] = 0.0
        self._ep_len[env_ids] = 0
        self._ep_lin_err[env_ids] = 0.0
        self._ep_yaw_err[env_ids] = 0.0
        for v in self._ep_sums.values():
            v[env_ids] = 0.0
        self._read_state(env_ids)

    # ------------------------------------------------------------------ training-loop hooks
    def set_external_force(self, force: np.ndarray) -> None:
        """Hold a world-frame force (N, 3) on every base until changed (evaluation pushes)."""
        self.randomizer.set_external_force(force, self.sim)

    def end_iteration(self, iteration: int) -> None:
        """Once per training iteration: lets the terrain curriculum update when due."""
        self.terrain_stage.end_iteration(iteration)

    def curriculum_state(self) -> dict:
        """The terrain curriculum's state (JSON-able; empty without a curriculum), for checkpoints."""
        return self.terrain_stage.state_dict()

    def load_curriculum_state(self, state: dict, restart_at: int | None = None, by_type: bool = False) -> None:
        """Restore `curriculum_state()` (resume; `restart_at`: fine-tuning, the iteration count starts anew there;
        `by_type`: filters may come from another mix of the same terrain types); a no-op without a curriculum."""
        self.terrain_stage.load_state_dict(state, restart_at, by_type)

    def save_curriculum_plots(self, folder: str | Path) -> list[Path]:
        """PNGs of the curriculum's particle history (none without a curriculum)."""
        return self.terrain_stage.save_plots(folder)

    def close(self) -> None:
        self.sim.close()
