"""Actuator models: SEA, reference nets, the fitted actuator net and its training script."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.actuators import ActuatorConfig, PDActuator, SEAActuator, SEAConfig, make_actuator
from legged_lbc.actuators.network import (NetActuator, fit_actuator_net, fit_pd_baseline, load_actuator_net,
                                          make_split, predict_torque, save_actuator_net, validate_log)
from legged_lbc.config import ConfigError

from actuator_rig import record_log

torch.set_num_threads(1)
REF = REPO_ROOT.parent / "shared" / "reference" / "actuators"
MLP_FILE, LSTM_FILE = REF / "anymal_c_sea_mlp.txt", REF / "anydrive_v3_lstm.pt"
needs_mlp = pytest.mark.skipif(not MLP_FILE.is_file(), reason=f"reference MLP not found at {MLP_FILE}")
needs_lstm = pytest.mark.skipif(not LSTM_FILE.is_file(), reason=f"reference LSTM not found at {LSTM_FILE}")


class DelayedPD:
    """Ground truth with dynamics: PD (kp 60, kd 1.5) whose torque arrives one physics step late."""

    def __init__(self) -> None:
        self.pd, self.prev = PDActuator(60.0, 1.5, 1e9), None

    def reset(self, env_ids: np.ndarray) -> None:
        self.prev = None

    def compute_torque(self, q_target, q, qd):
        tau = self.pd.compute_torque(q_target, q, qd)
        out, self.prev = (tau if self.prev is None else self.prev), tau
        return out


def steady(act, err: float, vel: float, steps: int = 20, shape=(1, 1)) -> np.ndarray:
    for _ in range(steps):
        tau = act.compute_torque(np.full(shape, err), np.zeros(shape), np.full(shape, vel))
    return tau


# ---------------------------------------------------------------- reference nets

@needs_mlp
@pytest.mark.parametrize("dt", [0.0025, 0.005])
def test_reference_mlp_sanity_figures(dt):
    from legged_lbc.actuators.reference import load_reference_mlp

    act = load_reference_mlp(MLP_FILE, 1, 1, dt)
    assert steady(act, 0.1, 0.0)[0, 0] == pytest.approx(8.5, abs=0.2)
    assert steady(act, 0.2, 0.0)[0, 0] == pytest.approx(17.2, abs=0.2)
    assert steady(act, 0.0, 1.0)[0, 0] == pytest.approx(-4.7, abs=0.2)


@needs_mlp
def test_reference_mlp_history_interpolation_is_exact_for_ramps():
    """At dt = 5 ms the 7.5 ms sample is interpolated; for linear signals it equals the 2.5 ms upstream sample."""
    from legged_lbc.actuators.reference import load_reference_mlp

    outs = {}
    for dt in (0.0025, 0.005):
        act = load_reference_mlp(MLP_FILE, 1, 2, dt)
        act.reset(np.array([0]))
        for i in range(int(round(0.1 / dt)) + 1):
            t = i * dt
            tau = act.compute_torque(np.array([[0.5 * t, -0.3 * t]]), np.zeros((1, 2)), np.array([[20 * t, 5 * t]]))
        outs[dt] = tau
    np.testing.assert_allclose(outs[0.005], outs[0.0025], atol=1e-4)


@needs_mlp
def test_reference_mlp_wrong_size_names_layout(tmp_path):
    from legged_lbc.actuators.reference import load_reference_mlp

    numbers = MLP_FILE.read_text().strip().split(",")[:-1]
    bad = tmp_path / "short.txt"
    bad.write_text(",".join(numbers))
    with pytest.raises(ConfigError, match=r"1312 numbers, expected 1313.*column-major"):
        load_reference_mlp(bad)
    bad.write_text("1.0, abc")
    with pytest.raises(ConfigError, match="non-number"):
        load_reference_mlp(bad)


@needs_lstm
def test_reference_lstm_runs_and_resets_only_reset_envs():
    from legged_lbc.actuators.reference import ReferenceLSTMActuator, load_reference_lstm

    envs, joints = 4, 3
    fused = load_reference_lstm(LSTM_FILE, envs, joints, effort_limit=80.0)
    # The same module, stepped by calling the TorchScript itself.
    scripted = ReferenceLSTMActuator(fused.net, envs, joints, 80.0, fused=False)
    assert fused.kernel is not None and scripted.kernel is None
    rng = np.random.default_rng(0)
    for _ in range(5):
        qt, q, qd = rng.normal(0, 0.2, (envs, joints)), rng.normal(0, 0.2, (envs, joints)), rng.normal(0, 2, (envs, joints))
        tau_f, tau_s = fused.compute_torque(qt, q, qd), scripted.compute_torque(qt, q, qd)
        np.testing.assert_allclose(tau_f, tau_s, atol=1e-3)
        assert tau_f.shape == (envs, joints) and np.all(np.abs(tau_f) <= 80.0)
    for act in (fused, scripted):
        h0, c0 = act.hidden_state()
        assert np.abs(h0).max() > 0 and h0.shape == (2, envs * joints, 8)
        act.reset(np.array([1, 3]))
        h1, c1 = act.hidden_state()
        rows = np.arange(envs * joints).reshape(envs, joints)
        reset_rows, kept = rows[[1, 3]].ravel(), rows[[0, 2]].ravel()
        assert np.all(h1[:, reset_rows] == 0) and np.all(c1[:, reset_rows] == 0)
        np.testing.assert_array_equal(h1[:, kept], h0[:, kept])
        np.testing.assert_array_equal(c1[:, kept], c0[:, kept])


@needs_lstm
@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # torch.jit.save/script in torch 2.13
def test_reference_lstm_bad_file_names_layout(tmp_path):
    from legged_lbc.actuators.reference import load_reference_lstm

    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not torchscript")
    with pytest.raises(ConfigError, match=r"x \(N, 1, 2\).*h and c \(2, N, 8\)"):
        load_reference_lstm(bad)
    wrong = tmp_path / "linear.pt"
    torch.jit.save(torch.jit.script(torch.nn.Linear(2, 1)), str(wrong))  # TorchScript, wrong signature
    with pytest.raises(ConfigError, match=r"failed a probe call.*x \(N, 1, 2\)"):
        load_reference_lstm(wrong)


# ---------------------------------------------------------------- fitting

@pytest.fixture(scope="module")
def pd_log():
    return record_log(PDActuator(60.0, 1.5, 1e9), 4000, 2, 0.005, seed=1)


def test_fit_pure_pd_is_near_exact(pd_log):
    split = make_split(4000, 2)
    net, metrics = fit_actuator_net(pd_log, (0, 5, 10), epochs=60, split=split)
    kp, kd, pd_rmse = fit_pd_baseline(pd_log, split)
    assert kp == pytest.approx(60.0, rel=1e-6) and kd == pytest.approx(1.5, rel=1e-6) and pd_rmse < 1e-9
    assert metrics["val_rmse_nm"] < 0.02 * metrics["val_tau_std_nm"], metrics


@pytest.mark.parametrize("truth, history_ms", [("delayed_pd", (0, 5, 10)), ("sea", (0, 10, 20))])
def test_fit_captures_dynamics_that_pd_cannot(truth, history_ms):
    dt = 0.005
    act = DelayedPD() if truth == "delayed_pd" else SEAActuator(1, 2, dt, 60.0, 1.5, 80.0, SEAConfig(kp=None, kd=None))
    log = record_log(act, 4000, 2, dt, seed=2)
    split = make_split(4000, int(round(max(history_ms) * 1e-3 / dt)))
    _, metrics = fit_actuator_net(log, history_ms, epochs=60, split=split)
    _, _, pd_rmse = fit_pd_baseline(log, split)
    assert pd_rmse > 0.3, "the truth should not be an ideal PD"
    assert metrics["val_rmse_nm"] < 0.25 * pd_rmse, (metrics["val_rmse_nm"], pd_rmse)


def test_split_is_contiguous_blocks_with_guard():
    split = make_split(1000, 4, val_fraction=0.1, seed=3)
    assert len(split.val) == pytest.approx(100, abs=1) and np.all(np.diff(split.val) == 1)
    assert np.intersect1d(split.train, split.val).size == 0
    gaps = np.abs(split.train[:, None] - split.val[None, :]).min()
    assert gaps > 4 and split.train.min() >= 4


def test_net_actuator_replays_offline_predictions_and_resets_per_env(pd_log, tmp_path):
    net, _ = fit_actuator_net(pd_log, (0, 5, 10), epochs=2)
    path = tmp_path / "net.pt"
    save_actuator_net(path, net)
    assert [p.name for p in tmp_path.iterdir()] == ["net.pt"]  # no temporary left behind
    net = load_actuator_net(path)
    data = validate_log(pd_log, net.history_ms)
    steps = 60
    act = NetActuator(net, 2, 2, 0.005)
    fresh = NetActuator(net, 2, 2, 0.005)
    out, out_fresh = [], []
    for t in range(steps):
        if t == 30:
            act.reset(np.array([0]))
        rows = [data[k][t][None].repeat(2, 0) for k in ("q_target", "q", "qd")]
        out.append(act.compute_torque(*rows))
        if t >= 30:
            out_fresh.append(fresh.compute_torque(*rows))
    out = np.array(out)
    offline = predict_torque(net, data, np.arange(2, steps))
    np.testing.assert_allclose(out[2:, 1], offline, atol=1e-4)      # env 1: never reset
    np.testing.assert_allclose(out[30:, 0], np.array(out_fresh)[:, 0], atol=1e-6)  # env 0: fresh after reset
    assert not np.allclose(out[30:33, 0], out[30:33, 1], atol=1e-3)


def test_net_actuator_rejects_unservable_dt(pd_log):
    net, _ = fit_actuator_net(pd_log, (0, 10, 20), epochs=1)
    with pytest.raises(ValueError, match="cannot serve history offset 10 ms"):
        NetActuator(net, 1, 1, 0.003)
    NetActuator(net, 1, 1, 0.003, interpolate=True)


def test_load_actuator_net_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_actuator_net(tmp_path / "missing.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="corrupt"):
        load_actuator_net(corrupt)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(ValueError, match="not an actuator net"):
        load_actuator_net(other)


@pytest.mark.parametrize("break_it, message", [
    (lambda log: log.pop("qd"), r"missing key\(s\) \['qd'\]"),
    (lambda log: log.__setitem__("tau", log["tau"][:-5]), "mismatched lengths"),
    (lambda log: log["q"].__setitem__((17, 1), np.nan), r"'q' has 1 NaN.*t=17, joint 1"),
    (lambda log: log.__setitem__("dt", np.array(0.003)), "dt = 3 ms cannot serve history offset 10 ms"),
])
def test_bad_logs_raise_naming_the_problem(pd_log, break_it, message):
    log = {k: np.array(v, copy=True) for k, v in pd_log.items()}
    break_it(log)
    with pytest.raises(ValueError, match=message):
        fit_actuator_net(log, (0, 10, 20), epochs=1)


# ---------------------------------------------------------------- SEA

def test_sea_step_lags_and_overshoots_ideal_pd():
    sea, pd = SEAActuator(1, 1, 0.005, 80.0, 2.0, 80.0), PDActuator(80.0, 2.0, 80.0)
    z = np.zeros((1, 1))
    sea.compute_torque(z, z, z)
    target = np.full((1, 1), 0.1)
    tau = np.array([sea.compute_torque(target, z, z)[0, 0] for _ in range(40)])
    ideal = pd.compute_torque(target, z, z)[0, 0]  # 8 N·m at once
    assert tau[0] == pytest.approx(0.0, abs=1e-9)  # one step of communication delay
    assert tau[1] < 0.75 * ideal                    # then a finite torque bandwidth
    assert 1.02 * ideal < tau.max() < 1.3 * ideal   # slight overshoot
    assert tau[-1] == pytest.approx(ideal, rel=0.01)


def test_sea_uses_its_own_inner_gains_unless_null():
    """The drive's firmware gains (SEAConfig kp 80, kd 2) replace the robot's PD gains; null keeps them."""
    z, target = np.zeros((1, 1)), np.full((1, 1), 0.1)
    for cfg, expected in [(SEAConfig(), 8.0), (SEAConfig(kp=None, kd=None), 20.0)]:
        sea = SEAActuator(1, 1, 0.005, 200.0, 5.0, 80.0, cfg)
        tau = [sea.compute_torque(target, z, z)[0, 0] for _ in range(60)]
        assert tau[-1] == pytest.approx(expected, rel=0.01)
    with pytest.raises(ValueError, match="kd must be >= 0 or null"):
        SEAConfig(kd=-1.0).validate()


def test_sea_respects_torque_and_torque_speed_limits():
    cfg = SEAConfig()
    for v in (0.0, 4.0, 7.2, 9.0):
        sea = SEAActuator(1, 1, 0.005, 80.0, 2.0, 200.0, cfg)
        q, peak = 0.0, -np.inf
        for _ in range(300):  # the joint is driven at speed v while the target stays far ahead
            tau = sea.compute_torque(np.full((1, 1), q + 10.0), np.full((1, 1), q), np.full((1, 1), v))
            q += v * 0.005
            peak = max(peak, tau[0, 0])
        available = cfg.peak_torque * max(0.0, 1.0 - v / cfg.max_speed)
        assert np.all(np.abs(sea.motor_torque) <= cfg.peak_torque + 1e-9)
        assert sea.motor_torque[0, 0] == pytest.approx(available, abs=1e-6)
        assert tau[0, 0] <= available + 1e-6  # steady output: what is left after friction
        assert peak <= cfg.peak_torque * 1.15  # transients stay near the current limit
    clipped = SEAActuator(1, 1, 0.005, 80.0, 2.0, 50.0)
    assert np.abs(steady(clipped, 5.0, 0.0, 40)).max() == pytest.approx(50.0)


def test_sea_closed_loop_is_stable_on_a_light_link():
    """ANYmal C's shank (≈ 0.016 kg·m² about KFE) driven explicitly at dt = 5 ms must not chatter."""
    log = record_log(SEAActuator(1, 3, 0.005, 80.0, 2.0, 80.0), 1500, 3, 0.005, seed=0,
                     inertia=(0.016, 0.016), ground_stiffness=0.0)
    assert np.abs(log["qd"]).max() < 20.0 and np.abs(log["tau"]).max() < 40.0


def test_sea_reset_is_per_env():
    a, b = SEAActuator(2, 3, 0.005, 80.0, 2.0, 80.0), SEAActuator(2, 3, 0.005, 80.0, 2.0, 80.0)
    rng = np.random.default_rng(0)
    for t in range(20):
        qt, q, qd = rng.normal(0, 0.1, (2, 3)), rng.normal(0, 0.1, (2, 3)), rng.normal(0, 1, (2, 3))
        if t == 10:
            a.reset(np.array([1]))
            b = SEAActuator(2, 3, 0.005, 80.0, 2.0, 80.0)
        ta = a.compute_torque(qt, q, qd)
        tb = b.compute_torque(qt, q, qd)
        if t == 10:
            ref_env0 = ta[0].copy()
    np.testing.assert_allclose(ta[1], tb[1], atol=1e-12)  # env 1 behaves like a fresh drive after its reset
    assert not np.allclose(ta[0], tb[0]) and np.isfinite(ref_env0).all()


# ---------------------------------------------------------------- factory and script

def test_make_actuator_dispatch(pd_log, tmp_path):
    args = (2, 12, 0.005, np.full(12, 80.0), np.full(12, 2.0), np.full(12, 80.0))
    assert isinstance(make_actuator(ActuatorConfig("sea"), *args), SEAActuator)
    net, _ = fit_actuator_net(pd_log, (0, 10, 20), epochs=1)
    save_actuator_net(tmp_path / "n.pt", net)
    act = make_actuator(ActuatorConfig("net", str(tmp_path / "n.pt")), *args)
    assert act.compute_torque(*(np.zeros((2, 12)),) * 3).shape == (2, 12)
    with pytest.raises(ConfigError, match="needs actuator.path"):
        make_actuator(ActuatorConfig("net"), *args)
    with pytest.raises(ConfigError, match="not found"):
        make_actuator(ActuatorConfig("net", str(tmp_path / "none.pt")), *args)
    if MLP_FILE.is_file():
        assert make_actuator(ActuatorConfig("reference_mlp", str(MLP_FILE)), *args).compute_torque(
            *(np.zeros((2, 12)),) * 3).shape == (2, 12)
    if LSTM_FILE.is_file():
        assert make_actuator(ActuatorConfig("reference_lstm", str(LSTM_FILE)), *args).compute_torque(
            *(np.zeros((2, 12)),) * 3).shape == (2, 12)


def test_train_actuator_script(tmp_path, capsys):
    log = record_log(SEAActuator(1, 2, 0.005, 60.0, 1.5, 80.0), 2000, 2, 0.005, seed=4)
    np.savez(tmp_path / "log.npz", **log)
    spec = importlib.util.spec_from_file_location("train_actuator", REPO_ROOT / "scripts" / "train_actuator.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out, js, png = tmp_path / "net.pt", tmp_path / "m.json", tmp_path / "fit.png"
    rc = script.main(["--log", str(tmp_path / "log.npz"), "--out", str(out), "--epochs", "3",
                      "--json", str(js), "--plot", str(png)])
    assert rc == 0 and out.is_file() and png.stat().st_size > 1000
    metrics = json.loads(js.read_text())
    assert metrics["val_rmse_nm"] > 0 and metrics["pd_baseline_rmse_nm"] > 0
    assert "val_rmse_nm" in capsys.readouterr().out
    assert load_actuator_net(out).history_ms == (0.0, 10.0, 20.0)
    bad = script.main(["--log", str(tmp_path / "log.npz"), "--out", str(out), "--history-ms", "0,7"])
    assert bad == 2 and "cannot serve history offset 7 ms" in capsys.readouterr().err


def test_native_net_matches_numpy_net_with_resets(pd_log):
    """The C evaluation of the actuator net (history ring, interpolation-free lags, fused MLP, clip) gives the
    numpy NetActuator's torques, and resets refill only the reset envs' history."""
    from legged_lbc.actuators.native_net import NativeNetActuator

    net, _ = fit_actuator_net(pd_log, (0, 10, 20), epochs=2)
    a, b = NetActuator(net, 5, 3, 0.005, 30.0), NativeNetActuator(net, 5, 3, 0.005, np.full(3, 30.0))
    rng = np.random.default_rng(0)
    for t in range(40):
        if t in (7, 23):
            ids = rng.choice(5, 2, replace=False)
            a.reset(ids)
            b.reset(ids)
        x = [rng.normal(0, s, (5, 3)) for s in (0.3, 0.3, 4.0)]
        np.testing.assert_allclose(b.compute_torque(*x), a.compute_torque(*x), atol=1e-4)
    assert np.abs(a.compute_torque(*x)).max() > 1.0
    b.close()


def test_rough_teacher_config_drives_joints_with_the_sea_fitted_net_from_any_directory(tmp_path, monkeypatch):
    from legged_lbc.config import load_config
    from legged_lbc.learning.training import TrainConfig

    monkeypatch.chdir(tmp_path)   # the config's relative export/ path is read from the repository root
    cfg = load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_rough.yaml")
    assert (cfg.env.actuator.type, cfg.env.actuator.path) == ("net", "export/anymal_c/actuators/sea_fit.pt")
    act = make_actuator(cfg.env.actuator, 1, 12, cfg.env.sim.timestep, np.full(12, 80.0), np.full(12, 2.0), np.full(12, 80.0))
    # a held 0.1 rad position error: the SEA-fitted net pushes towards the target, less stiffly than at rest
    tau = steady(act, 0.1, 0.0, shape=(1, 12))
    assert np.all(tau > 1.0) and np.all(tau < 80.0)
