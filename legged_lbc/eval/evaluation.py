"""Deterministic evaluation of a policy: episodes in parallel envs, commands from the evaluation ranges
(one every 5 s, drawn by the seed) or fixed, and the walking metrics.

An episode succeeds when the robot does not fall and progresses along the commanded direction by at least half
the commanded distance. On heightfield terrain the default command is 0.6 m/s forward (across stairs), progress
is the base's displacement along the start direction (reaching the tile's edge ends its episode early, as a
success if far enough), and a straight command (ωz = 0) steers ωz back to the start heading, as legged_gym's
heading command. On flat ground progress is the base velocity along each step's commanded direction,
integrated, against the commanded distance (the speed's integral), both skipping the first second after each
command change as the tracking errors do: standing still under a walking command fails.
An optional lateral push (N) is held on the base for `push_duration_s` (5 s by default) in the middle of the
episodes. `EvalResult.per_episode`
keeps each episode's outcome (fall time, progress, lowest foot friction) for failure analysis.

By default the evaluation keeps the policy's training randomization (friction, mass, motor strength, encoder
offsets, observation noise; pushes off). `nominal=True` evaluates the nominal robot instead, as legged_gym's and
Isaac Lab's play configs do: no domain randomization and each terrain tile at its type's mean friction."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import CommandConfig, EnvConfig
from legged_lbc.mdp.commands import tracking_errors
from legged_lbc.sim.math3d import yaw_of
from legged_lbc.mdp.latency import LatencyConfig
from legged_lbc.mdp.randomization import RandomizationConfig

EVAL_RANGES = {"lin_vel_x": [-1.0, 1.0], "lin_vel_y": [-0.5, 0.5], "ang_vel_z": [-1.0, 1.0]}
COMMAND_PERIOD_S = 5.0
SETTLE_S = 1.0

TERRAIN_COMMAND = (0.6, 0.0, 0.0)
PUSH_DURATION_S = 5.0
PROGRESS_SHARE = 0.5
"""Terrain success: progress along the command >= PROGRESS_SHARE × commanded speed × seconds."""

WALK_CRITERION = {"mean_lin_vel_error": 0.15, "mean_yaw_rate_error": 0.25, "fall_rate": 0.02}


@dataclass
class EvalResult:
    success_rate: float
    fall_rate: float
    mean_lin_vel_error: float
    mean_yaw_rate_error: float
    episodes: int
    seconds: float
    terrain: str | None = None
    mean_progress_m: float | None = None
    push_n: float | None = None
    holds_heading: bool | None = None
    nominal: bool | None = None
    """True: nominal dynamics (no domain randomization, tiles at their mean friction); None: as trained."""
    slow_rate: float | None = None
    """Share of episodes without a fall whose progress stayed below the success bar."""
    push_duration_s: float | None = None
    per_episode: dict[str, list] | None = field(default=None, repr=False)
    """Per episode: success, fall_time_s (None: no fall), min_foot_friction and, on terrain, progress_m."""

    def walks(self) -> bool:
        """The walking criterion of the flat-ground teacher issue."""
        return (self.mean_lin_vel_error < WALK_CRITERION["mean_lin_vel_error"]
                and self.mean_yaw_rate_error < WALK_CRITERION["mean_yaw_rate_error"]
                and self.fall_rate < WALK_CRITERION["fall_rate"])

    def as_dict(self) -> dict:
        """The metrics; terrain/push keys only where they apply."""
        return {k: v for k, v in self.__dict__.items() if v is not None and k != "per_episode"}


def eval_env_config(base: EnvConfig, episodes: int, seconds: float, seed: int,
                    terrain: str | None = None, nominal: bool = False) -> EnvConfig:
    """The training env config turned into an evaluation one: one episode per env, no timeouts, no random
    pushes; `terrain` (flat or a spec `TYPE[:key=value,...]`) replaces the training terrain. `nominal`: no
    domain randomization at all (each latency at the low end of its range: a fixed delay stays, a training
    range [0, d] becomes none) and every terrain tile at its type's mean friction."""
    import copy

    cfg = copy.deepcopy(base)
    if nominal:
        cfg.randomization = RandomizationConfig()     # everything off
        lat = cfg.latency      # no draw per episode: each delay at its range's low end (a fixed delay stays)
        cfg.latency = LatencyConfig([lat.action_steps[0]] * 2, [lat.observation_steps[0]] * 2)
        cfg.terrain_nominal_friction = True
    if terrain is not None:
        cfg.terrain = terrain
    cfg.evaluation = True
    cfg.randomization.push.enabled = False
    cfg.num_envs, cfg.seed = episodes, seed
    cfg.episode_length_s = seconds + 10.0
    eval_commands(cfg.commands)
    return cfg


def eval_commands(commands: CommandConfig) -> CommandConfig:
    """The evaluation's random commands, whatever the policy trained with (here and in sim-to-sim): the
    evaluation ranges, a new command every COMMAND_PERIOD_S, none zero, every ωz drawn (a rough-config policy's
    heading commands would steer half of them: smaller, smoother ωz). Sets them on `commands` and returns it."""
    commands.resample_time_s = [COMMAND_PERIOD_S, COMMAND_PERIOD_S]
    commands.zero_prob = 0.0
    commands.heading_prob = 0.0
    for k, v in EVAL_RANGES.items():
        setattr(commands, k, list(v))
    return commands


def evaluate_checkpoint(path: str | Path, base: EnvConfig, episodes: int, seconds: float, seed: int,
                        terrain: str | None = None, command: tuple[float, float, float] | None = None, push: float = 0.0,
                        hold_heading: bool = True, nominal: bool = False,
                        adjust: Callable[[EnvConfig], None] | None = None, push_duration_s: float = PUSH_DURATION_S,
                        make_policy: Callable[[LeggedEnv], Callable] | None = None) -> EvalResult:
    """`evaluate` the policy saved at `path` in a fresh evaluation env built from `base` (its training env config,
    with any overrides) by `eval_env_config`, then changed by `adjust` (e.g. a fixed friction or payload); the
    env is closed afterwards. `make_policy(env)` replaces loading `path` (the `ftg` floor row)."""
    from legged_lbc.learning.policy import load_policy

    cfg = eval_env_config(base, episodes, seconds, seed, terrain, nominal)
    if adjust is not None:
        adjust(cfg)
    env = LeggedEnv(cfg)
    try:
        policy = make_policy(env) if make_policy is not None else load_policy(path, env)
        return evaluate(env, policy, seconds, command, push=push, hold_heading=hold_heading,
                        push_duration_s=push_duration_s)
    finally:
        env.close()


def evaluate(env: LeggedEnv, policy, seconds: float, command: tuple[float, float, float] | None = None,
             on_step=None, push: float = 0.0, hold_heading: bool = True,
             push_duration_s: float = PUSH_DURATION_S) -> EvalResult:
    """Run every env of `env` for `seconds` from a fresh reset; an env that falls counts as failed and
    its later samples are ignored. `push` (N): lateral force on the base for `push_duration_s` mid-episode
    (an impulse of push × push_duration_s). `hold_heading`:
    on terrain, a command with ωz = 0 steers ωz back to the start heading (stairs always do, as in training)."""
    n = env.num_envs
    terrain = env.terrain_stage.heightfield
    if command is None and terrain:
        command = TERRAIN_COMMAND
    if command is not None:
        env.commands.fixed = np.asarray(command, dtype=np.float64)
    env.reset_envs(np.arange(n))
    holds = terrain and hold_heading and command[2] == 0.0
    if terrain:   # walk straight: ωz holds the start heading (legged_gym's heading command)
        env.commands.steer_all(yaw_of(env.state.base_rot) if holds else None)
    obs = env.refresh_observations()
    friction = env.friction.min(axis=1)      # a new array: this episode's (a fall resets the env and redraws it)
    fall_time = np.full(n, np.nan)
    steps = int(round(seconds / env.dt))
    push_on = int(round(max(0.0, seconds - push_duration_s) / 2 / env.dt)) if push else -1
    push_off = push_on + max(1, int(round(push_duration_s / env.dt))) if push else -1
    if terrain:
        start = env.state.base_pos[:, :2].copy()
        speed = np.linalg.norm(env.commands.commands[:, :2], axis=1)
        yaw = yaw_of(env.state.base_rot)
        cmd_h = env.commands.commands[:, :2] / np.maximum(speed, 1e-9)[:, None]
        direction = np.stack([np.cos(yaw) * cmd_h[:, 0] - np.sin(yaw) * cmd_h[:, 1],
                              np.sin(yaw) * cmd_h[:, 0] + np.cos(yaw) * cmd_h[:, 1]], axis=1)
        finished = np.zeros(n, dtype=bool)
    progress = np.zeros(n)
    commanded = np.zeros(n)
    fell = np.zeros(n, dtype=bool)
    since_change = np.zeros(n)
    lin_err_sum = yaw_err_sum = 0.0
    count = 0
    for step in range(steps):
        if step == push_on:   # lateral: along the base's left axis at push start
            yaw = yaw_of(env.state.base_rot)
            env.set_external_force(push * np.stack([-np.sin(yaw), np.cos(yaw), np.zeros(n)], axis=1))
        elif step == push_off:
            env.set_external_force(np.zeros((n, 3)))
        cmd, drawn = env.commands.commands.copy(), env.commands.drawn.copy()
        with torch.inference_mode():
            obs, _, dones, extras = env.step(policy(obs))
        since_change += env.dt
        valid = ~fell & (since_change > SETTLE_S)
        timeouts = extras["time_outs"].numpy()
        new_fall = dones.numpy() & ~timeouts & ~fell
        fall_time[new_fall] = (step + 1) * env.dt
        fell |= new_fall
        valid &= ~fell
        if terrain:
            live = ~finished & ~dones.numpy()
            progress[live] = np.sum((env.state.base_pos[live, :2] - start[live]) * direction[live], axis=1)
            finished |= dones.numpy()
            valid &= ~finished
        else:   # flat: velocity along each step's command against the commanded distance (as the errors: not
            live = valid   # in the first second after a command change, nor after a fall)
            cmd_speed = np.linalg.norm(cmd[:, :2], axis=1)
            along = np.sum(env.state.lin_vel_b[:, :2] * cmd[:, :2], axis=1) / np.maximum(cmd_speed, 1e-9)
            progress[live] += along[live] * env.dt
            commanded[live] += cmd_speed[live] * env.dt
        lin_err, yaw_err = tracking_errors(env.state.lin_vel_b, env.state.ang_vel_b, cmd)
        lin_err_sum += float(lin_err[valid].sum())
        yaw_err_sum += float(yaw_err[valid].sum())
        count += int(valid.sum())
        changed = np.any(env.commands.drawn != drawn, axis=1)   # a new command, not the stairs' steering
        since_change[changed] = 0.0
        if on_step is not None:
            on_step(env)
    env.commands.fixed = None
    if push:
        env.set_external_force(np.zeros((n, 3)))
    success = ~fell
    nominal = env.cfg.terrain_nominal_friction and env.cfg.randomization == RandomizationConfig()
    extra: dict = {"push_n": float(push) if push else None, "nominal": True if nominal else None}
    per_episode: dict[str, list] = {"fall_time_s": [None if np.isnan(t) else float(t) for t in fall_time],
                                    "min_foot_friction": friction.tolist()}
    if terrain:
        far_enough = progress >= PROGRESS_SHARE * speed * seconds
        extra.update(terrain=env.cfg.terrain, holds_heading=bool(holds))
    else:
        far_enough = progress >= PROGRESS_SHARE * commanded - 1e-9
    extra.update(mean_progress_m=float(progress.mean()), slow_rate=float(np.mean(~fell & ~far_enough)))
    if push:
        extra["push_duration_s"] = float(push_duration_s)
    success &= far_enough
    per_episode["progress_m"] = progress.tolist()
    per_episode["success"] = success.tolist()
    return EvalResult(success_rate=float(np.mean(success)), fall_rate=float(np.mean(fell)),
                      mean_lin_vel_error=lin_err_sum / max(count, 1), mean_yaw_rate_error=yaw_err_sum / max(count, 1),
                      episodes=n, seconds=seconds, per_episode=per_episode, **extra)


def parse_command(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"--command must be vx,vy,wz (three numbers), got '{text}'")
    try:
        return tuple(float(p) for p in parts)  # type: ignore[return-value]
    except ValueError:
        raise ValueError(f"--command must be vx,vy,wz (three numbers), got '{text}'") from None
