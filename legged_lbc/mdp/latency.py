"""Sensing-to-actuation latency (docs/design.md §6.2): joint targets that reach the actuator late and observations
that are old, both counted in physics steps (`sim.timestep`, 5 ms for ANYmal C), fixed or drawn per episode.

Action delay d: the targets the policy issues at policy step t act from physics step t·decimation + d on; before
that the actuator keeps the previous ones. Inside one policy step (physics substeps k = 0 … decimation − 1) the
actuator therefore sees the targets issued ceil((d − k) / decimation) policy steps ago, so a delay that is not a
whole number of policy steps switches targets mid-step, where the actuator runs (MuJoCo servos, the compiled net
callback or numpy): `ActionDelay.per_substep` gives the (N, substeps, joints) targets of every physics step.

Observation delay d: what the robot measures (joint positions and velocities, base orientation, angular and
linear velocity) is the state d physics steps before the end of the policy step; the command, the FTG phases
and the policy's own last action are the controller's and are current. The privileged group, rewards and
terminations read the true current state. `ObservationDelay` keeps the last physics steps' qpos/qvel.

Off (both ranges [0, 0]) the env never builds these stages, so it is bit-identical to an env without them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from legged_lbc.config import ConfigError
from legged_lbc.mdp.env_random import EnvRandom


@dataclass
class LatencyConfig:
    """Delays in physics steps (`sim.timestep` each); [lo, hi] draws an integer uniformly per episode, [d, d] is
    fixed. The suite's latency axis sets both to half the sensing-to-actuation latency it names."""

    action_steps: list[int] = field(default_factory=lambda: [0, 0])
    """Physics steps from the policy's output to the actuator (communication, the drive's own loop)."""
    observation_steps: list[int] = field(default_factory=lambda: [0, 0])
    """Age of the measurements the policy sees, in physics steps (sensor filtering, estimation, transport)."""

    def validate(self) -> None:
        for key in ("action_steps", "observation_steps"):
            lo_hi = getattr(self, key)
            if (len(lo_hi) != 2 or any(isinstance(v, bool) or not isinstance(v, int) for v in lo_hi)
                    or lo_hi[0] < 0 or lo_hi[0] > lo_hi[1]):
                raise ConfigError(f"env.latency.{key} must be [low, high] whole physics steps with 0 <= low <= high "
                                  f"(e.g. [0, 4] = 0-20 ms at 5 ms steps), got {lo_hi}")

    @property
    def enabled(self) -> bool:
        return self.action_steps != [0, 0] or self.observation_steps != [0, 0]

    def as_metadata(self, timestep: float) -> dict:
        """What an exported policy states about the delays it was trained for."""
        return {"action_steps": list(self.action_steps), "observation_steps": list(self.observation_steps),
                "physics_timestep_s": float(timestep),
                "action_ms": [round(v * timestep * 1e3, 6) for v in self.action_steps],
                "observation_ms": [round(v * timestep * 1e3, 6) for v in self.observation_steps]}


def fixed_latency(total_ms: float, timestep: float) -> LatencyConfig:
    """A fixed sensing-to-actuation latency of `total_ms`, split evenly into observation and action delay (the odd
    physics step, if any, on the action side)."""
    steps = int(round(total_ms * 1e-3 / timestep))
    if steps < 0 or abs(steps * timestep * 1e3 - total_ms) > 1e-6:
        raise ConfigError(f"latency {total_ms:g} ms is not a non-negative whole number of {timestep * 1e3:g} ms "
                          f"physics steps")
    obs = steps // 2
    return LatencyConfig(action_steps=[steps - obs, steps - obs], observation_steps=[obs, obs])


def _draw(lo_hi: list[int], ids: np.ndarray, rng: EnvRandom) -> np.ndarray:
    lo, hi = lo_hi
    return np.full(len(ids), lo) if lo == hi else rng.integers(ids, lo, hi + 1)


class ActionDelay:
    """The last policy steps' joint targets per env, and the per-physics-step targets a delay makes of them."""

    def __init__(self, steps: list[int], num_envs: int, num_joints: int, decimation: int,
                 rng: EnvRandom) -> None:
        self.range, self.decimation, self.rng = steps, decimation, rng
        self.lags = int(np.ceil(steps[1] / decimation))
        self.queue = np.zeros((num_envs, self.lags + 1, num_joints))
        """queue[:, j]: the targets issued j policy steps ago."""
        self.delay = np.zeros(num_envs, dtype=np.int64)
        self._k = np.arange(decimation)

    def reset(self, env_ids: np.ndarray, targets: np.ndarray) -> None:
        """New episodes: a new delay, and every past target = the standing pose the episode starts from."""
        self.delay[env_ids] = _draw(self.range, env_ids, self.rng)
        self.queue[env_ids] = targets[:, None]

    def per_substep(self, targets: np.ndarray) -> np.ndarray:
        """Push this step's targets (N, joints); (N, decimation, joints) the targets each physics step applies."""
        self.queue = np.roll(self.queue, 1, axis=1)
        self.queue[:, 0] = targets
        lag = np.clip(-np.floor_divide(self._k[None] - self.delay[:, None], self.decimation), 0, self.lags)
        return np.take_along_axis(self.queue, lag[:, :, None], axis=1)


class ObservationDelay:
    """The last physics steps' qpos/qvel per env; `delayed` gives each env's state its delay ago."""

    def __init__(self, steps: list[int], num_envs: int, nq: int, nv: int, rng: EnvRandom) -> None:
        self.range, self.rng = steps, rng
        depth = steps[1] + 1
        self.qpos = np.zeros((num_envs, depth, nq))
        self.qvel = np.zeros((num_envs, depth, nv))
        """[:, j]: the state j physics steps ago (j = 0: now)."""
        self.delay = np.zeros(num_envs, dtype=np.int64)

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """New episodes: a new delay; the past is the initial state (the robot measured it standing)."""
        self.delay[env_ids] = _draw(self.range, env_ids, self.rng)
        self.qpos[env_ids] = qpos[:, None]
        self.qvel[env_ids] = qvel[:, None]

    def push(self, qpos_steps: np.ndarray, qvel_steps: np.ndarray) -> None:
        """Append the (N, substeps, nq / nv) states of the physics steps just taken, oldest first."""
        k = min(qpos_steps.shape[1], self.qpos.shape[1])
        new_q, new_v = qpos_steps[:, ::-1][:, :k], qvel_steps[:, ::-1][:, :k]
        self.qpos = np.concatenate([new_q, self.qpos[:, :self.qpos.shape[1] - k]], axis=1)
        self.qvel = np.concatenate([new_v, self.qvel[:, :self.qvel.shape[1] - k]], axis=1)

    def delayed(self) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) of each env `delay` physics steps ago."""
        rows = np.arange(self.delay.shape[0])
        return self.qpos[rows, self.delay], self.qvel[rows, self.delay]
