"""The one-command pipeline (`scripts/pipeline.py`, `make train`) at toy scale: every stage leaves its output;
a SIGKILL inside the student stage and a rerun finish without redoing the teacher stages; bad PRESET/FROM are
refused listing the valid ones; FROM= starts from a shipped artifact."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError
from legged_lbc.learning.checkpoint import Checkpoint
from legged_lbc.learning.policy import checkpoint_train_config
from legged_lbc.pipeline import run_pipeline

SCRIPT = str(REPO_ROOT / "scripts" / "pipeline.py")


def test_sigkill_in_the_student_stage_then_rerun_finishes_without_redoing_the_teachers(tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, SCRIPT, "--run-dir", str(run), "--preset", "quick"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 300
        while time.time() < deadline and not list((run / "student").glob("model_*.pt")):
            time.sleep(0.2)
        assert list((run / "student").glob("model_*.pt")), "the student stage wrote no checkpoint"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)   # the pipeline and its training subprocess
        proc.wait()
    assert (run / "rough_teacher.pt").exists() and not (run / "student.pt").exists()
    rerun = subprocess.run([sys.executable, SCRIPT, "--run-dir", str(run), "--preset", "quick"],
                           capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert "[flat_teacher] done" in rerun.stdout and "[rough_teacher] done" in rerun.stdout
    for teacher in ("flat_teacher_pd", "flat_teacher", "rough_teacher"):   # trained once: one command each
        assert (run / "logs" / f"{teacher}.log").read_text().count("$ ") == 1
    # the PD bootstrap, then the flat teacher fine-tuned onto the actuator net, which the rough stage starts from
    flat_cmd = (run / "logs" / "flat_teacher.log").read_text().splitlines()[0]
    assert "env.actuator.type=net" in flat_cmd and "flat_teacher_pd.pt" in flat_cmd
    assert "env.actuator.pd_blend_iterations=400" in flat_cmd   # the drive curriculum
    assert "env.actuator.type" not in (run / "logs" / "flat_teacher_pd.log").read_text().splitlines()[0]
    # the PD bootstrap trains on elliptic cones, the stages after it on the default pyramidal ones (design §7)
    sims = [checkpoint_train_config(run / f"{stage}.pt").env.sim
            for stage in ("flat_teacher_pd", "flat_teacher", "rough_teacher")]
    assert [(c.cone, c.impratio) for c in sims] == [("elliptic", 100.0)] + [("pyramidal", 10.0)] * 2
    # the rough stage's output is its greedy soup (configs/teacher_rough.yaml soup_greedy), made once
    soup_report = json.loads((run / "rough_teacher" / "soup_greedy.json").read_text())
    assert soup_report["last"] == "model_5.pt" and soup_report["episodes"] == 2
    assert Checkpoint.load(run / "rough_teacher.pt").infos["soup_scoring_s"] > 0
    student_log = (run / "logs" / "student.log").read_text()
    assert student_log.count("$ ") == 2 and "--resume" in student_log and "resumed from" in student_log
    for output in ("teacher_rough.onnx", "student.pt", "student.onnx", "report/report.md", "report/report.json",
                   "report/verdict.md", "student.mp4"):
        assert (run / output).stat().st_size > 0, output
    recorded = json.loads((run / "pipeline.json").read_text())
    status = recorded["stages"]
    assert all(s["status"] == "done" for s in status.values()) and list(status) == [
        "flat_teacher_pd", "flat_teacher", "rough_teacher", "teacher_onnx", "student", "onnx", "report", "verdict",
        "video"]
    sessions = recorded["provenance"]["sessions"]     # one per invocation: the killed one and the rerun
    assert len(sessions) == 2 and all(len(x["commit"]) == 40 and x["cpu"] and x["preset"] == "quick" for x in sessions)
    assert all(s["commit"] == sessions[0]["commit"] for s in status.values())


@pytest.mark.parametrize("kwargs, message", [
    ({"preset_name": "fast"}, r"unknown PRESET 'fast'; valid: \['default', 'quick'\]"),
    ({"start_from": "onnx"}, r"unknown FROM 'onnx'; valid: \['flat_teacher', 'rough_teacher', 'student'\]"),
])
def test_unknown_preset_or_from_is_refused_listing_the_valid_ones(tmp_path, kwargs, message):
    with pytest.raises(ConfigError, match=message):
        run_pipeline(tmp_path / "run", **kwargs)
    proc = subprocess.run([sys.executable, SCRIPT, "--run-dir", str(tmp_path / "r"),
                           *(["--preset", kwargs["preset_name"]] if "preset_name" in kwargs else
                             ["--from", kwargs["start_from"]])], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_from_a_shipped_stage_copies_it_and_stops_where_asked(tmp_path):
    status = run_pipeline(tmp_path / "run", "quick", start_from="student", stop_after="onnx")
    assert status["student"]["status"].startswith("shipped") and status["onnx"]["status"] == "done"
    assert status["flat_teacher_pd"]["status"] == "skipped (FROM=student)"
    assert status["teacher_onnx"]["status"] == "shipped (teacher_rough.onnx)"
    assert (tmp_path / "run" / "student.onnx").exists() and not (tmp_path / "run" / "flat_teacher").exists()
