"""Batched MuJoCo physics: N environments, each with its own MjData (and optionally its own MjModel),
stepped by a persistent thread pool. `mj_step` releases the GIL, so the threads run the physics in
parallel; everything else works on batched arrays gathered once per physics step.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import mujoco
import numpy as np
import threadpoolctl

TorqueFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
ChunkTorqueFn = Callable[[int, np.ndarray, np.ndarray], np.ndarray]
"""(chunk index, that chunk's qpos rows, qvel rows) -> its ctrl rows."""
"""(qpos (N, nq), qvel (N, nv)) → ctrl (N, nu), evaluated once per physics step for all envs."""


def default_num_threads() -> int:
    """Threads for physics: one per available core."""
    import os

    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


class BatchedSim:
    """Steps `num_envs` copies of one model; state lives in batched arrays `qpos`, `qvel`, `sensordata`."""

    def __init__(self, model: mujoco.MjModel, num_envs: int, num_threads: int | None = None,
                 separate_models: bool = False) -> None:
        self.num_envs = num_envs
        self.model = model
        self.models = [mujoco.MjModel.__copy__(model) if separate_models else model for _ in range(num_envs)]
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.num_threads = max(1, min(num_threads or default_num_threads(), num_envs))
        # BLAS worker threads spin after each call and steal the cores the physics threads need.
        threadpoolctl.threadpool_limits(1, user_api="blas")
        bounds = np.linspace(0, num_envs, self.num_threads + 1).astype(int)
        self._chunks = [range(bounds[i], bounds[i + 1]) for i in range(self.num_threads)]
        # The calling thread steps the first chunk itself; the pool steps the others.
        self._pool = ThreadPoolExecutor(self.num_threads - 1) if self.num_threads > 1 else None
        self.qpos = np.zeros((num_envs, model.nq))
        self.qvel = np.zeros((num_envs, model.nv))
        self.sensordata = np.zeros((num_envs, model.nsensordata))
        self.diverged = np.zeros(num_envs, dtype=bool)
        """Set when an env's state went non-finite or MuJoCo reset it after a bad qacc/qpos/qvel."""
        self.time = np.zeros(num_envs)
        self._expected_time = np.zeros(num_envs)
        self.ctrl = np.zeros((num_envs, model.nu))
        # Views into each MjData, made once: attribute access on MjData costs more than the copy itself.
        self._qpos_v = [d.qpos for d in self.datas]
        self._qvel_v = [d.qvel for d in self.datas]
        self._ctrl_v = [d.ctrl for d in self.datas]
        self._sens_v = [d.sensordata for d in self.datas]
        self._force_v = [d.actuator_force for d in self.datas]
        self.actuator_force = np.zeros((num_envs, model.nu))
        """Actuator forces of the last physics step (torques for the robot's joint actuators)."""
        self.record: list[np.ndarray] | None = None
        """If a list, every physics step's ctrl (N, nu) is appended (used by the physics-limit benchmark)."""
        self.gather()

    # ------------------------------------------------------------------ stepping
    def _step_chunk(self, envs: range, gather_sensors: bool) -> None:
        ctrl, qpos, qvel, models, datas = self.ctrl, self.qpos, self.qvel, self.models, self.datas
        ctrl_v, qpos_v, qvel_v = self._ctrl_v, self._qpos_v, self._qvel_v
        for i in envs:
            ctrl_v[i][:] = ctrl[i]
            mujoco.mj_step(models[i], datas[i])
            qpos[i] = qpos_v[i]
            qvel[i] = qvel_v[i]
        if gather_sensors:
            self._gather_slow(envs)

    def _gather_slow(self, envs: range) -> None:
        """Per-policy-step extras: sensor data and simulation time."""
        sens, sens_v, datas, times = self.sensordata, self._sens_v, self.datas, self.time
        for i in envs:
            sens[i] = sens_v[i]
            times[i] = datas[i].time

    def run_chunks(self, fn: Callable[[range], None]) -> None:
        """Call fn(envs) for each thread's contiguous chunk of env indices, in parallel."""
        futures = [self._pool.submit(fn, c) for c in self._chunks[1:]] if self._pool is not None else []
        fn(self._chunks[0])
        for f in futures:
            f.result()

    def step(self, torque_fn: TorqueFn, substeps: int) -> None:
        """Advance all envs by `substeps` physics steps; torques are recomputed before every one."""
        for s in range(substeps):
            self.ctrl[:] = torque_fn(self.qpos, self.qvel)
            if self.record is not None:
                self.record.append(self.ctrl.copy())
            last = s == substeps - 1
            self.run_chunks(lambda envs: self._step_chunk(envs, last))
        self.actuator_force[:] = self.ctrl
        self._check_divergence(substeps)

    @property
    def chunks(self) -> list[range]:
        """The contiguous env ranges each thread steps (chunk 0 in the calling thread)."""
        return list(self._chunks)

    def _step_chunk_actuated(self, k: int, torque_fn: ChunkTorqueFn, substeps: int,
                             record: list[np.ndarray] | None) -> None:
        envs = self._chunks[k]
        rows = slice(envs.start, envs.stop)
        qpos, qvel, models, datas = self.qpos, self.qvel, self.models, self.datas
        ctrl_v, qpos_v, qvel_v = self._ctrl_v, self._qpos_v, self._qvel_v
        for s in range(substeps):
            ctrl = torque_fn(k, qpos[rows], qvel[rows])
            self.ctrl[rows] = ctrl
            if record is not None:
                record[s][rows] = ctrl
            for j, i in enumerate(envs):
                ctrl_v[i][:] = ctrl[j]
                mujoco.mj_step(models[i], datas[i])
                qpos[i] = qpos_v[i]
                qvel[i] = qvel_v[i]
        self._gather_slow(envs)

    def step_in_chunks(self, torque_fn: ChunkTorqueFn, substeps: int) -> None:
        """Advance all envs by `substeps` physics steps, each thread evaluating `torque_fn(k, qpos, qvel)` for
        its own chunk k (rows of `chunks[k]`) before each of its physics steps: no barrier between substeps.
        `torque_fn` must only touch chunk k's state (e.g. a `ChunkedActuator` part)."""
        record = [np.empty_like(self.ctrl) for _ in range(substeps)] if self.record is not None else None
        futures = [self._pool.submit(self._step_chunk_actuated, k, torque_fn, substeps, record)
                   for k in range(1, len(self._chunks))] if self._pool is not None else []
        self._step_chunk_actuated(0, torque_fn, substeps, record)
        for f in futures:
            f.result()
        if record is not None:
            self.record.extend(record)
        self.actuator_force[:] = self.ctrl
        self._check_divergence(substeps)

    def _step_chunk_native(self, envs: range, substeps: int) -> None:
        ctrl, qpos, qvel, models, datas = self.ctrl, self.qpos, self.qvel, self.models, self.datas
        ctrl_v, qpos_v, qvel_v, force_v = self._ctrl_v, self._qpos_v, self._qvel_v, self._force_v
        for i in envs:
            ctrl_v[i][:] = ctrl[i]
        for _ in range(substeps):
            for i in envs:
                mujoco.mj_step(models[i], datas[i])
        for i in envs:
            qpos[i] = qpos_v[i]
            qvel[i] = qvel_v[i]
            self.actuator_force[i] = force_v[i]
        self._gather_slow(envs)

    def step_native(self, ctrl: np.ndarray, substeps: int) -> None:
        """Advance all envs by `substeps` physics steps with a fixed `ctrl` (N, nu), for actuators that MuJoCo
        evaluates itself every physics step (position servos); `actuator_force` holds the applied forces."""
        self.ctrl[:] = ctrl
        if self.record is not None:
            self.record.extend(self.ctrl.copy() for _ in range(substeps))
        self.run_chunks(lambda envs: self._step_chunk_native(envs, substeps))
        self._check_divergence(substeps)

    def _check_divergence(self, substeps: int) -> None:
        self._expected_time += substeps * self.model.opt.timestep
        # MuJoCo answers a bad qacc/qpos/qvel (mjWARN_BADQACC, ...) by resetting that MjData, which sets
        # its time back to 0: a clock behind ours marks the env as diverged (cheaper than reading warnings).
        reset_by_mujoco = self.time < self._expected_time - 0.5 * self.model.opt.timestep
        self.diverged |= reset_by_mujoco | ~(np.isfinite(self.qpos).all(axis=1) & np.isfinite(self.qvel).all(axis=1))

    # ------------------------------------------------------------------ state access
    def gather(self) -> None:
        """Copy every env's MjData state into the batched arrays (after resets or external edits)."""
        for i, d in enumerate(self.datas):
            self.qpos[i] = d.qpos
            self.qvel[i] = d.qvel
            self.sensordata[i] = d.sensordata
            self.actuator_force[i] = d.actuator_force
            self.time[i] = self._expected_time[i] = d.time

    def set_state(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Reset the given envs to (qpos, qvel) rows: clears their MjData and recomputes derived quantities."""
        for k, i in enumerate(env_ids):
            m, d = self.models[i], self.datas[i]
            mujoco.mj_resetData(m, d)
            d.qpos[:] = qpos[k]
            d.qvel[:] = qvel[k]
            mujoco.mj_forward(m, d)
            self.qpos[i] = d.qpos
            self.qvel[i] = d.qvel
            self.sensordata[i] = d.sensordata
            self.time[i] = self._expected_time[i] = d.time
        self.diverged[env_ids] = False

    def set_body_force(self, body_id: int, force: np.ndarray) -> None:
        """Apply a world-frame force (N, 3) at the CoM of `body_id` in every env (persists until changed)."""
        for i, d in enumerate(self.datas):
            d.xfrc_applied[body_id, :3] = force[i]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __del__(self) -> None:
        self.close()
