"""Deployment: ONNX export (student and shipped teacher) equals PyTorch with the normalizer applied once; the
metadata round-trips and holds what the runner needs; the torch-free runner reproduces the training env's
observations and joint targets over a rollout with resets; it imports no torch / MuJoCo / Pinocchio / rsl_rl;
bad files and bad readings are refused with errors that name the problem."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from dataclasses import asdict, fields

import numpy as np
import onnx
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.deploy import contract
from legged_lbc.deploy.contract import ContractError
from legged_lbc.deploy.export import ExportError, export_onnx, load_torch_policy, random_inputs, sha256_file
from legged_lbc.deploy.runner import PolicyRunner, SensorError
from legged_lbc.env import LeggedEnv
from legged_lbc.eval.evaluation import eval_env_config
from legged_lbc.mdp.ftg import TROT_PHASES
from legged_lbc.mdp.observation_terms import ObservationLayout
from legged_lbc.sim.kinematics import LegKinematics

from conftest import make_student_checkpoint  # noqa: E402

TEACHER = REPO_ROOT / "export/anymal_c/teacher_rough.pt"
SHIPPED_ONNX = REPO_ROOT / "export/anymal_c/teacher_rough.onnx"
STUDENT_CONFIG = REPO_ROOT / "configs/student_rough.yaml"
STAIRS = "stairs:step_height=0.1,step_width=0.3"
HISTORY = 8


@pytest.fixture(scope="module")
def student(tmp_path_factory):
    """A student checkpoint (tiny env, TCN over 8 past frames, a re-initialized encoder) and its ONNX export.
    (With N(0, 0.2) weights the latents reach ±80, where float32 itself is 3e-5 off float64 in torch and ORT.)"""
    folder = tmp_path_factory.mktemp("student")
    ckpt = make_student_checkpoint(folder, HISTORY)
    report = export_onnx(ckpt, folder / "s.onnx", rollout_steps=20, rollout_envs=2)
    return ckpt, folder / "s.onnx", report


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher") / "t.onnx"
    return TEACHER, out, export_onnx(TEACHER, out, rollout_steps=20, rollout_envs=2)


def _metadata(path) -> dict:
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert list(props) == [contract.METADATA_KEY]
    return json.loads(props[contract.METADATA_KEY])


def _replaced(cfg, **changes):
    out = copy.deepcopy(cfg)
    for k, v in changes.items():
        setattr(out, k, v)
    return out


def _normalizer_once(policy, onnx_out: np.ndarray, inputs: list[np.ndarray]) -> None:
    """ONNX = PyTorch on raw inputs, and clearly not the policy with its normalizer applied twice or never."""
    norm = policy.model.obs_normalizer
    mean, scale = norm._mean.numpy().reshape(-1), (norm._std + norm.eps).numpy().reshape(-1)
    assert np.abs(mean).max() > 0.1 and np.abs(scale - 1).max() > 0.1, "the test needs a non-identity normalizer"
    splits = np.cumsum([x.shape[-1] for x in inputs])[:-1]

    def per_input(v):
        return np.split(v, splits)

    twice = policy(*[((x - m) / s).astype(np.float32) for x, m, s in zip(inputs, per_input(mean), per_input(scale))])
    never = policy(*[(x * s + m).astype(np.float32) for x, m, s in zip(inputs, per_input(mean), per_input(scale))])
    np.testing.assert_allclose(onnx_out, policy(*inputs)[0], atol=1e-5, rtol=0)
    assert np.abs(onnx_out - twice[0]).max() > 1e-2
    assert np.abs(onnx_out - never[0]).max() > 1e-2


# ---------------------------------------------------------------------------------------------- (a) export
def test_student_onnx_equals_pytorch_on_recorded_and_random_inputs(student):
    ckpt, path, report = student
    assert report["kind"] == "student" and report["recorded_samples"] == 40
    assert report["max_abs_diff_recorded"] <= 1e-5 and report["max_abs_diff_random"] <= 1e-5
    assert sorted(p.name for p in path.parent.iterdir()) == ["s.onnx", "s.pt"]   # one file, no external data
    policy = load_torch_policy(ckpt)
    runner = PolicyRunner(path, num_robots=5)
    for batch in (1, 5):   # the batch axis is dynamic
        (window,) = random_inputs(policy, batch, np.random.default_rng(batch))
        actions, latent = runner.act(history=window)
        ref_a, ref_l = policy(window)
        np.testing.assert_allclose(actions, ref_a, atol=1e-5, rtol=0)
        np.testing.assert_allclose(latent, ref_l, atol=1e-5, rtol=0)
        assert np.abs(latent).max() > 0.1      # the random encoder gives a non-trivial latent
    _normalizer_once(policy, actions, [window])


def test_shipped_teacher_onnx_equals_pytorch_with_its_encoder(teacher):
    ckpt, path, report = teacher
    assert report["kind"] == "teacher"
    assert report["max_abs_diff_recorded"] <= 1e-5 and report["max_abs_diff_random"] <= 1e-5
    policy = load_torch_policy(ckpt)
    runner = PolicyRunner(path, num_robots=4, expected_layout=ObservationLayout.build(12, 4, 16))
    pol, priv = random_inputs(policy, 4, np.random.default_rng(0))
    actions, latent = runner.act(policy=pol, privileged=priv)
    np.testing.assert_allclose(latent, policy(pol, priv)[1], atol=1e-5, rtol=0)
    with torch.no_grad():   # the latent is the teacher's privileged latent: the encoder is in the graph
        ref = policy.model.privileged_latent({"policy": torch.from_numpy(pol), "privileged": torch.from_numpy(priv)})
    np.testing.assert_allclose(latent, ref.numpy(), atol=1e-5, rtol=0)
    _normalizer_once(policy, actions, [pol, priv])


def test_shipped_onnx_is_the_shipped_teacher():
    shown = SHIPPED_ONNX.relative_to(REPO_ROOT)
    assert SHIPPED_ONNX.is_file(), f"{shown} (tracked) is missing: git checkout -- {shown}"
    meta = _metadata(SHIPPED_ONNX)
    assert meta["checkpoint_sha256"] == sha256_file(TEACHER), "re-export: scripts/export_onnx.py --policy " \
        "export/anymal_c/teacher_rough.pt --out export/anymal_c/teacher_rough.onnx"
    assert meta["training_commit"] == "f44fc1a"
    policy = load_torch_policy(TEACHER)
    inputs = random_inputs(policy, 8, np.random.default_rng(1))
    actions, _ = PolicyRunner(SHIPPED_ONNX).act(policy=inputs[0], privileged=inputs[1])
    np.testing.assert_allclose(actions, policy(*inputs)[0], atol=1e-5, rtol=0)


def test_export_refuses_a_bad_output_path_and_a_mismatch(teacher, tmp_path, monkeypatch):
    with pytest.raises(ExportError, match="must end in .onnx"):
        export_onnx(TEACHER, tmp_path / "t.bin")
    with pytest.raises(ExportError, match="does not exist"):
        export_onnx(TEACHER, tmp_path / "missing" / "t.onnx")
    import legged_lbc.deploy.export as export

    real = export.compare
    monkeypatch.setattr(export, "compare", lambda *a, **k: real(*a, **k) + 1e-3)   # a graph that is off
    with pytest.raises(ExportError, match="onnxruntime and PyTorch differ by"):
        export_onnx(TEACHER, tmp_path / "t.onnx", rollout_steps=2, rollout_envs=1, random_batch=2)
    assert list(tmp_path.iterdir()) == []       # nothing left behind


def test_export_script_help_and_one_line_errors(capsys):
    sys.path.insert(0, str(REPO_ROOT / "scripts"))
    import export_onnx as script

    with pytest.raises(SystemExit) as exc:
        script.main(["--help"])
    assert exc.value.code == 0 and "Examples:" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        script.main(["--policy", "nope.pt", "--out", "x.onnx"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "error: --policy 'nope.pt' does not exist" in err


# ---------------------------------------------------------------------------------------------- (b) metadata
def test_metadata_round_trips_and_holds_what_the_runner_needs(student, teacher):
    ckpt, path, report = student
    meta = _metadata(path)
    assert meta == report["metadata"] and list(meta) == list(contract.METADATA_SCHEMA)
    assert meta["format_version"] == contract.FORMAT_VERSION and meta["model_kind"] == "student"
    assert meta["history"] == HISTORY and meta["padding_rule"] == "repeat_first_frame"
    assert meta["inputs"] == [{"name": "history", "group": "student", "shape": ["batch", HISTORY + 1, 124]}]
    assert meta["checkpoint_sha256"] == sha256_file(ckpt)
    assert len(meta["training_commit"]) == 40 and meta["training_commit_source"] == "git HEAD at export"
    cfg = load_torch_policy(ckpt).config.env
    env = LeggedEnv(_replaced(cfg, num_envs=1))
    try:
        r = env.robot
        assert meta["joint_names"] == r.cfg.joint_names
        np.testing.assert_array_equal(meta["default_joint_pos"], r.default_joint_pos)
        np.testing.assert_array_equal(meta["joint_range"], r.joint_range)        # full float precision
        np.testing.assert_array_equal(meta["effort_limit"], r.effort_limit)
        assert meta["kp"] == [r.cfg.kp] * 12 and meta["kd"] == [r.cfg.kd] * 12
        assert meta["observation"] == {"student": env.observation_layout().as_dict()["student"]}
        assert meta["actions"] == asdict(cfg.actions) and meta["actions"]["ftg"]["initial_phase"] == "trot"
        assert meta["actuator"] == asdict(cfg.actuator)
        assert (meta["policy_dt"], meta["decimation"], meta["sim_timestep"]) == (cfg.policy_dt, cfg.decimation,
                                                                                 cfg.sim.timestep)
        assert meta["commands"] == {k: getattr(cfg.commands, k) for k in ("lin_vel_x", "lin_vel_y", "ang_vel_z")}
        parsed = contract.parse_metadata(json.dumps(meta))
        kin = parsed.leg_kinematics()
        for f in fields(LegKinematics):      # bit-identical geometry: the IK is the env's IK
            np.testing.assert_array_equal(getattr(kin, f.name), getattr(env.actions_stage.kin, f.name))
        assert parsed.layout().groups["student"] == env.observation_layout().groups["student"]
    finally:
        env.close()
    tmeta = _metadata(teacher[1])
    assert tmeta["model_kind"] == "teacher" and tmeta["history"] == 0
    assert [i["name"] for i in tmeta["inputs"]] == ["policy", "privileged"]
    assert tmeta["training_commit"] == "f44fc1a" and "PROVENANCE.md" in tmeta["training_commit_source"]
    assert tmeta["actuator"]["type"] == "net"


# ---------------------------------------------------------------------------------------------- (c) parity
def _readings(env: LeggedEnv) -> tuple[np.ndarray, ...]:
    s = env.state
    return s.q, s.qd, s.base_quat, s.ang_vel_b, s.lin_vel_b, env.commands.commands


def test_runner_reproduces_the_training_env_on_stairs_with_resets(student):
    """10 s (500 policy steps) on stairs, nominal dynamics, 3 envs with 2 s episodes: the runner, fed the env's
    joint state, base orientation and velocities and command, shows the env's observations and window and gives
    the env's joint targets; its ONNX actions are the PyTorch student's on the env's window."""
    ckpt, path, _ = student
    policy = load_torch_policy(ckpt)
    cfg = eval_env_config(policy.config.env, episodes=3, seconds=10.0, seed=5, terrain=STAIRS, nominal=True)
    cfg.episode_length_s, cfg.num_threads = 2.0, 1
    cfg.commands.zero_prob = 0.4           # some episodes stand still: the FTG's stand logic runs too
    env = LeggedEnv(cfg)
    runner = PolicyRunner(path, num_robots=3, expected_layout=env.observation_layout(), expected_history=HISTORY)
    runner.reset(phases=env.actions_stage.ftg.phase)
    obs = env.get_observations()
    worst = {"obs": 0.0, "window": 0.0, "targets": 0.0, "torch": 0.0}
    resets = stood = 0
    try:
        for _ in range(500):
            targets = runner.step(*_readings(env))
            stood += int((runner.actions.ftg.base_freq == 0).sum())
            worst["obs"] = max(worst["obs"], np.abs(runner.observation - obs["student"].numpy()).max())
            worst["window"] = max(worst["window"], np.abs(runner.window() - env.observation_history()).max())
            worst["torch"] = max(worst["torch"], np.abs(runner.raw_actions - policy(env.observation_history())[0]).max())
            obs, _, dones, _ = env.step(torch.from_numpy(runner.raw_actions))
            done = dones.numpy()
            kept = ~done    # a reset overwrites the env's targets of its envs with their new start pose
            worst["targets"] = max(worst["targets"], np.abs(targets - env.joint_targets)[kept].max(initial=0.0))
            if done.any():
                resets += int(done.sum())
                runner.reset(done, phases=env.actions_stage.ftg.phase[done])
    finally:
        env.close()
    print("parity", worst, "resets", resets, "standing steps", stood)
    assert resets >= 12, "2 s episodes over 10 s: every env restarts at least 4 times"
    assert stood > 0, "no episode stood still"
    assert worst["obs"] <= 1e-6 and worst["window"] <= 1e-6
    assert worst["targets"] <= 1e-5
    assert worst["torch"] <= 1e-5


def test_teacher_runner_reproduces_the_env_with_privileged_inputs(teacher):
    policy = load_torch_policy(TEACHER)
    cfg = eval_env_config(policy.config.env, episodes=2, seconds=2.0, seed=3, terrain=STAIRS, nominal=True)
    cfg.episode_length_s, cfg.num_threads = 1.0, 1
    env = LeggedEnv(cfg)
    runner = PolicyRunner(teacher[1], num_robots=2)
    runner.reset(phases=env.actions_stage.ftg.phase)
    obs = env.get_observations()
    worst_obs = worst_targets = 0.0
    try:
        for _ in range(100):
            targets = runner.step(*_readings(env), privileged=obs["privileged"].numpy())
            worst_obs = max(worst_obs, np.abs(runner.observation - obs["policy"].numpy()).max())
            obs, _, dones, _ = env.step(torch.from_numpy(runner.raw_actions))
            done = dones.numpy()
            worst_targets = max(worst_targets, np.abs(targets - env.joint_targets)[~done].max(initial=0.0))
            if done.any():
                runner.reset(done, phases=env.actions_stage.ftg.phase[done])
    finally:
        env.close()
    assert worst_obs <= 1e-6 and worst_targets <= 1e-5


def test_reset_takes_masks_ids_and_phases(student):
    runner = PolicyRunner(student[1], num_robots=3)
    np.testing.assert_array_equal(runner.phases, np.tile(TROT_PHASES, (3, 1)))   # the metadata's rule: trot
    runner.reset([1], phases=[0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(runner.phases[1], [0.1, 0.2, 0.3, 0.4])
    runner.reset(np.array([True, False, False]), phases=np.full((1, 4), 7.0))
    np.testing.assert_allclose(runner.phases[0], 7.0 - 2 * np.pi)
    np.testing.assert_array_equal(runner.phases[2], TROT_PHASES)
    with pytest.raises(ValueError, match="out of range"):
        runner.reset([3])


def test_random_initial_phases_follow_the_metadata_rule_and_the_seed(student, tmp_path):
    path = tmp_path / "random_phase.onnx"
    _rewrite(student[1], path, lambda m: m["actions"]["ftg"].update(initial_phase="random"))
    a, b, c = (PolicyRunner(path, num_robots=4, seed=s) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.phases, b.phases)
    assert not np.array_equal(a.phases, c.phases)
    assert ((a.phases >= 0) & (a.phases < 2 * np.pi)).all() and len(np.unique(a.phases)) == 16


# ---------------------------------------------------------------------------------------------- (d) imports
def test_runner_imports_no_torch_mujoco_pinocchio_or_rsl_rl(student):
    code = f"""
import json, sys
import numpy as np
from legged_lbc.deploy import PolicyRunner
r = PolicyRunner({str(student[1])!r}, num_robots=2)
q = np.tile(r.default_joint_pos, (2, 1))
for _ in range(3):
    t = r.step(q, np.zeros((2, 12)), np.tile([1.0, 0, 0, 0], (2, 1)), np.zeros((2, 3)), np.zeros((2, 3)),
               np.tile([0.5, 0.0, 0.0], (2, 1)))
assert t.shape == (2, 12) and np.isfinite(t).all()
print(json.dumps([m for m in ("torch", "mujoco", "pinocchio", "rsl_rl", "tensordict") if m in sys.modules]))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO_ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


# ---------------------------------------------------------------------------------------------- (e) bad input
def _rewrite(src, dst, edit) -> None:
    model = onnx.load(str(src))
    meta = json.loads(model.metadata_props[0].value)
    edit(meta)
    model.metadata_props[0].value = json.dumps(meta)
    onnx.save(model, str(dst))


def test_files_without_our_metadata_or_with_another_contract_are_refused(student, tmp_path):
    path = student[1]
    plain = tmp_path / "plain.onnx"
    h = onnx.helper
    graph = h.make_graph([h.make_node("Identity", ["x"], ["y"])], "plain",
                         [h.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1, 3])],
                         [h.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1, 3])])
    onnx.save(h.make_model(graph, opset_imports=[h.make_opsetid("", 18)]), str(plain))
    with pytest.raises(ContractError, match="no 'legged_lbc' metadata"):
        PolicyRunner(plain)
    (tmp_path / "junk.onnx").write_bytes(b"not onnx")
    with pytest.raises(ContractError, match="not a readable ONNX model"):
        PolicyRunner(tmp_path / "junk.onnx")
    with pytest.raises(ContractError, match=r"history length 8 \(window 9 frames\) differs from the expected 100"):
        PolicyRunner(path, expected_history=100)
    other = ObservationLayout.build(12, 4, 12, student=True)    # 12-d joint actions: last_actions differs
    with pytest.raises(ContractError, match=r"term 10: file has last_actions\(size=16.*expected last_actions\(size=12"):
        PolicyRunner(path, expected_layout=other)
    PolicyRunner(path, expected_layout=ObservationLayout.build(12, 4, 16, student=True), expected_history=HISTORY)
    cases = {
        "format_version 99 is not supported": lambda m: m.update(format_version=99),
        r"missing keys \['leg_kinematics'\]": lambda m: m.pop("leg_kinematics"),
        "history input holds 9 frames but the metadata's history is 4": lambda m: m.update(history=4),
        "observation group 'student' sums to 123": lambda m: m["observation"]["student"][0].update(size=2),
        "observation term 'foot_slip' of group 'student' is not one this runner can build":
            lambda m: m["observation"]["student"][0].update(name="foot_slip"),
    }
    for i, (message, edit) in enumerate(cases.items()):
        bad = tmp_path / f"bad{i}.onnx"
        _rewrite(path, bad, edit)
        with pytest.raises(ContractError, match=message):
            PolicyRunner(bad)


def test_a_teacher_file_is_checked_on_both_input_groups(teacher):
    layout = ObservationLayout.build(12, 4, 16)
    PolicyRunner(teacher[1], expected_layout=layout)
    fewer = ObservationLayout({**layout.groups, "privileged": layout.groups["privileged"][:-1]})
    with pytest.raises(ContractError, match=r"group 'privileged' .* term 7: file has external_force\(size=3.*"
                                            r"expected nothing"):
        PolicyRunner(teacher[1], expected_layout=fewer)
    with pytest.raises(SensorError, match="a teacher policy needs its privileged group"):
        PolicyRunner(teacher[1]).step(np.zeros(12), np.zeros(12), [1.0, 0, 0, 0], np.zeros(3), np.zeros(3),
                                      np.zeros(3))


def test_non_finite_or_misshapen_readings_are_refused_without_touching_the_state(student):
    a, b = PolicyRunner(student[1], num_robots=2), PolicyRunner(student[1], num_robots=2)
    q = np.tile(a.default_joint_pos, (2, 1))
    good = [q, np.zeros((2, 12)), np.tile([1.0, 0, 0, 0], (2, 1)), np.zeros((2, 3)), np.zeros((2, 3)),
            np.tile([0.5, 0.0, 0.0], (2, 1))]
    names = ["joint_pos", "joint_vel", "base_quat", "base_ang_vel", "base_lin_vel", "command"]
    for i, name in enumerate(names):
        for bad_value in (np.nan, np.inf):
            readings = [x.copy() for x in good]
            readings[i][1, -1] = bad_value
            with pytest.raises(SensorError, match=rf"^{name}: non-finite reading {bad_value} at robot 1"):
                a.step(*readings)
    readings = [x.copy() for x in good]
    readings[1][0, 3] = np.nan
    with pytest.raises(SensorError, match="joint_vel: non-finite reading nan at robot 0, RF_HAA"):
        a.step(*readings)
    with pytest.raises(SensorError, match=r"joint_pos: expected shape \(2, 12\)"):
        a.step(q[:, :11], *good[1:])
    with pytest.raises(SensorError, match="base_quat: zero quaternion at robot 0"):
        a.step(*good[:2], np.zeros((2, 4)), *good[3:])
    for _ in range(3):   # the refused readings changed nothing
        np.testing.assert_array_equal(a.step(*good), b.step(*good))


# ---------------------------------------------------------------------------------------------- benchmark
def test_inference_benchmark_reports_onnx_runner_and_torch_latency(student, tmp_path):
    sys.path.insert(0, str(REPO_ROOT / "scripts"))
    import benchmark

    out = tmp_path / "inference.json"
    assert benchmark.main(["inference", "--policy", str(student[1]), "--checkpoint", str(student[0]),
                           "--steps", "30", "--warmup", "5", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    for key in ("onnx_ms_per_step", "runner_ms_per_step", "torch_ms_per_step"):
        assert result[key] > 0 and result[f"{key}_p99"] >= result[key]
