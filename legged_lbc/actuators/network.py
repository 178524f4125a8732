"""Learned actuator model (Hwangbo et al. 2019): joint history → joint torque, fitted to logged drive data.

Log format (`.npz`, e.g. from `scripts/collect_actuator_data.py` or the real robot):

    dt        scalar float   sampling period [s] (the net's history offsets must be multiples of it)
    q_target  (T, J) float   joint target sent to the drive at sample t [rad]
    q         (T, J) float   measured joint position at sample t [rad]
    qd        (T, J) float   measured joint velocity at sample t [rad/s]
    tau       (T, J) float   joint torque at sample t [N·m] (the drive's output / joint torque sensor)
    segment   (T,)   int     optional: recording-segment id of sample t. A log that concatenates several
                             recordings (envs, episodes, sessions) marks where each starts: a new segment
                             begins wherever the id changes. History windows never reach across a segment
                             start (such samples are not used), and without the key the log is one recording.

All joints share one net (samples are pooled over joints). Net input, feature-major: position error
q_target − q at each history offset, then joint velocity at each offset (default offsets 0, 10, 20 ms);
two softsign hidden layers of 32; one output, the torque. Input and output normalization are buffers
of the module, so a saved net is self-contained.

The train/validation split is by contiguous time blocks (`make_split`), not random samples: torques a few
ms apart are nearly identical, so a random split would leak. Training samples within one history window
of a validation block are dropped too, and so are samples whose history window would cross a segment start.
`fit_pd_baseline` fits the ideal PD model on the same split.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from legged_lbc.actuators.fused_mlp import FusedSoftsignMLP
from legged_lbc.actuators.history import JointHistory
from legged_lbc.files import write_atomic

LOG_KEYS = ("q_target", "q", "qd", "tau")
FORMAT = "legged_lbc.actuator_net"
DT_TOLERANCE = 1e-3
"""Relative tolerance (in steps) for an offset to count as a multiple of dt."""


def history_steps(history_ms: tuple[float, ...] | list[float], dt: float) -> list[int]:
    """Offsets in samples; ValueError when an offset is not a multiple of dt."""
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"log dt must be a positive number of seconds, got {dt}")
    steps = []
    for ms in history_ms:
        if ms < 0:
            raise ValueError(f"history offsets must be >= 0 ms, got {ms}")
        k = ms * 1e-3 / dt
        if abs(k - round(k)) > DT_TOLERANCE:
            raise ValueError(f"log dt = {dt * 1e3:g} ms cannot serve history offset {ms:g} ms "
                             f"({k:.3f} samples, not an integer); use offsets that are multiples of dt")
        steps.append(int(round(k)))
    return steps


def load_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a `.npz` log into a dict (no pickles)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"actuator log {path} not found")
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def validate_log(log: dict, history_ms: tuple[float, ...] | list[float] = (0.0, 10.0, 20.0)) -> dict:
    """Check keys, shapes, lengths, NaNs and dt; return {dt: float, key: (T, J) float64, lags: [int]}."""
    missing = [k for k in ("dt",) + LOG_KEYS if k not in log]
    if missing:
        raise ValueError(f"actuator log is missing key(s) {missing}; expected dt, q_target, q, qd, tau")
    out: dict = {}
    for k in LOG_KEYS:
        a = np.asarray(log[k], dtype=np.float64)
        if a.ndim == 1:
            a = a[:, None]
        if a.ndim != 2:
            raise ValueError(f"actuator log '{k}' must be (T, J), got shape {a.shape}")
        out[k] = a
    shapes = {k: out[k].shape for k in LOG_KEYS}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"actuator log arrays have mismatched lengths/shapes {shapes}; all must be (T, J)")
    for k in LOG_KEYS:
        bad = ~np.isfinite(out[k])
        if bad.any():
            t, j = np.argwhere(bad)[0]
            raise ValueError(f"actuator log '{k}' has {int(bad.sum())} NaN/inf value(s), first at t={t}, joint {j}")
    dt = np.asarray(log["dt"], dtype=np.float64)
    if dt.size != 1:
        raise ValueError(f"actuator log 'dt' must be a scalar, got shape {dt.shape}")
    out["dt"] = float(dt.reshape(()))
    out["lags"] = history_steps(history_ms, out["dt"])
    num_steps = out["tau"].shape[0]
    if "segment" in log:
        seg = np.asarray(log["segment"])
        if seg.shape != (num_steps,):
            raise ValueError(f"actuator log 'segment' must be (T,) = ({num_steps},), got shape {seg.shape}")
        if not (np.issubdtype(seg.dtype, np.integer) or np.issubdtype(seg.dtype, np.bool_)):
            raise ValueError(f"actuator log 'segment' must hold integers (segment ids), got dtype {seg.dtype}")
        out["segment"] = seg.astype(np.int64)
        usable = int(segment_valid(out["segment"], max(out["lags"])).sum())
        if usable < 20:
            raise ValueError(f"actuator log has {usable} samples whose history {list(history_ms)} ms stays "
                             f"within one segment; too few (segments too short?)")
    elif num_steps < max(out["lags"]) + 20:
        raise ValueError(f"actuator log has {num_steps} samples; too few for history {list(history_ms)} ms")
    return out


def segment_valid(segment: np.ndarray | None, max_lag: int, num_steps: int | None = None) -> np.ndarray:
    """(T,) bool: sample t has a full history window [t − max_lag, t] inside one segment.

    A segment starts at t = 0 and wherever `segment[t] != segment[t − 1]`. Without segments
    (`segment` None, `num_steps` given) this is simply t >= max_lag.
    """
    if segment is None:
        if num_steps is None:
            raise ValueError("segment_valid needs num_steps when segment is None")
        return np.arange(num_steps) >= max_lag
    segment = np.asarray(segment)
    idx = np.arange(segment.shape[0])
    is_start = np.ones(segment.shape[0], dtype=bool)
    is_start[1:] = segment[1:] != segment[:-1]
    start = np.maximum.accumulate(np.where(is_start, idx, 0))
    return idx - start >= max_lag


@dataclass
class TimeSplit:
    """Sample times (row indices into the log) used for training and validation."""

    train: np.ndarray
    val: np.ndarray


def make_split(num_steps: int, max_lag: int, val_fraction: float = 0.1, num_val_blocks: int = 1,
               seed: int = 0, segment: np.ndarray | None = None) -> TimeSplit:
    """Split times [max_lag, num_steps) into contiguous blocks; `num_val_blocks` of them validate.

    With `segment` (T,), only times whose history window stays inside one segment are used.
    """
    if not 0 < val_fraction < 1:
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
    times = np.flatnonzero(segment_valid(segment, max_lag, num_steps))
    num_blocks = max(2, int(round(num_val_blocks / val_fraction)))
    blocks = np.array_split(times, num_blocks)
    rng = np.random.default_rng(seed)
    val_ids = np.sort(rng.choice(num_blocks, size=num_val_blocks, replace=False))
    val = np.concatenate([blocks[i] for i in val_ids])
    guard = np.zeros(num_steps, dtype=bool)
    for i in val_ids:
        guard[max(0, blocks[i][0] - max_lag - 1):blocks[i][-1] + max_lag + 2] = True
    train = times[~guard[times]]
    return TimeSplit(train=train, val=val)


def make_features(log: dict, lags: list[int], times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows (time, joint) → features (N, 2 K) float32 [err at lags…, vel at lags…] and torques (N,)."""
    err = log["q_target"] - log["q"]
    vel = log["qd"]
    feats = [err[times - lag] for lag in lags] + [vel[times - lag] for lag in lags]
    x = np.stack(feats, axis=-1).reshape(-1, 2 * len(lags)).astype(np.float32)
    return x, log["tau"][times].reshape(-1).astype(np.float32)


class ActuatorNet(nn.Module):
    """Per-joint softsign MLP: [err(t − o_k)…, vel(t − o_k)…] → torque, with stored normalization."""

    def __init__(self, history_ms: tuple[float, ...] | list[float] = (0.0, 10.0, 20.0),
                 hidden: tuple[int, ...] | list[int] = (32, 32)) -> None:
        super().__init__()
        self.history_ms = tuple(float(h) for h in history_ms)
        self.hidden = tuple(int(h) for h in hidden)
        n_in = 2 * len(self.history_ms)
        layers: list[nn.Module] = []
        for width in self.hidden:
            layers += [nn.Linear(n_in, width), nn.Softsign()]
            n_in = width
        layers.append(nn.Linear(n_in, 1))
        self.mlp = nn.Sequential(*layers)
        self.register_buffer("in_mean", torch.zeros(2 * len(self.history_ms)))
        self.register_buffer("in_std", torch.ones(2 * len(self.history_ms)))
        self.register_buffer("out_mean", torch.zeros(1))
        self.register_buffer("out_std", torch.ones(1))

    def set_normalization(self, x: torch.Tensor, y: torch.Tensor) -> None:
        """Set input/output scaling from training data."""
        self.in_mean.copy_(x.mean(0))
        self.in_std.copy_(x.std(0).clamp_min(1e-6))
        self.out_mean.copy_(y.mean().reshape(1))
        self.out_std.copy_(y.std().clamp_min(1e-6).reshape(1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, 2K) → torque (N,) [N·m]."""
        z = self.mlp((x - self.in_mean) / self.in_std)
        return z.squeeze(-1) * self.out_std + self.out_mean

    def fused(self, num_rows: int) -> FusedSoftsignMLP:
        """Inference copy with the normalization folded into the first and last layers."""
        linears = [m for m in self.mlp if isinstance(m, nn.Linear)]
        ws = [m.weight.detach().clone() for m in linears]
        bs = [m.bias.detach().clone() for m in linears]
        scale = 1.0 / self.in_std
        bs[0] = bs[0] - ws[0] @ (self.in_mean * scale)
        ws[0] = ws[0] * scale
        bs[-1] = bs[-1] * self.out_std + self.out_mean
        ws[-1] = ws[-1] * self.out_std
        return FusedSoftsignMLP(ws, bs, num_rows)


class NetActuator:
    """ActuatorNet as an Actuator: a per-env history at the physics rate, one batched forward per step."""

    def __init__(self, net: ActuatorNet, num_envs: int, num_joints: int, dt: float,
                 effort_limit: np.ndarray | float | None = None, interpolate: bool = False) -> None:
        """Offsets not a multiple of dt raise unless `interpolate` (then linear interpolation is used)."""
        if not interpolate:
            history_steps(net.history_ms, dt)
        self.num_envs, self.num_joints = num_envs, num_joints
        self.history = JointHistory(num_envs, num_joints, 2, dt, [ms * 1e-3 for ms in net.history_ms])
        self.mlp = net.fused(num_envs * num_joints)
        self._sample = np.empty((num_envs, num_joints, 2), dtype=np.float32)
        self.effort_limit = None if effort_limit is None else np.asarray(effort_limit, dtype=np.float64)

    def reset(self, env_ids: np.ndarray) -> None:
        """Refill these envs' history with their next sample."""
        self.history.reset(env_ids)

    def compute_torque(self, q_target: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Push (err, vel), evaluate the net for all envs × joints."""
        np.subtract(q_target, q, out=self._sample[..., 0])
        self._sample[..., 1] = qd
        self.history.push(self._sample)
        tau = self.mlp(torch.from_numpy(self.history.read())).numpy()
        tau = tau.reshape(self.num_envs, self.num_joints).astype(np.float64)
        if self.effort_limit is not None:
            np.clip(tau, -self.effort_limit, self.effort_limit, out=tau)
        return tau


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2)))


def predict_torque(net: ActuatorNet, log: dict, times: np.ndarray) -> np.ndarray:
    """Net torque (len(times), J) at the given sample times of a validated log."""
    x, _ = make_features(log, log["lags"], np.asarray(times))
    with torch.inference_mode():
        return net(torch.from_numpy(x)).numpy().reshape(len(times), -1)


def fit_actuator_net(log: dict, history_ms: tuple[float, ...] | list[float] = (0.0, 10.0, 20.0),
                     dt: float | None = None, epochs: int = 100, split: TimeSplit | None = None,
                     hidden: tuple[int, ...] = (32, 32), lr: float = 1e-2, batch_size: int = 512,
                     seed: int = 0, verbose: bool = False) -> tuple[ActuatorNet, dict]:
    """Fit an ActuatorNet to a log (Adam, MSE, cosine-decayed lr); metrics include `val_rmse_nm`.

    `dt` defaults to log["dt"]; if given it must agree with it. `split` defaults to `make_split`.
    """
    data = validate_log(log, history_ms)
    if dt is not None and abs(dt - data["dt"]) > 1e-9 + 1e-6 * data["dt"]:
        raise ValueError(f"dt = {dt} s disagrees with the log's dt = {data['dt']} s")
    lags = data["lags"]
    num_steps = data["tau"].shape[0]
    segment = data.get("segment")
    if split is None:
        split = make_split(num_steps, max(lags), seed=seed, segment=segment)
    elif segment is not None:  # a caller's split may not know the segments: drop windows across them
        ok = segment_valid(segment, max(lags))
        split = TimeSplit(train=split.train[ok[split.train]], val=split.val[ok[split.val]])
    x_tr, y_tr = make_features(data, lags, split.train)
    x_va, y_va = make_features(data, lags, split.val)
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    net = ActuatorNet(history_ms, hidden)
    x_tr_t, y_tr_t = torch.from_numpy(x_tr), torch.from_numpy(y_tr)
    net.set_normalization(x_tr_t, y_tr_t)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    steps_per_epoch = max(1, len(y_tr) // batch_size)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs * steps_per_epoch),
                                                       eta_min=lr * 0.02)
    y_norm = (y_tr_t - net.out_mean) / net.out_std
    start = time.perf_counter()
    for epoch in range(epochs):
        perm = torch.randperm(len(y_tr), generator=gen)
        for i in range(steps_per_epoch):
            idx = perm[i * batch_size:(i + 1) * batch_size]
            z = net.mlp((x_tr_t[idx] - net.in_mean) / net.in_std).squeeze(-1)
            loss = torch.mean((z - y_norm[idx]) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
        if verbose and (epoch % max(1, epochs // 10) == 0 or epoch == epochs - 1):
            print(f"epoch {epoch + 1}/{epochs}  train loss (normalized) {loss.item():.5f}")
    net.eval()
    with torch.inference_mode():
        pred_tr = net(x_tr_t).numpy()
        pred_va = net(torch.from_numpy(x_va)).numpy()
    metrics = {
        "val_rmse_nm": _rmse(pred_va, y_va), "train_rmse_nm": _rmse(pred_tr, y_tr),
        "val_tau_std_nm": float(np.std(y_va)), "num_train": int(len(y_tr)), "num_val": int(len(y_va)),
        "epochs": int(epochs), "history_ms": list(net.history_ms), "dt": data["dt"],
        "fit_seconds": time.perf_counter() - start,
    }
    return net, metrics


def fit_pd_baseline(log: dict, split: TimeSplit) -> tuple[float, float, float]:
    """Least-squares ideal PD tau ≈ kp (q* − q) − kd q̇ on split.train; return (kp, kd, val RMSE [N·m])."""
    data = validate_log(log, (0.0,))
    err = data["q_target"] - data["q"]
    a_tr = np.stack([err[split.train].ravel(), -data["qd"][split.train].ravel()], axis=1)
    (kp, kd), *_ = np.linalg.lstsq(a_tr, data["tau"][split.train].ravel(), rcond=None)
    pred = kp * err[split.val] - kd * data["qd"][split.val]
    return float(kp), float(kd), _rmse(pred, data["tau"][split.val])


def save_actuator_net(path: str | Path, net: ActuatorNet) -> None:
    """Write the net atomically."""
    payload = {"format": FORMAT, "version": 1, "history_ms": list(net.history_ms), "hidden": list(net.hidden),
               "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()}}
    write_atomic(path, lambda f: torch.save(payload, f))


def load_actuator_net(path: str | Path) -> ActuatorNet:
    """Read a net written by save_actuator_net (torch.load with weights_only=True: no code runs)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"actuator net file {path} not found (write one with scripts/train_actuator.py)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure here means an unreadable file
        raise ValueError(f"actuator net file {path} is corrupt or not a torch file: {exc}") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path} is not an actuator net saved by save_actuator_net (format '{FORMAT}')")
    try:
        net = ActuatorNet(payload["history_ms"], payload["hidden"])
        net.load_state_dict(payload["state_dict"])
    except (KeyError, RuntimeError, TypeError) as exc:
        raise ValueError(f"actuator net file {path} has an unexpected layout: {exc}") from None
    return net.eval()
