"""Actuator-data collection: drive the simulated robot through a *hardware proxy* actuator with wide-band
excitation and log what a real drive log would hold (docs/design.md §6: log the drives → fit a net → train through it).

Per env and leg, the foot follows IK'd excitation around its nominal stance (in the base frame), re-drawn
every `redraw_s`: sums of sines (each tone with its own 3-D direction), log chirps, or steps, with
frequencies in `freq_hz` (1–25 Hz) and amplitudes in `amplitude_m` (5–10 cm) that roll off as
`rolloff_hz / f` above `rolloff_hz` (a 10 cm foot motion at 25 Hz would be ~16 m/s). Each episode is
either *free* (the robot stands on its own legs and is pushed; it resets when it falls) or *harnessed*
(a spring-damper on the base, as a crane holds a robot on a test stand, carries its weight at a height
that drifts slowly so the feet swing freely, come down, and press into the ground). Feet therefore make
and break contact throughout. The torque is the proxy's output for the logged inputs.

Log format (`.npz`; write the same from a real robot to fit a net with scripts/train_actuator.py):

    dt            ()       float   sampling period [s]: here the physics timestep (5 ms by default)
    q_target      (T, J)   float   joint position target sent to the drive at sample t [rad]
    q             (T, J)   float   measured joint position at sample t [rad]
    qd            (T, J)   float   measured joint velocity at sample t [rad/s]
    tau           (T, J)   float   joint torque at sample t [N·m] (drive output / joint torque sensor)
    segment       (T,)     int     recording id; rows of one continuous recording are contiguous and share
                                   an id, a new id starts wherever the recording restarts (another env,
                                   a reset, another logging session). Optional; fitting never lets a
                                   history window cross a segment start.
    foot_contact  (T, 4)   bool    optional diagnostic (ignored by fitting): foot touching the ground.

One row per time step, J = 12 columns in the robot's canonical joint order (legs LF, RF, LH, RH × joints
HAA, HFE, KFE; any fixed order works for fitting, as all joints share one net). Convention:
tau[t] = drive(q_target[≤ t], q[≤ t], qd[≤ t]) — target and measurements at the same instant, the torque
the drive produced in response. Envs are concatenated along time, each episode its own segment.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from legged_lbc.actuators import ActuatorConfig, make_actuator
from legged_lbc.config import ConfigError
from legged_lbc.files import write_atomic
from legged_lbc.sim.kinematics import LegKinematics
from legged_lbc.sim.math3d import quat_to_matrix, yaw_quat
from legged_lbc.sim.robot import Robot, load_robot
from legged_lbc.sim.batched import BatchedSim

PROXY_TYPES = ("sea", "pd", "net", "reference_mlp", "reference_lstm")
MULTISINE, CHIRP, STEP = 0, 1, 2


def parse_proxy(spec: str) -> ActuatorConfig:
    """'sea' | 'sea:SEA.yaml' | 'pd' | 'net:PATH' | 'reference_mlp:PATH' | 'reference_lstm:PATH' → ActuatorConfig."""
    kind, _, path = spec.partition(":")
    if kind not in PROXY_TYPES:
        raise ConfigError(f"proxy '{spec}': unknown actuator type '{kind}'; valid: {list(PROXY_TYPES)} "
                          f"(network types as TYPE:PATH)")
    if kind in ("net", "reference_mlp", "reference_lstm") and not path:
        raise ConfigError(f"proxy '{spec}': type '{kind}' needs a file, e.g. {kind}:path/to/net")
    if path and not Path(path).is_file():
        raise ConfigError(f"proxy '{spec}': file '{path}' not found")
    return ActuatorConfig(type=kind, path=path)


@dataclass
class CollectConfig:
    """How much data, and how the robot is excited while it is logged."""

    robot: str = "anymal_c"
    num_envs: int = 32
    minutes: float = 7.0
    """Simulated minutes of data in total (summed over envs); 7 min at 5 ms × 12 joints ≈ 1 M samples."""
    seed: int = 0
    num_threads: int = 0
    """Physics threads; 0 = one per core."""
    freq_hz: tuple[float, float] = (1.0, 25.0)
    amplitude_m: tuple[float, float] = (0.05, 0.10)
    rolloff_hz: float = 5.0
    """Above this frequency the foot amplitude falls as rolloff_hz / f."""
    num_tones: int = 3
    kind_probs: tuple[float, float, float] = (0.5, 0.35, 0.15)
    """Probabilities of a sum of sines, a chirp, a step, per re-draw."""
    redraw_s: tuple[float, float] = (1.0, 4.0)
    step_hold_s: tuple[float, float] = (0.2, 0.8)
    ramp_s: float = 0.15
    """Sines and chirps fade in and out over this time (no target jumps except deliberate steps)."""
    stance_dz_m: tuple[float, float] = (-0.03, 0.06)
    """Per-episode shift of the nominal feet towards (+) / away from (−) the base."""
    episode_s: tuple[float, float] = (4.0, 12.0)
    harness_prob: float = 0.5
    harness_height_m: tuple[float, float] = (-0.04, 0.14)
    """Range of the harness height above the standing height (negative: feet pressed into the ground)."""
    harness_period_s: tuple[float, float] = (2.0, 8.0)
    push_interval_s: tuple[float, float] = (1.0, 4.0)
    push_duration_s: tuple[float, float] = (0.05, 0.3)
    push_force_n: tuple[float, float] = (30.0, 150.0)
    max_tilt_rad: float = 1.0
    min_base_height_m: float = 0.2

    def validate(self) -> None:
        if self.num_envs < 1 or self.minutes <= 0:
            raise ConfigError(f"num_envs must be >= 1 and minutes > 0, got {self.num_envs}, {self.minutes}")
        if not 0 < self.freq_hz[0] <= self.freq_hz[1]:
            raise ConfigError(f"freq_hz must be 0 < low <= high, got {self.freq_hz}")
        if abs(sum(self.kind_probs) - 1.0) > 1e-6:
            raise ConfigError(f"kind_probs must sum to 1, got {self.kind_probs}")


@dataclass
class CollectResult:
    """The log (format in the module docstring) and collection statistics."""

    log: dict[str, np.ndarray]
    stats: dict = field(default_factory=dict)


class _Excitation:
    """Per (env, leg) foot-offset generators in the base frame, re-drawn when their duration is over."""

    def __init__(self, cfg: CollectConfig, num_envs: int, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        n, k = num_envs, cfg.num_tones
        self.kind = np.zeros((n, 4), dtype=int)
        self.t0, self.dur = np.zeros((n, 4)), np.zeros((n, 4))
        self.dirs = np.zeros((n, 4, k, 3))
        self.freqs, self.phases, self.weights = np.ones((n, 4, k)), np.zeros((n, 4, k)), np.zeros((n, 4, k))
        self.amp, self.f0, self.f1 = np.zeros((n, 4)), np.ones((n, 4)), np.ones((n, 4))

    def _gain(self, f: np.ndarray) -> np.ndarray:
        return np.minimum(1.0, self.cfg.rolloff_hz / f)

    def draw(self, mask: np.ndarray, now: np.ndarray) -> None:
        """Re-draw the (env, leg) entries where `mask` (N, 4) is set; `now` (N,) is each env's time."""
        env, leg = np.nonzero(mask)
        m, cfg, rng = env.size, self.cfg, self.rng
        if m == 0:
            return
        lo, hi = np.log(cfg.freq_hz[0]), np.log(cfg.freq_hz[1])
        kind = rng.choice(3, size=m, p=list(cfg.kind_probs))
        dirs = rng.normal(size=(m, cfg.num_tones, 3))
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True) + 1e-12
        amp = rng.uniform(*cfg.amplitude_m, m)
        freqs = np.exp(rng.uniform(lo, hi, (m, cfg.num_tones)))
        w = rng.uniform(0.3, 1.0, (m, cfg.num_tones))
        w *= self._gain(freqs) / w.sum(axis=1, keepdims=True)  # peak ≤ amp × gain
        dur = np.where(kind == STEP, rng.uniform(*cfg.step_hold_s, m), rng.uniform(*cfg.redraw_s, m))
        self.kind[env, leg], self.t0[env, leg], self.dur[env, leg] = kind, now[env], dur
        self.dirs[env, leg], self.amp[env, leg] = dirs, amp
        self.freqs[env, leg], self.weights[env, leg] = freqs, w * amp[:, None]
        self.phases[env, leg] = rng.uniform(0, 2 * np.pi, (m, cfg.num_tones))
        self.f0[env, leg] = np.exp(rng.uniform(lo, hi, m))
        self.f1[env, leg] = np.exp(rng.uniform(lo, hi, m))

    def offsets(self, now: np.ndarray) -> np.ndarray:
        """(N, 4, 3) foot offsets at env times `now` (N,); expired generators are re-drawn first."""
        self.draw(now[:, None] >= self.t0 + self.dur, now)
        tau = now[:, None] - self.t0                                    # (N, 4) time into the draw
        sines = np.sin(2 * np.pi * self.freqs * tau[..., None] + self.phases) * self.weights
        multi = np.einsum("nlk,nlkd->nld", sines, self.dirs)
        log_ratio = np.log(self.f1 / self.f0)
        small = np.abs(log_ratio) < 1e-6
        rel = np.clip(tau / self.dur, 0.0, 1.0)
        f_inst = self.f0 * np.exp(log_ratio * rel)
        safe = np.where(small, 1.0, log_ratio)
        phase = np.where(small, 2 * np.pi * self.f0 * tau,
                         2 * np.pi * self.f0 * self.dur / safe * (np.exp(log_ratio * rel) - 1.0))
        chirp = (self.amp * self._gain(f_inst) * np.sin(phase + self.phases[..., 0]))[..., None] * self.dirs[:, :, 0]
        step = self.amp[..., None] * self.dirs[:, :, 0]
        fade = np.clip(np.minimum(tau, self.dur - tau) / self.cfg.ramp_s, 0.0, 1.0)
        out = np.where((self.kind == MULTISINE)[..., None], multi, chirp) * fade[..., None]
        return np.where((self.kind == STEP)[..., None], step, out)


class ActuatorDataCollector:
    """N simulated robots driven through a proxy actuator; `run(steps)` returns the concatenated log."""

    def __init__(self, cfg: CollectConfig, proxy: ActuatorConfig, robot: Robot | None = None) -> None:
        cfg.validate()
        self.cfg, self.proxy = cfg, proxy
        self.robot = robot or load_robot(cfg.robot)
        r, n = self.robot, cfg.num_envs
        self.rng = np.random.default_rng(cfg.seed)
        self.dt = float(r.model.opt.timestep)
        self.sim = BatchedSim(r.model, n, cfg.num_threads or None)
        self.kin = LegKinematics.from_robot(r)
        j = r.num_joints
        self.actuator = make_actuator(proxy, n, j, self.dt, np.full(j, r.cfg.kp), np.full(j, r.cfg.kd),
                                      r.effort_limit)
        self.excitation = _Excitation(cfg, n, self.rng)
        self.base_id = r.model.body(r.cfg.base_body).id
        self.mass = float(mujoco.mj_getTotalmass(r.model))
        self.clearance = r.foot_clearance
        self.base_adr = r.body_contact_adr["base"]
        self.now = np.zeros(n)
        self.episode = np.arange(n)
        self.next_episode = n
        for name in ("ep_end", "stance_dz", "stand_z", "h_mid", "h_amp", "h_freq", "h_phase",
                     "push_next", "push_end"):
            setattr(self, name, np.zeros(n))
        self.harness = np.zeros(n, dtype=bool)
        self.anchor = np.zeros((n, 2))
        self.push_force = np.zeros((n, 3))
        self.q_target = np.tile(r.default_joint_pos, (n, 1))
        self.stats = {"resets": 0, "falls": 0, "diverged": 0, "pushes": 0}
        self._reset(np.arange(n))

    # ------------------------------------------------------------------ episodes
    def _reset(self, ids: np.ndarray) -> None:
        cfg, r, rng, m = self.cfg, self.robot, self.rng, len(ids)
        self.harness[ids] = rng.random(m) < cfg.harness_prob
        self.stance_dz[ids] = rng.uniform(*cfg.stance_dz_m, m)
        feet = self.kin.nominal_foot_pos()[None] + np.array([0.0, 0.0, 1.0]) * self.stance_dz[ids, None, None]
        q = np.clip(self.kin.inverse(feet), r.joint_range[:, 0], r.joint_range[:, 1])
        self.stand_z[ids] = -self.kin.forward(q)[:, :, 2].min(axis=1) + self.clearance
        lo, hi = cfg.harness_height_m
        self.h_mid[ids] = rng.uniform(lo, hi, m)
        self.h_amp[ids] = rng.uniform(0.3, 1.0, m) * np.minimum(self.h_mid[ids] - lo, hi - self.h_mid[ids])
        self.h_freq[ids] = 1.0 / rng.uniform(*cfg.harness_period_s, m)
        self.h_phase[ids] = rng.uniform(0, 2 * np.pi, m)
        qpos = np.tile(r.model.qpos0, (m, 1))
        qpos[:, r.qpos_idx] = q
        qpos[:, 3:7] = yaw_quat(rng.uniform(-np.pi, np.pi, m))
        qpos[:, 2] = self.stand_z[ids] + np.where(self.harness[ids], self._harness_height(ids, 0.0), 0.01)
        self.sim.set_state(ids, qpos, np.zeros((m, r.model.nv)))
        self.anchor[ids] = qpos[:, :2]
        self.actuator.reset(ids)
        self.q_target[ids] = q
        self.now[ids] = 0.0
        self.ep_end[ids] = rng.uniform(*cfg.episode_s, m)
        self.push_next[ids] = rng.uniform(*cfg.push_interval_s, m)
        self.push_end[ids] = 0.0
        self.episode[ids] = self.next_episode + np.arange(m)
        self.next_episode += m
        mask = np.zeros((self.cfg.num_envs, 4), dtype=bool)
        mask[ids] = True
        self.excitation.draw(mask, self.now)

    def _harness_height(self, ids: np.ndarray | slice, now: np.ndarray | float) -> np.ndarray:
        """Harness height above the standing height."""
        return self.h_mid[ids] + self.h_amp[ids] * np.sin(2 * np.pi * self.h_freq[ids] * now + self.h_phase[ids])

    # ------------------------------------------------------------------ forces
    def _wrench(self) -> np.ndarray:
        """(N, 6) world-frame force and torque on the base: harness spring-damper (harnessed envs) + pushes."""
        qpos, qvel, n = self.sim.qpos, self.sim.qvel, self.cfg.num_envs
        rot = quat_to_matrix(qpos[:, 3:7] / np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True).clip(1e-9))
        mg, k_z, k_xy, k_rot = self.mass * 9.81, 8000.0, 2000.0, 400.0
        c_z, c_xy, c_rot = 2 * np.sqrt(k_z * self.mass), 2 * np.sqrt(k_xy * self.mass), 60.0
        target_z = self.stand_z + self._harness_height(slice(None), self.now)
        force = np.zeros((n, 3))
        force[:, :2] = k_xy * (self.anchor - qpos[:, :2]) - c_xy * qvel[:, :2]
        force[:, 2] = mg + k_z * (target_z - qpos[:, 2]) - c_z * qvel[:, 2]
        omega_w = np.einsum("nij,nj->ni", rot, qvel[:, 3:6])
        torque = k_rot * np.cross(rot[:, :, 2], np.array([0.0, 0.0, 1.0])) - c_rot * omega_w
        wrench = np.concatenate([force, torque], axis=1) * self.harness[:, None]
        # Pushes (all envs).
        start = self.now >= self.push_next
        if start.any():
            ids, cfg, rng = np.flatnonzero(start), self.cfg, self.rng
            ang = rng.uniform(0, 2 * np.pi, ids.size)
            mag = rng.uniform(*cfg.push_force_n, ids.size)
            self.push_force[ids] = np.stack([mag * np.cos(ang), mag * np.sin(ang),
                                             rng.uniform(-0.2, 0.2, ids.size) * mag], axis=1)
            self.push_end[ids] = self.now[ids] + rng.uniform(*cfg.push_duration_s, ids.size)
            self.push_next[ids] = self.now[ids] + rng.uniform(*cfg.push_interval_s, ids.size)
            self.stats["pushes"] += int(ids.size)
        wrench[:, :3] += self.push_force * (self.now < self.push_end)[:, None]
        return wrench

    def _done(self) -> tuple[np.ndarray, np.ndarray]:
        """(fallen, timed_out) per env after a physics step."""
        qpos, sim, cfg = self.sim.qpos, self.sim, self.cfg
        q = qpos[:, 3:7] / np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True).clip(1e-9)
        up_z = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
        fell = up_z < np.cos(np.where(self.harness, 1.3, cfg.max_tilt_rad))
        free = ~self.harness
        fell |= free & (qpos[:, 2] < cfg.min_base_height_m)
        if self.base_adr.size:
            fell |= free & (sim.sensordata[:, self.base_adr] > 0).any(axis=1)
        bad = sim.diverged | ~np.isfinite(qpos).all(axis=1)
        self.stats["diverged"] += int(bad.sum())
        sim.diverged[:] = False
        return fell | bad, (self.now >= self.ep_end) & ~fell & ~bad

    # ------------------------------------------------------------------ main loop
    def run(self, steps_per_env: int, progress: bool = True) -> CollectResult:
        """Simulate `steps_per_env` physics steps in every env; return the log, envs concatenated in time."""
        from tqdm import tqdm

        r, n, j = self.robot, self.cfg.num_envs, 12
        buf = {k: np.zeros((steps_per_env, n, j)) for k in ("q_target", "q", "qd", "tau")}
        seg = np.zeros((steps_per_env, n), dtype=np.int64)
        contact = np.zeros((steps_per_env, n, 4), dtype=bool)
        fa = r.foot_force_adr
        nominal = self.kin.nominal_foot_pos()[None]
        lower, upper = r.joint_range[:, 0], r.joint_range[:, 1]
        s = 0

        def torque_fn(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
            q, qd = qpos[:, r.qpos_idx], qvel[:, r.qvel_idx]
            tau = self.actuator.compute_torque(self.q_target, q, qd)
            buf["q_target"][s], buf["q"][s], buf["qd"][s], buf["tau"][s] = self.q_target, q, qd, tau
            ctrl = np.empty_like(tau)
            ctrl[:, r.ctrl_idx] = tau
            return ctrl

        start = time.perf_counter()
        bar = tqdm(total=steps_per_env * n * j, unit="sample", unit_scale=True, desc="collect",
                   disable=not progress, dynamic_ncols=True)
        for s in range(steps_per_env):
            feet = nominal + self.excitation.offsets(self.now)
            feet[..., 2] += self.stance_dz[:, None]
            self.q_target = np.clip(self.kin.inverse(feet), lower, upper)
            wrench = self._wrench()
            self.sim.xfrc[:, self.base_id] = wrench
            seg[s] = self.episode
            contact[s] = self.sim.sensordata[:, fa] > 0
            self.sim.step(torque_fn, 1)
            self.now += self.dt
            fell, timed_out = self._done()
            ids = np.flatnonzero(fell | timed_out)
            if ids.size:
                self.stats["falls"] += int(fell.sum())
                self.stats["resets"] += int(ids.size)
                self._reset(ids)
            if s % 50 == 49 or s == steps_per_env - 1:
                bar.n = (s + 1) * n * j
                bar.refresh()
        bar.close()
        wall = time.perf_counter() - start
        log = {k: np.ascontiguousarray(v.transpose(1, 0, 2)).reshape(-1, j) for k, v in buf.items()}
        log["foot_contact"] = contact.transpose(1, 0, 2).reshape(-1, 4)
        flat = seg.T.reshape(-1)  # episode ids are unique across envs: a change marks a new segment
        log["segment"] = np.concatenate([[0], np.cumsum(flat[1:] != flat[:-1])]).astype(np.int64)
        log["dt"] = np.array(self.dt)
        changes = int(np.sum(contact[1:] != contact[:-1]))
        self.stats.update({"samples": int(steps_per_env * n * j), "time_steps": int(steps_per_env * n),
                           "segments": int(log["segment"].max() + 1), "contact_changes": changes,
                           "contact_fraction": float(contact.mean()), "wall_s": wall,
                           "samples_per_s": steps_per_env * n * j / max(wall, 1e-9), "proxy": self.proxy.type,
                           "dt": self.dt, "num_envs": n, "tau_rms_nm": float(np.sqrt(np.mean(log["tau"] ** 2)))})
        return CollectResult(log=log, stats=dict(self.stats))

    def close(self) -> None:
        self.sim.close()


def collect(cfg: CollectConfig, proxy: ActuatorConfig | str, progress: bool = True,
            robot: Robot | None = None) -> CollectResult:
    """Collect `cfg.minutes` simulated minutes (over all envs) of proxy-actuator data."""
    proxy = parse_proxy(proxy) if isinstance(proxy, str) else proxy
    collector = ActuatorDataCollector(cfg, proxy, robot)
    try:
        steps = max(1, int(np.ceil(cfg.minutes * 60.0 / collector.dt / cfg.num_envs)))
        return collector.run(steps, progress=progress)
    finally:
        collector.close()


def save_log(path: str | Path, log: dict[str, np.ndarray]) -> Path:
    """Write a log as `.npz` atomically."""
    return write_atomic(path, lambda f: np.savez(f, **log))
