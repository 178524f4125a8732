"""The evaluation suite and the side-by-side comparison: bad suite files and policies are refused before any
simulation; a tiny suite writes its report, tables and plots with one entry per policy, axis value and protocol."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError
from legged_lbc.eval.sim2sim import MENAGERIE_ANYMAL_C, REFERENCE_DIR
from legged_lbc.eval.suite import load_suite, suite_jobs

TEACHER = str(REPO_ROOT / "export/anymal_c/teacher_rough.pt")
SCRIPT = str(REPO_ROOT / "scripts/evaluate.py")
MENAGERIE = str(MENAGERIE_ANYMAL_C)


@pytest.mark.skipif(not REFERENCE_DIR.is_dir(), reason="the default suite's drives are in ../shared/reference/")
def test_the_default_suite_covers_the_grid():
    cfg = load_suite(REPO_ROOT / "configs/eval_suite.yaml")
    jobs = suite_jobs(cfg)
    axes = {j.axis for j in jobs}
    assert axes == {"hills", "steps", "stairs_up", "stairs_down", "speed", "push", "friction", "payload", "noise",
                    "latency", "drive_flat", "drive_stairs"}
    assert {j.value for j in jobs if j.axis == "drive_flat"} == {"own", "anymal_c_sea_mlp", "anydrive_v3_lstm"}
    pushes = [j for j in jobs if j.axis == "push" and j.value > 0]
    assert all(abs(j.push * j.push_duration_s - j.value) < 1e-9 and j.push_duration_s <= 0.5 for j in pushes)
    for name in ("hills", "steps", "stairs_up", "stairs_down"):   # >= 5 levels up to the top of the range
        values = sorted({j.value for j in jobs if j.axis == name})
        assert len(values) >= 5
    assert max(j.value for j in jobs if j.axis == "hills") == 3.0
    assert {j.protocol for j in jobs} == {"randomized", "nominal"}


@pytest.mark.parametrize("text, message", [
    ("episodes: 4\nterains: [hills]\n", "unknown config key 'terains'; did you mean 'terrains'"),
    ("terrains: [hills, lava]\n", r"suite terrains \['lava'\] are unknown"),
    ("friction: [0.5, -0.1]\n", r"out of range: friction"),
    ("protocols: [randomised]\n", r"protocols \['randomised'\] are unknown"),
    ("latency_ms: [0, 12]\n", r"latency 12 ms is not a non-negative whole number of 5 ms physics steps"),
    ("drives: [reference_lstm:nowhere/drive.pt]\n", r"drive file 'nowhere/drive.pt' does not exist"),
    ("drives: [magic:x.pt]\n", r"must be TYPE:PATH with TYPE one of"),
    ("push_duration_s: 0\n", r"out of range: push_duration_s"),
    ("deciding: [hills=0.7]\n", r"deciding rows \['hills=0.7'\] are not cells of the grid"),
])
def test_bad_suite_files_are_refused_naming_the_problem(tmp_path, text, message):
    path = tmp_path / "suite.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_suite(path)
    proc = subprocess.run([sys.executable, SCRIPT, "--suite", str(path), "--policy", TEACHER, "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "error:" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def test_a_missing_policy_is_refused_before_simulating(tmp_path):
    proc = subprocess.run([sys.executable, SCRIPT, "--suite", str(REPO_ROOT / "configs/eval_suite.yaml"),
                           "--policy", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "does not exist" in proc.stderr


def test_a_tiny_suite_writes_report_tables_and_plots(tmp_path):
    """A checkpoint, the ftg floor and an .onnx file (its nominal rows that keep the env, through the runner)."""
    suite = tmp_path / "suite.yaml"
    drives = f"drives: [reference_mlp:{REFERENCE_DIR / 'actuators/anymal_c_sea_mlp.txt'}]\n" if REFERENCE_DIR.is_dir() else ""
    suite.write_text("episodes: 2\nseconds: 1.0\nterrains: [steps]\nterrain_levels: 2\nspeeds_mps: [0.5]\n"
                     "push_impulses_ns: [40.0]\nfriction: [0.4]\npayload_kg: [10.0]\nnoise_scale: [2.0]\n"
                     "latency_ms: [20.0]\ndeciding: [speed=0.5]\ndeciding_episodes: 3\n" + drives)
    out = tmp_path / "report"
    policies = [TEACHER, "ftg", str(REPO_ROOT / "export/anymal_c/student.onnx")]
    proc = subprocess.run([sys.executable, SCRIPT, "--suite", str(suite), *sum((["--policy", p] for p in policies), []),
                           "--out", str(out)], capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    jobs = suite_jobs(load_suite(suite))
    rows = {p: [r for r in report["rows"] if r["policy"] == p] for p in policies}
    assert len(rows[TEACHER]) == len(rows["ftg"]) == len(jobs)
    onnx_jobs = [j for j in jobs if j.protocol == "nominal" and j.adjust is None]
    assert len(rows[policies[2]]) == len(onnx_jobs) and {r["axis"] for r in rows[policies[2]]} >= {"steps", "push"}
    assert {r["axis"] for r in report["rows"]} >= {"steps", "speed", "push", "friction", "payload", "noise", "latency"}
    assert all("mean_progress_m" in r and "mean_lin_vel_error" in r for r in report["rows"])
    assert {r["episodes"] for r in report["rows"] if r["axis"] == "speed"} == {3}
    assert {r["episodes"] for r in report["rows"] if r["axis"] != "speed"} == {2}
    md = (out / "report.md").read_text()
    assert "## push: success / lin error vs lateral push impulse" in md and "teacher_rough.pt (nominal)" in md
    assert "## latency: success / lin error" in md and "ftg (randomized)" in md and "| 0.5 (3 ep.) |" in md
    pngs = ["terrain_difficulty", "speed_tracking", "push_latency", "friction_payload_noise"]
    for png in pngs + (["unseen_drives"] if drives else []):
        assert (out / f"{png}.png").stat().st_size > 5000


@pytest.mark.skipif(not MENAGERIE_ANYMAL_C.is_file(), reason="needs ../shared/reference/ beside the repository")
def test_a_tiny_suite_in_another_model_runs_the_onnx_student_through_the_runner(tmp_path):
    """--mjcf: the exported student in Menagerie's ANYmal C on the terrain, speed and push axes (nominal)."""
    suite = tmp_path / "suite.yaml"
    suite.write_text("episodes: 2\nseconds: 1.0\nterrains: [stairs_up]\nterrain_levels: 2\nspeeds_mps: [0.5]\n"
                     "push_impulses_ns: [40.0]\n")
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, SCRIPT, "--suite", str(suite), "--policy",
                           str(REPO_ROOT / "export/anymal_c/student.onnx"), "--mjcf", MENAGERIE, "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert {r["axis"] for r in report["rows"]} == {"stairs_up", "speed", "push"}
    assert {r["protocol"] for r in report["rows"]} == {"nominal"} and report["mjcf"].endswith("anymal_c.xml")
    bad = subprocess.run([sys.executable, SCRIPT, "--suite", str(suite), "--policy", TEACHER, "--mjcf", MENAGERIE,
                          "--out", str(tmp_path / "bad")], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "is not an existing .onnx file" in bad.stderr
