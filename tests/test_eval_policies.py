"""What `--policy` takes (legged_lbc/eval/policies.py): checkpoints, exported .onnx files through the deploy runner
(nominal), and `ftg`, the floor; success on flat ground needs progress; files of other kinds, unknown drives and
`ftg` where a network is needed are refused in one line, never with a library's advice to load unsafely."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError
from legged_lbc.eval.policies import evaluate_policy, policy_env_config, policy_kind
from legged_lbc.learning.checkpoint import Checkpoint, CheckpointError

EVALUATE = str(REPO_ROOT / "scripts/evaluate.py")
STUDENT = str(REPO_ROOT / "export/anymal_c/student.pt")
STUDENT_ONNX = str(REPO_ROOT / "export/anymal_c/student.onnx")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300)


def test_kinds_and_their_envs(tmp_path):
    assert policy_kind(STUDENT) == "checkpoint" and policy_kind(STUDENT_ONNX) == "onnx" and policy_kind("ftg") == "ftg"
    assert policy_env_config(STUDENT_ONNX) is None
    ftg_env = policy_env_config("ftg")
    assert ftg_env.actuator.type == "net" and ftg_env.terrain.startswith("curriculum:")   # the rough teacher's env
    other = tmp_path / "policy.zip"
    other.write_bytes(b"PK\x03\x04")
    with pytest.raises(ConfigError, match=r"'\.zip' file; --policy takes a training checkpoint \(\.pt\)"):
        policy_kind(other)
    with pytest.raises(ConfigError, match="overrides .* do not apply"):
        policy_env_config(STUDENT_ONNX, ["env.num_envs=4"])


def test_an_onnx_file_is_refused_as_a_checkpoint_naming_it_without_unsafe_advice(tmp_path):
    with pytest.raises(CheckpointError) as err:
        Checkpoint.load(STUDENT_ONNX)
    assert "exported ONNX policy" in str(err.value) and "weights_only" not in str(err.value)
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match="not a PyTorch checkpoint"):
        Checkpoint.load(text)


def test_the_floor_stands_still_or_falls_where_the_student_walks():
    """`ftg` (zero residuals) under random commands: it cannot track, so success needs progress it does not make."""
    ftg = evaluate_policy("ftg", policy_env_config("ftg"), 16, 5.0, 3, terrain="flat", nominal=True)
    student = evaluate_policy(STUDENT, policy_env_config(STUDENT), 16, 5.0, 3, terrain="flat", nominal=True)
    assert student.success_rate >= 0.9 and student.mean_lin_vel_error < 0.15
    assert ftg.success_rate <= 0.5 and ftg.mean_lin_vel_error > 0.3
    assert ftg.slow_rate + ftg.fall_rate >= 0.5


def test_evaluate_runs_an_onnx_student_through_the_runner_like_its_checkpoint(tmp_path):
    out = tmp_path / "onnx.json"
    proc = _run(EVALUATE, "--policy", STUDENT_ONNX, "--terrain", "flat", "--episodes", "8", "--seconds", "4",
                "--seed", "2", "--json", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "nominal dynamics" in proc.stderr
    onnx = json.loads(out.read_text())
    pt = evaluate_policy(STUDENT, policy_env_config(STUDENT), 8, 4.0, 2, terrain="flat", nominal=True).as_dict()
    assert onnx["nominal"] is True and onnx["episodes"] == 8
    assert abs(onnx["mean_lin_vel_error"] - pt["mean_lin_vel_error"]) < 0.01, (onnx, pt)   # float32 rounding apart


@pytest.mark.parametrize("args, message", [
    (["--policy", str(REPO_ROOT / "README.md")], "is a '.md' file; --policy takes"),
    (["--policy", "nowhere.pt"], "'nowhere.pt' does not exist; --policy takes"),
    (["--policy", STUDENT, "env.actuator.type=reference_lstm", "env.actuator.path=nowhere/drive.pt"],
     "nowhere/drive.pt not found"),
    (["--policy", STUDENT, "env.latency.observation_steps=[0,1.5]"], "expected int"),
    (["--policy", STUDENT, "--push", "100", "--push-duration", "0"], "--push-duration must be > 0"),
])
def test_bad_policies_and_options_are_refused_in_one_line(args, message):
    proc = _run(EVALUATE, *args)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr[-1500:]
    assert "Traceback" not in proc.stderr and "weights_only" not in proc.stderr


def test_ftg_is_refused_where_a_student_network_is_needed():
    proc = _run(str(REPO_ROOT / "scripts/covariate_shift.py"), "--student", "ftg")
    assert proc.returncode == 2 and "'ftg' is the motion primitives alone" in proc.stderr
