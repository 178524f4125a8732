"""The evaluation suite and the side-by-side comparison: bad suite files and policies are refused before any
simulation; a tiny suite writes its report, tables and plots with one entry per policy, axis value and protocol."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError
from legged_lbc.eval.sim2sim import MENAGERIE_ANYMAL_C
from legged_lbc.eval.suite import load_suite, suite_jobs

TEACHER = str(REPO_ROOT / "export/anymal_c/teacher_rough.pt")
SCRIPT = str(REPO_ROOT / "scripts/evaluate.py")
MENAGERIE = str(MENAGERIE_ANYMAL_C)


def test_the_default_suite_covers_the_grid():
    cfg = load_suite(REPO_ROOT / "configs/eval_suite.yaml")
    jobs = suite_jobs(cfg)
    axes = {j.axis for j in jobs}
    assert axes == {"hills", "steps", "stairs_up", "stairs_down", "speed", "push", "friction", "payload", "noise"}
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
    suite = tmp_path / "suite.yaml"
    suite.write_text("episodes: 2\nseconds: 1.0\nterrains: [steps]\nterrain_levels: 2\nspeeds_mps: [0.5]\n"
                     "pushes_n: [50.0]\nfriction: [0.4]\npayload_kg: [10.0]\nnoise_scale: [2.0]\n")
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, SCRIPT, "--suite", str(suite), "--policy", TEACHER, "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert len(report["rows"]) == len(suite_jobs(load_suite(suite)))   # one policy
    assert {r["axis"] for r in report["rows"]} >= {"steps", "speed", "push", "friction", "payload", "noise"}
    md = (out / "report.md").read_text()
    assert "## push: survival rate vs lateral push" in md and "teacher_rough.pt (nominal)" in md
    for png in ("terrain_difficulty", "speed_tracking", "push_survival", "friction_payload_noise"):
        assert (out / f"{png}.png").stat().st_size > 5000


@pytest.mark.skipif(not MENAGERIE_ANYMAL_C.is_file(), reason="needs ../shared/reference/ beside the repository")
def test_a_tiny_suite_in_another_model_runs_the_onnx_student_through_the_runner(tmp_path):
    """--mjcf: the exported student in Menagerie's ANYmal C on the terrain, speed and push axes (nominal)."""
    suite = tmp_path / "suite.yaml"
    suite.write_text("episodes: 2\nseconds: 1.0\nterrains: [stairs_up]\nterrain_levels: 2\nspeeds_mps: [0.5]\n"
                     "pushes_n: [50.0]\n")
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
