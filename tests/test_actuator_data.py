"""Actuator-data collection (hardware proxy → log), segment-aware fitting, and the scripts around it."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.sysid.actuator_logs import CollectConfig, collect, parse_proxy, save_log
from legged_lbc.actuators import ActuatorConfig, make_actuator
from legged_lbc.actuators.network import (fit_actuator_net, fit_pd_baseline, load_actuator_net, load_log,
                                          make_split, predict_torque, segment_valid, validate_log)
from legged_lbc.config import ConfigError

NUM_ENVS, SECONDS = 4, 3.0


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO_ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny nets: one thread is fastest, and far faster than two on a busy machine."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def sea_run(anymal):
    cfg = CollectConfig(num_envs=NUM_ENVS, minutes=NUM_ENVS * SECONDS / 60.0, seed=3, episode_s=(1.0, 2.0),
                        num_threads=1)
    return collect(cfg, "sea", progress=False, robot=anymal)


def _segment_rows(log: dict, seg_id: int) -> np.ndarray:
    return np.flatnonzero(log["segment"] == seg_id)


def test_collected_log_is_valid(sea_run, tmp_path):
    log, stats = sea_run.log, sea_run.stats
    steps = int(np.ceil(SECONDS / 0.005))
    t = steps * NUM_ENVS
    assert float(log["dt"]) == pytest.approx(0.005)
    for k in ("q_target", "q", "qd", "tau"):
        assert log[k].shape == (t, 12) and np.isfinite(log[k]).all(), k
    assert log["foot_contact"].shape == (t, 4) and log["foot_contact"].dtype == bool
    seg = log["segment"]
    assert seg.shape == (t,) and seg.dtype == np.int64 and seg[0] == 0
    assert set(np.diff(seg)) <= {0, 1}, "segment ids must be consecutive in row order"
    assert seg.max() + 1 == stats["segments"] > NUM_ENVS, "episodes of 1–2 s must have reset within 3 s"
    starts = np.flatnonzero(np.diff(seg)) + 1
    env_starts = np.arange(1, NUM_ENVS) * steps
    assert set(env_starts) <= set(starts), "each env's block starts a new segment"
    assert np.abs(log["tau"]).max() <= 80.0 + 1e-9 and np.std(log["tau"]) > 1.0
    assert stats["samples"] == t * 12 and stats["samples_per_s"] > 0
    path = save_log(tmp_path / "log.npz", log)
    back = load_log(path)
    data = validate_log(back)
    np.testing.assert_array_equal(data["segment"], seg)
    np.testing.assert_array_equal(back["tau"], log["tau"])


def test_logged_torque_is_what_the_proxy_computes(sea_run, anymal):
    """Replaying the logged inputs through a fresh proxy reproduces the logged torque (tau[t] ↔ inputs[t])."""
    log = sea_run.log
    kp, kd = np.full(12, anymal.cfg.kp), np.full(12, anymal.cfg.kd)
    for seg_id in (0, int(log["segment"].max())):
        rows = _segment_rows(log, seg_id)[:80]
        act = make_actuator(ActuatorConfig("sea"), 1, 12, float(log["dt"]), kp, kd, anymal.effort_limit)
        act.reset(np.array([0]))
        replay = np.stack([act.compute_torque(log["q_target"][r][None], log["q"][r][None], log["qd"][r][None])[0]
                           for r in rows])
        np.testing.assert_allclose(replay, log["tau"][rows], rtol=0, atol=1e-9)


def test_feet_make_and_break_contact(sea_run):
    contact = sea_run.log["foot_contact"]
    seg = sea_run.log["segment"]
    same = seg[1:] == seg[:-1]
    changes = (contact[1:] != contact[:-1]) & same[:, None]
    assert changes.sum(axis=0).min() >= 4, f"every foot should touch down and lift off: {changes.sum(axis=0)}"
    assert 0.05 < contact.mean() < 0.95
    assert sea_run.stats["pushes"] > 0


def test_fit_on_collected_log_beats_pd(sea_run):
    log = sea_run.log
    data = validate_log(log)
    split = make_split(len(log["tau"]), max(data["lags"]), segment=log["segment"], seed=1)
    _, metrics = fit_actuator_net(log, epochs=25, split=split, seed=1)
    _, _, pd_rmse = fit_pd_baseline(log, split)
    assert metrics["val_rmse_nm"] < 0.7 * pd_rmse, (metrics["val_rmse_nm"], pd_rmse)


def test_split_and_fit_never_cross_segments():
    seg = np.repeat(np.arange(6), [50, 3, 80, 40, 2, 60])
    max_lag = 4
    ok = segment_valid(seg, max_lag)
    assert not ok[:4].any() and ok[4] and not ok[50:53].any() and not ok[53:57].any() and ok[57]
    split = make_split(len(seg), max_lag, segment=seg, seed=2)
    for t in np.concatenate([split.train, split.val]):
        assert seg[t - max_lag] == seg[t]
    rng = np.random.default_rng(0)
    log = {k: rng.normal(size=(len(seg), 2)) for k in ("q_target", "q", "qd", "tau")}
    log["dt"] = np.array(0.005)
    naive = make_split(len(seg), 4, seed=2)  # a caller's split that ignores the segments
    _, with_seg = fit_actuator_net({**log, "segment": seg}, epochs=1, split=naive)
    _, without = fit_actuator_net(log, epochs=1, split=naive)
    assert with_seg["num_train"] + with_seg["num_val"] < without["num_train"] + without["num_val"]
    with pytest.raises(ValueError, match="'segment' must be"):
        validate_log({**log, "segment": seg[:-1]})
    with pytest.raises(ValueError, match="'segment' must hold integers"):
        validate_log({**log, "segment": seg.astype(float)})


def test_make_actuator_net_round_trips_train_actuator_output(sea_run, anymal, tmp_path):
    save_log(tmp_path / "log.npz", sea_run.log)
    out = tmp_path / "net.pt"
    rc = _script("train_actuator").main(["--log", str(tmp_path / "log.npz"), "--out", str(out), "--epochs", "2",
                                         "--json", str(tmp_path / "m.json")])
    assert rc == 0 and json.loads((tmp_path / "m.json").read_text())["val_rmse_nm"] > 0
    net = load_actuator_net(out)
    data = validate_log(sea_run.log, net.history_ms)
    dt, lim = data["dt"], anymal.effort_limit
    act = make_actuator(ActuatorConfig("net", str(out)), 1, 12, dt, np.full(12, anymal.cfg.kp),
                        np.full(12, anymal.cfg.kd), lim)
    rows = _segment_rows(sea_run.log, 1)[:60]
    act.reset(np.array([0]))
    online = np.stack([act.compute_torque(data["q_target"][r][None], data["q"][r][None], data["qd"][r][None])[0]
                       for r in rows])
    lag = max(data["lags"])
    offline = np.clip(predict_torque(net, data, rows[lag:]), -lim, lim)
    np.testing.assert_allclose(online[lag:], offline, atol=1e-3)


def test_collect_script_and_proxy_specs(tmp_path, capsys):
    script = _script("collect_actuator_data")
    with pytest.raises(SystemExit) as exc:
        script.main(["--help"])
    assert exc.value.code == 0 and "--proxy" in capsys.readouterr().out
    out = tmp_path / "pd.npz"
    rc = script.main(["--proxy", "pd", "--minutes", str(2 * 0.5 / 60), "--num-envs", "2", "--out", str(out),
                      "--threads", "1", "--json", str(tmp_path / "s.json")])
    assert rc == 0 and validate_log(load_log(out))["tau"].shape == (200, 12)
    assert json.loads((tmp_path / "s.json").read_text())["samples"] == 200 * 12
    assert script.main(["--proxy", "bogus", "--out", str(out)]) == 2
    assert "unknown actuator type 'bogus'" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="needs a file"):
        parse_proxy("reference_mlp")
    with pytest.raises(ConfigError, match="not found"):
        parse_proxy(f"net:{tmp_path / 'missing.pt'}")
    assert parse_proxy("sea") == ActuatorConfig("sea", "")


def test_actuator_gap_table_and_arguments(capsys):
    gap = _script("actuator_gap")
    row = {"success_rate": 1.0, "fall_rate": 0.0, "mean_lin_vel_error": 0.1, "mean_yaw_rate_error": 0.2,
           "walks": True, "actuator": "pd"}
    report = {"proxy": "sea", "episodes": 4, "seconds": 2.0,
              "results": {"pd-trained": {"own": row, "proxy": {**row, "walks": False, "fall_rate": 0.5}}}}
    table = gap.markdown_table(report)
    assert "| pd-trained | own (pd) | 100% | 0% | 0.100 | 0.200 | yes |" in table
    assert "| pd-trained | proxy (sea) | 100% | 50% |" in table and "terrain `flat`" in table
    on_steps = {**report, "terrain": "steps:height=0.05",
                "results": {"pd-trained": {"own": {**row, "mean_progress_m": 3.4}, "proxy": {**row, "mean_progress_m": 0.5}}}}
    table = gap.markdown_table(on_steps)
    assert "terrain `steps:height=0.05`" in table and "progress [m]" in table
    assert "| pd-trained | proxy (sea) | 100% | 0% | 0.100 | 0.200 | 0.50 | yes |" in table
    assert gap.main(["--proxy", "sea"]) == 2 and "--pd-policy" in capsys.readouterr().err
    assert gap.main(["--proxy", "sea", "--train"]) == 2 and "--actuator-net" in capsys.readouterr().err
