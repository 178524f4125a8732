"""The actuator net evaluated inside MuJoCo's physics step: `net_callback.c` as the `mjcb_control` callback.

`NetActuator` (network.py) runs in the main thread between single-step rollout calls, so the physics threads
wait for it at every physics step. `NativeNetActuator` is the same model compiled to C and installed as
MuJoCo's control callback: the rollout threads evaluate it for their envs while they step them, and one
rollout call covers a whole policy step. The C source is compiled on first use with the system C compiler
(`$CC`, default `cc`) against the headers of the installed `mujoco` package and cached under
`$XDG_CACHE_HOME/legged_lbc` (default `~/.cache/legged_lbc`); without a compiler `make_actuator` falls back
to `NetActuator` with a warning.

Protocol with `BatchedSim`: the model has `nuserdata = USERDATA_SIZE`; each env's control vector carries
its joint targets in ctrl and `userdata = [slot + 1, env index]` (`userdata_rows`); the callback overwrites
ctrl with the torques and logs each physics step's torques in `torque_log` (`applied`).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from legged_lbc.actuators.history import offset_lags
from legged_lbc.actuators.network import ActuatorNet, history_steps
from legged_lbc.sim.batched import CALLBACK_USERDATA as USERDATA_SIZE

SOURCE = Path(__file__).with_name("net_callback.c")
_LIB: ctypes.CDLL | None = None
_INSTALLED = False


class NativeUnavailable(RuntimeError):
    """The C callback could not be built (no compiler, or it failed)."""


def _cache_dir() -> Path:
    root = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(root) / "legged_lbc"


def _cpu_flags() -> bytes:
    """This CPU's feature flags (the build uses -march=native, so the cache is per CPU type)."""
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line.encode()
    except OSError:
        pass
    return platform.processor().encode() + platform.machine().encode()


def library() -> ctypes.CDLL:
    """The compiled callback library (built once per source and MuJoCo version)."""
    global _LIB
    if _LIB is not None:
        return _LIB
    include = Path(mujoco.__file__).parent / "include"
    key = hashlib.sha1(SOURCE.read_bytes() + mujoco.__version__.encode() + _cpu_flags()).hexdigest()[:16]
    out = _cache_dir() / f"net_callback_{key}.so"
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        cc = os.environ.get("CC", "cc")
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
        os.close(fd)
        cmd = [cc, "-O3", "-march=native", "-shared", "-fPIC", "-std=gnu99", f"-I{include}", str(SOURCE), "-o", tmp, "-lm"]
        try:
            res = subprocess.run(cmd, capture_output=True, text=True)
        except OSError as exc:
            os.unlink(tmp)
            raise NativeUnavailable(f"cannot run the C compiler '{cc}' ({exc}); set $CC or install gcc") from None
        if res.returncode != 0:
            os.unlink(tmp)
            raise NativeUnavailable(f"compiling {SOURCE.name} failed ({' '.join(cmd)}):\n{res.stderr[-2000:]}")
        os.replace(tmp, out)   # atomic: concurrent builders never load a half-written file
    lib = ctypes.CDLL(str(out))
    i32p, f32p, f64p = (np.ctypeslib.ndpointer(t, flags="C_CONTIGUOUS") for t in (np.int32, np.float32, np.float64))
    lib.lbc_net_create.restype = ctypes.c_int
    lib.lbc_net_create.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, i32p, i32p, f32p, ctypes.c_int, i32p,
                                   f32p, f32p, f64p, i32p, i32p, i32p, ctypes.c_int, f64p, f64p, i32p, f64p, f64p,
                                   f64p]
    lib.lbc_net_free.argtypes = [ctypes.c_int]
    lib.lbc_net_reset.argtypes = [ctypes.c_int, i32p, ctypes.c_int]
    lib.lbc_net_eval.argtypes = [ctypes.c_int, f64p, f64p, f64p, f64p]
    _LIB = lib
    return lib


def install_callback() -> None:
    """Make `lbc_net_control` MuJoCo's (process-global) control callback; it ignores untagged data."""
    global _INSTALLED
    if not _INSTALLED:
        mujoco.set_mjcb_control(library().lbc_net_control)
        _INSTALLED = True


class NativeNetActuator:
    """An `ActuatorNet` evaluated by the physics threads; `compute_torque` evaluates the same C code directly."""

    def __init__(self, net: ActuatorNet, num_envs: int, num_joints: int, dt: float, effort_limit: np.ndarray | None,
                 max_substeps: int = 16, pd_gains: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """`pd_gains`: (kp, kd) per joint of the ideal PD that `pd_weight` blends in (a drive curriculum)."""
        lib = library()
        lags = offset_lags([ms * 1e-3 for ms in net.history_ms], dt)
        history_steps(net.history_ms, dt)   # offsets must be multiples of dt, as for NetActuator
        fused = net.fused(1)
        ws = [w.T for w in fused.wt] + [fused.w_last[None, :]]
        bs = fused.b + [np.array([fused.b_last], dtype=np.float32)]
        dims = [ws[0].shape[1]] + [w.shape[0] for w in ws]
        self.num_envs, self.num_joints, self.max_substeps = num_envs, num_joints, max_substeps
        self.scale = np.ones((num_envs, num_joints))
        """Per-env motor-strength scale applied in the physics step (the env writes it at resets)."""
        self.torque_log = np.zeros((num_envs, max_substeps, num_joints))
        self.step_count = np.zeros(num_envs, dtype=np.int32)
        self.pd_weight = np.zeros(1)
        """The ideal PD share w of the torque, (1 - w) net + w PD, read by the callback every physics step (0: off)."""
        zeros = np.zeros(num_joints)
        kp, kd = ((zeros, zeros) if pd_gains is None else
                  (np.broadcast_to(np.asarray(g, np.float64), (num_joints,)).copy() for g in pd_gains))
        self._gains = (kp, kd)
        effort = (np.zeros(num_joints) if effort_limit is None
                  else np.broadcast_to(np.asarray(effort_limit, np.float64), (num_joints,)).copy())
        self._args = (np.array([a for a, _, _ in lags], np.int32), np.array([b for _, b, _ in lags], np.int32),
                      np.array([w for _, _, w in lags], np.float32), np.array(dims, np.int32),
                      np.concatenate([np.ascontiguousarray(w, np.float32).ravel() for w in ws]),
                      np.concatenate([np.asarray(b, np.float32).ravel() for b in bs]), effort)
        self.slot = -1
        self._lib = lib
        self.bind(np.arange(num_joints), np.arange(num_joints), np.arange(num_joints))

    def bind(self, qpos_adr: np.ndarray, qvel_adr: np.ndarray, ctrl_adr: np.ndarray) -> None:
        """Where the callback finds the joints in qpos/qvel and their actuators in ctrl (resets the history)."""
        self.close()
        lag0, lag1, lagw, dims, w, b, effort = self._args
        adr = [np.ascontiguousarray(a, np.int32) for a in (qpos_adr, qvel_adr, ctrl_adr)]
        self.slot = self._lib.lbc_net_create(self.num_envs, self.num_joints, len(lag0), lag0, lag1, lagw,
                                             len(dims) - 1, dims, w, b, effort, *adr, self.max_substeps,
                                             self.scale, self.torque_log, self.step_count, *self._gains,
                                             self.pd_weight)
        if self.slot < 0:
            raise ValueError(f"native actuator net: unsupported layout (code {self.slot}; at most 64 joints, "
                             f"16 history offsets, 8 layers of width <= 128, 64 live contexts)")

    def userdata_rows(self) -> np.ndarray:
        """(num_envs, USERDATA_SIZE) tags that route each env's physics steps to this context."""
        return np.stack([np.full(self.num_envs, self.slot + 1.0), np.arange(self.num_envs, dtype=np.float64)], 1)

    def begin_step(self) -> None:
        """Start logging the torques of the next physics steps (call before each rollout)."""
        self.step_count[:] = 0

    def applied(self, substeps: int) -> np.ndarray:
        """(num_envs, substeps, num_joints) torques the callback applied since `begin_step`."""
        if substeps > self.max_substeps or (self.step_count < substeps).any():
            raise RuntimeError(f"native actuator net logged {int(self.step_count.min())} of {substeps} physics steps; "
                               f"is the model built with nuserdata={USERDATA_SIZE} and the callback installed?")
        return self.torque_log[:, :substeps]

    def reset(self, env_ids: np.ndarray) -> None:
        """Refill these envs' history with their next sample."""
        ids = np.ascontiguousarray(env_ids, np.int32)
        self._lib.lbc_net_reset(self.slot, ids, len(ids))

    def compute_torque(self, q_target: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """One physics step outside MuJoCo (no motor scale), as `NetActuator.compute_torque`."""
        tau = np.empty((self.num_envs, self.num_joints))
        args = [np.ascontiguousarray(a, np.float64) for a in (q_target, q, qd)]
        self._lib.lbc_net_eval(self.slot, *args, tau)
        return tau

    def close(self) -> None:
        if self.slot >= 0:
            self._lib.lbc_net_free(self.slot)
            self.slot = -1

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:   # interpreter shutdown
            pass
