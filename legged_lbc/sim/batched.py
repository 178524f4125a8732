"""Batched MuJoCo physics: N environments stepped by `mujoco.rollout` on a persistent C++ thread pool.

The batch's physics state lives in arrays (`state`, `qpos`, `qvel`, `sensordata`, `warmstart`, `xfrc`); one
`rollout` call steps all envs without taking the GIL, so numpy work in the main thread (actuator nets,
observations) never stalls the physics threads. Measured here (2 cores, 256 ANYmal envs): a Python thread
pool that called `mj_step` per env lost 25-40 % of the physics to GIL hand-offs as soon as the main thread
did numpy work between physics steps (an actuator net), because numpy holds the GIL for these small arrays.

Each env still owns an `MjData` (`datas[i]`), used for resets (`set_state`), model edits and rendering; it is
current after `set_state` and after `sync`. Between rollout calls the solver warm start is carried as
qacc ≈ Δqvel / dt of the last physics step (exact for the Euler integrator without joint damping up to
rounding), so consecutive calls behave like one continuous simulation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np
import threadpoolctl
from mujoco import rollout

TorqueFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(qpos (N, nq), qvel (N, nv)) → ctrl (N, nu), evaluated once per physics step for all envs."""
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED | mujoco.mjtState.mjSTATE_USERDATA
CALLBACK_USERDATA = 2
"""`nuserdata` of the robot models: per-env tags that route a physics step to a `StepCallback`."""


@dataclass
class StepCallback:
    """A controller that MuJoCo evaluates inside each physics step (`mjcb_control`, e.g. a compiled actuator
    net), so the physics threads run it without the GIL. It reads its inputs from ctrl and overwrites them."""

    userdata: np.ndarray
    """(N, nuserdata) tags written into every physics step's control vector (zeros: callback inactive)."""
    begin: Callable[[], None]
    """Called before each rollout call."""
    applied: Callable[[int], np.ndarray]
    """nstep → (N, nstep, nu): the ctrl the callback applied in the last rollout call."""


def default_num_threads() -> int:
    """Threads for physics: one per available core."""
    import os

    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


class BatchedSim:
    """Steps `num_envs` copies of one model (optionally one MjModel per env, same sizes)."""

    def __init__(self, model: mujoco.MjModel, num_envs: int, num_threads: int | None = None,
                 separate_models: bool = False) -> None:
        self.num_envs = num_envs
        self.model = model
        self.models = [mujoco.MjModel.__copy__(model) if separate_models else model for _ in range(num_envs)]
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.num_threads = max(1, min(num_threads or default_num_threads(), num_envs))
        # BLAS worker threads spin after each call and steal the cores the physics threads need.
        threadpoolctl.threadpool_limits(1, user_api="blas")
        self._rollout = rollout.Rollout(nthread=self.num_threads if self.num_threads > 1 else 0)
        self._scratch = [mujoco.MjData(model) for _ in range(self.num_threads)]
        nq, nv, nu = model.nq, model.nv, model.nu
        self.nstate = mujoco.mj_stateSize(model, STATE_SPEC)
        self._qpos_cols = slice(1, 1 + nq)           # FULLPHYSICS layout: time, qpos, qvel, act, ...
        self._qvel_cols = slice(1 + nq, 1 + nq + nv)
        self.state = np.zeros((num_envs, self.nstate))
        self.qpos = np.zeros((num_envs, nq))
        self.qvel = np.zeros((num_envs, nv))
        self.sensordata = np.zeros((num_envs, model.nsensordata))
        self.warmstart = np.zeros((num_envs, nv))
        self.xfrc = np.zeros((num_envs, model.nbody, 6))
        """External wrenches on the bodies (world frame, at the CoM), held until changed."""
        self.diverged = np.zeros(num_envs, dtype=bool)
        """Set when an env's state went non-finite or MuJoCo reset it after a bad qacc/qpos/qvel."""
        self.time = np.zeros(num_envs)
        self._expected_time = np.zeros(num_envs)
        self.ctrl = np.zeros((num_envs, nu))
        self.actuator_force = np.zeros((num_envs, nu))
        """Actuator forces of the last physics step (torques for the robot's joint actuators)."""
        self.callback: StepCallback | None = None
        """Set by `set_callback`: MuJoCo evaluates it in the physics step of `step_native`."""
        self.record: list[np.ndarray] | None = None
        """If a list, every physics step's control vector (N, nu + 6 nbody + nuserdata) is appended (benchmark
        replay); with a callback, ctrl holds what it applied and userdata is zero, so a replay is bare physics."""
        self.record_s = 0.0
        """Seconds spent copying into `record` (the benchmark subtracts it: training never records)."""
        self.rollout_s = 0.0
        """Seconds spent inside `rollout` calls (physics and any step callback, without the GIL), cumulative."""
        self.keep_substeps = False
        """If True, `substep_states` holds every physics step's state (N, substeps, nstate) of the last step call
        (observation delay reads it)."""
        self.substep_states: np.ndarray | None = None
        self._control: dict[int, np.ndarray] = {}
        self._out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._servo_scale = np.ones((num_envs, model.nu))
        self._servo_range_scale = np.ones((num_envs, model.nu))   # min(scale, 1)
        self._ctrl_limited = model.actuator_ctrllimited.astype(bool)   # MuJoCo clamps these ctrl values
        self._ctrl_lo, self._ctrl_hi = model.actuator_ctrlrange[:, 0].copy(), model.actuator_ctrlrange[:, 1].copy()
        trn = model.actuator_trnid[:, 0]
        self._act_qadr = model.jnt_qposadr[trn]
        self._act_vadr = model.jnt_dofadr[trn]
        self.gather()

    # ------------------------------------------------------------------ stepping
    def _buffers(self, nstep: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if nstep not in self._control:
            n, m = self.num_envs, self.model
            self._control[nstep] = np.zeros((n, nstep, m.nu + 6 * m.nbody + m.nuserdata))
            self._out[nstep] = (np.zeros((n, nstep, self.nstate)), np.zeros((n, nstep, m.nsensordata)))
        return (self._control[nstep], *self._out[nstep])

    def _rollout_steps(self, control: np.ndarray, nstep: int) -> np.ndarray:
        """Run `nstep` physics steps from `state`; returns the states (N, nstep, nstate) and updates the batch."""
        _, states, sens = self._buffers(nstep)
        nu, ud = self.model.nu, self.model.nu + 6 * self.model.nbody
        control[:, :, nu:ud] = self.xfrc.reshape(self.num_envs, 1, -1)
        control[:, :, ud:] = 0.0 if self.callback is None else self.callback.userdata[:, None]
        if self.callback is not None:
            self.callback.begin()
        t0 = time.perf_counter()
        self._rollout.rollout(self.models, self._scratch, self.state, control, control_spec=CONTROL_SPEC,
                              skip_checks=True, nstep=nstep, initial_warmstart=self.warmstart, state=states,
                              sensordata=sens)
        self.rollout_s += time.perf_counter() - t0
        before = states[:, -2, self._qvel_cols] if nstep > 1 else self.qvel
        self.warmstart[:] = (states[:, -1, self._qvel_cols] - before) / self.model.opt.timestep
        self.state[:] = states[:, -1]
        self.qpos[:] = self.state[:, self._qpos_cols]
        self.qvel[:] = self.state[:, self._qvel_cols]
        self.sensordata[:] = sens[:, -1]
        self.time[:] = self.state[:, 0]
        if self.record is not None:
            t0 = time.perf_counter()
            rec = control.copy()
            if self.callback is not None:
                rec[:, :, :nu] = self.callback.applied(nstep)
                rec[:, :, ud:] = 0.0
            self.record.extend(rec[:, s] for s in range(nstep))
            self.record_s += time.perf_counter() - t0
        return states

    def step(self, torque_fn: TorqueFn, substeps: int) -> None:
        """Advance all envs by `substeps` physics steps; torques are recomputed before every one."""
        if self.callback is not None:
            raise RuntimeError("BatchedSim.step: a physics-step callback is set; use step_native")
        control = self._buffers(1)[0]
        kept = [] if self.keep_substeps else None
        for _ in range(substeps):
            self.ctrl[:] = torque_fn(self.qpos, self.qvel)
            control[:, 0, :self.model.nu] = self.ctrl
            states = self._rollout_steps(control, 1)
            if kept is not None:
                kept.append(states[:, 0].copy())
        if kept is not None:
            self.substep_states = np.stack(kept, axis=1)
        self.actuator_force[:] = np.where(self._ctrl_limited, np.clip(self.ctrl, self._ctrl_lo, self._ctrl_hi), self.ctrl)
        self._check_divergence(substeps)

    def step_native(self, ctrl: np.ndarray, substeps: int) -> None:
        """Advance all envs by `substeps` physics steps with a fixed `ctrl` (N, nu), or one per physics step
        (N, substeps, nu), for actuators that MuJoCo evaluates itself every physics step (position servos, a
        `StepCallback`); `actuator_force` holds the applied forces."""
        control = self._buffers(substeps)[0]
        if ctrl.ndim == 3:
            self.ctrl[:] = ctrl[:, -1]
            control[:, :, :self.model.nu] = ctrl
        else:
            self.ctrl[:] = ctrl
            control[:, :, :self.model.nu] = self.ctrl[:, None]
        last_start = self.state.copy() if substeps == 1 else None
        states = self._rollout_steps(control, substeps)
        if self.keep_substeps:
            self.substep_states = states
        if self.callback is not None:
            self.actuator_force[:] = self.callback.applied(substeps)[:, -1]
        else:
            self.actuator_force[:] = self._servo_force(last_start if last_start is not None else states[:, -2])
        self._check_divergence(substeps)

    def substep_qpos_qvel(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, substeps, nq) and (N, substeps, nv) of every physics step of the last step call (`keep_substeps`)."""
        if self.substep_states is None:
            raise RuntimeError("BatchedSim.substep_qpos_qvel needs keep_substeps = True before stepping")
        return self.substep_states[:, :, self._qpos_cols], self.substep_states[:, :, self._qvel_cols]

    def set_callback(self, callback: StepCallback | None) -> None:
        """Route every env's physics steps in `step_native` to `callback` (None: plain actuators)."""
        expected = (self.num_envs, self.model.nuserdata)
        if callback is not None and callback.userdata.shape != expected:
            raise ValueError(f"callback userdata {callback.userdata.shape} != model's (num_envs, nuserdata) {expected}")
        self.callback = callback

    def scale_servos(self, env_ids: np.ndarray, scale: np.ndarray) -> None:
        """Motor strength for MuJoCo-evaluated servos: env i's gains become `scale` (n, nu) times the shared
        model's and its force range min(scale, 1) times (a stronger motor still saturates at the limit),
        i.e. clip(scale · τ_pd, ±limit) as for a scaled torque behind the ctrl range. Needs separate models."""
        if any(self.models[i] is self.model for i in env_ids):
            raise ValueError("scale_servos needs separate models per env (BatchedSim(separate_models=True))")
        m0 = self.model
        for k, i in enumerate(env_ids):
            m, s = self.models[i], scale[k]
            m.actuator_gainprm[:, 0] = m0.actuator_gainprm[:, 0] * s
            m.actuator_biasprm[:, :3] = m0.actuator_biasprm[:, :3] * s[:, None]
            m.actuator_forcerange[:] = m0.actuator_forcerange * np.minimum(s, 1.0)[:, None]
        self._servo_scale[env_ids] = scale
        self._servo_range_scale[env_ids] = np.minimum(scale, 1.0)

    def _servo_force(self, state: np.ndarray) -> np.ndarray:
        """Forces of fixed-gain / affine-bias actuators at `state` (N, nstate), as MuJoCo computes them."""
        m, s = self.model, self._servo_scale
        q = state[:, self._qpos_cols][:, self._act_qadr]
        qd = state[:, self._qvel_cols][:, self._act_vadr]
        force = s * (m.actuator_gainprm[:, 0] * self.ctrl + m.actuator_biasprm[:, 0] + m.actuator_biasprm[:, 1] * q
                     + m.actuator_biasprm[:, 2] * qd)
        lo, hi = m.actuator_forcerange[:, 0] * self._servo_range_scale, m.actuator_forcerange[:, 1] * self._servo_range_scale
        limited = m.actuator_forcelimited.astype(bool)
        return np.where(limited, np.clip(force, lo, hi), force)

    def replay(self, initial_state: np.ndarray, initial_warmstart: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """Bare physics: roll every env out from `initial_state` through `controls` (T, N, nu + 6 nbody + nuserdata) in one
        call (the physics limit of the benchmark). Returns the final states; the batch state is unchanged."""
        control = np.ascontiguousarray(np.swapaxes(controls, 0, 1))
        T = control.shape[1]
        states = np.zeros((self.num_envs, T, self.nstate))
        sens = np.zeros((self.num_envs, T, self.model.nsensordata))
        self._rollout.rollout(self.models, self._scratch, initial_state, control, control_spec=CONTROL_SPEC,
                              skip_checks=True, nstep=T, initial_warmstart=initial_warmstart, state=states,
                              sensordata=sens)
        return states[:, -1].copy()

    def _check_divergence(self, substeps: int) -> None:
        self._expected_time += substeps * self.model.opt.timestep
        # MuJoCo answers a bad qacc/qpos/qvel (mjWARN_BADQACC, ...) by resetting that MjData, which sets
        # its time back to 0: a clock behind ours marks the env as diverged (cheaper than reading warnings).
        reset_by_mujoco = self.time < self._expected_time - 0.5 * self.model.opt.timestep
        self.diverged |= reset_by_mujoco | ~(np.isfinite(self.qpos).all(axis=1) & np.isfinite(self.qvel).all(axis=1))

    # ------------------------------------------------------------------ state access
    def gather(self) -> None:
        """Read every env's MjData into the batch arrays (at construction, or after editing `datas`)."""
        for i, (m, d) in enumerate(zip(self.models, self.datas)):
            self._read_data(i, m, d)

    def _read_data(self, i: int, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        mujoco.mj_getState(m, d, self.state[i], STATE_SPEC)
        self.qpos[i] = d.qpos
        self.qvel[i] = d.qvel
        self.sensordata[i] = d.sensordata
        self.warmstart[i] = d.qacc_warmstart
        self.xfrc[i] = d.xfrc_applied
        self.actuator_force[i] = d.actuator_force
        self.time[i] = self._expected_time[i] = d.time

    def sync(self, env_ids: np.ndarray | list[int] | None = None) -> None:
        """Write the batch state of `env_ids` (default all) into their MjData and run mj_forward (rendering,
        inspection): afterwards `datas[i]` shows env i as it is now."""
        ids = range(self.num_envs) if env_ids is None else env_ids
        for i in ids:
            m, d = self.models[i], self.datas[i]
            mujoco.mj_setState(m, d, self.state[i], STATE_SPEC)
            d.ctrl[:] = self.ctrl[i]
            d.xfrc_applied[:] = self.xfrc[i]
            d.qacc_warmstart[:] = self.warmstart[i]
            mujoco.mj_forward(m, d)

    def set_state(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Reset the given envs to (qpos, qvel) rows: clears their MjData and recomputes derived quantities."""
        for k, i in enumerate(env_ids):
            m, d = self.models[i], self.datas[i]
            mujoco.mj_resetData(m, d)
            d.qpos[:] = qpos[k]
            d.qvel[:] = qvel[k]
            mujoco.mj_forward(m, d)
            self._read_data(i, m, d)
        self.diverged[env_ids] = False

    def set_body_force(self, body_id: int, force: np.ndarray) -> None:
        """Apply a world-frame force (N, 3) at the CoM of `body_id` in every env (persists until changed)."""
        self.xfrc[:, body_id, :3] = force

    def close(self) -> None:
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None

    def __del__(self) -> None:
        self.close()
