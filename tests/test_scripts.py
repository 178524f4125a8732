"""Command-line tools run as a user runs them (subprocesses, small settings): covariate_shift.py (its table and JSON),
demo.py (one MP4 of the stairs and hills clips), evaluate.py with several policies (a side-by-side table whose
columns label same-named files by their folder and hold each one's own metrics) and export_policy.py (weights
only, evaluations, its PROVENANCE.md section, replaced on a re-export). Every script answers --help, and
benchmark.py refuses a bad config key or checkpoint with one line in every subcommand."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.learning.checkpoint import Checkpoint

from conftest import make_student_checkpoint, script_main  # noqa: E402

BASELINES = REPO_ROOT / "export" / "anymal_c" / "baselines"
DAGGER, BC = BASELINES / "student_dagger_300.pt", BASELINES / "student_bc_300.pt"
TEACHER = REPO_ROOT / "export" / "anymal_c" / "teacher_rough.pt"


def run_script(name: str, *args: str, timeout: float = 300, expect: int = 0) -> subprocess.CompletedProcess:
    """Run scripts/<name>.py with the test's python in the repository root; assert its exit code."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    out = subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / f"{name}.py"), *args], cwd=REPO_ROOT, env=env,
                         capture_output=True, text=True, timeout=timeout)
    assert out.returncode == expect, f"{name}.py exited {out.returncode}:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


def json_objects(text: str) -> list:
    """Every top-level JSON object printed in `text` (scripts print indented JSON among other lines)."""
    decoder, out, i = json.JSONDecoder(), [], 0
    while (i := text.find("{", i)) >= 0:
        try:
            obj, end = decoder.raw_decode(text, i)
        except json.JSONDecodeError:
            i += 1
            continue
        out.append(obj)
        i = end
    return out


@pytest.mark.parametrize("name", ["covariate_shift", "demo", "evaluate", "export_policy"])
def test_scripts_answer_help(name):
    out = run_script(name, "--help", timeout=120)
    assert out.stdout.startswith("usage:") and "Example" in out.stdout


@pytest.mark.parametrize("args, message", [
    (["sim", "--num-envs", "2", "--variant", "foo=1"], "unknown config key 'foo'"),
    (["rollout", "--policy", "nonexist.pt"], "checkpoint 'nonexist.pt' does not exist"),
    (["walk", "ppo.foo=1"], "unknown config key 'ppo.foo'"),
    (["teacher", "--time-limit-h", "1", "ppo.symmetry=foo"], "ppo.symmetry: unknown mode 'foo'"),
    (["distributed", "foo.bar=1"], "unknown config key 'foo'"),
])
def test_benchmark_refuses_a_bad_config_or_checkpoint_with_one_line(args, message, capsys):
    """Bad input found past argparse (a config key, a checkpoint path) is one `benchmark.py CMD: error:` line, not a
    traceback, for every subcommand (the distributed one before it starts its ranks)."""
    with pytest.raises(SystemExit) as exc:
        script_main("benchmark")(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and f" {args[0]}: error: " in err[-1] and message in err[-1]
    assert not any("Traceback" in line for line in err)


# ---------------------------------------------------------------------------------------------- covariate shift
def test_covariate_shift_writes_each_students_errors_on_both_drivers(tmp_path, capsys):
    """Two students on flat, 4 episodes × 2 s: one row per student, the action MSE with the student driving and with
    the teacher driving (a distilled student is close to the teacher on the teacher's states: measured 0.007-0.011),
    the printed table the JSON's numbers; a teacher given as --student is refused."""
    path = tmp_path / "shift.json"
    out = run_script("covariate_shift", "--student", str(DAGGER), "--student", str(BC), "--terrain", "flat",
                     "--episodes", "4", "--seconds", "2", "--json", str(path))
    rows = json.loads(path.read_text())
    assert [r["student"] for r in rows] == [str(DAGGER), str(BC)] and {r["terrain"] for r in rows} == {"flat"}
    table = [line for line in out.stdout.splitlines() if line.startswith("| student_")]
    assert len(table) == 2
    for row, line in zip(rows, table):
        own, teacher = row["own"], row["teacher"]
        assert (own["driver"], teacher["driver"]) == ("student", "teacher")
        assert own["episodes"] == teacher["episodes"] == 4 and own["seconds"] == 2.0 and not own["nominal"]
        assert 0.0 < teacher["action_mse"] < 0.05 and 0.0 < own["action_mse"] < 1.0, row
        assert 0.0 <= own["fall_rate"] <= 1.0 and 0.0 <= teacher["fall_rate"] <= 1.0
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0] == Path(row["student"]).name
        assert cells[2:] == [f"{own['action_mse']:.4f}", f"{teacher['action_mse']:.4f}",
                             f"{own['action_mse'] / teacher['action_mse']:.2f}"]
    with pytest.raises(SystemExit) as exc:      # in-process: the refusal comes before any rollout
        script_main("covariate_shift")(["--student", str(TEACHER), "--episodes", "1", "--seconds", "0.1"])
    assert exc.value.code == 2 and "holds a 'teacher' model, expected a 'student' model" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- demo
def test_demo_films_the_onnx_student_on_stairs_then_hills(tmp_path):
    """0.3 s per clip at 10 fps, 160 × 120: one MP4 holding both clips' frames, stairs first, hills second."""
    import imageio.v2 as imageio

    out = tmp_path / "demo" / "d.mp4"
    run = run_script("demo", "--out", str(out), "--seconds", "0.3", "--fps", "10", "--width", "160", "--height", "120")
    clips = json_objects(run.stdout)
    assert [c["terrain"].split(":")[0] for c in clips] == ["stairs", "hills"]
    assert all(c["video_stats"]["frames"] > 0 and c["fall_rate"] == 0.0 for c in clips), clips
    assert f"wrote {out} (2 clips of 0.3 s at 10 fps)" in run.stdout
    frames = [f for f in imageio.get_reader(out)]
    assert len(frames) == sum(c["video_stats"]["frames"] for c in clips)
    assert frames[0].shape == (120, 160, 3) and min(f.std() for f in frames) > 5     # pictures, not blank frames
    run_script("demo", "--policy", str(tmp_path / "nope.onnx"), "--out", str(out), expect=2)


# ---------------------------------------------------------------------------------------------- evaluate table
def test_evaluate_table_labels_same_named_policies_by_folder(tmp_path):
    """Two files named student.pt in folders dagger/ and bc/ (the 300-iteration DAgger and BC students): the table's
    columns are dagger/student.pt then bc/student.pt, one row per protocol, and each column holds its own policy's
    metrics from the JSON (the two differ)."""
    paths = []
    for folder, src in (("dagger", DAGGER), ("bc", BC)):
        (tmp_path / folder).mkdir()
        paths.append(tmp_path / folder / "student.pt")
        shutil.copy(src, paths[-1])
    md, js = tmp_path / "t.md", tmp_path / "t.json"
    run_script("evaluate", "--policy", str(paths[0]), "--policy", str(paths[1]), "--terrain", "flat",
               "--episodes", "4", "--seconds", "2", "--seed", "3", "--both-protocols", "--markdown", str(md),
               "--json", str(js))
    report, lines = json.loads(js.read_text()), md.read_text().splitlines()
    assert lines[0] == "| terrain | protocol | dagger/student.pt | bc/student.pt |"
    assert report["policies"] == [str(p) for p in paths] and len(lines) == 4
    for line, protocol in zip(lines[2:], ("randomized", "nominal")):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[:2] == ["`flat`", protocol]
        errors = []
        for cell, path in zip(cells[2:], paths):
            (entry,) = [e for e in report["results"] if e["policy"] == str(path) and e["protocol"] == protocol]
            m = entry["metrics"]
            assert m["episodes"] == 4 and m.get("nominal", False) == (protocol == "nominal")
            errors.append(f"lin {m['mean_lin_vel_error']:.3f}, yaw {m['mean_yaw_rate_error']:.3f}")
            assert errors[-1] in cell and cell.startswith(f"{m['success_rate']:.2f}"), (cell, m)
        assert errors[0] != errors[1]          # the columns are two policies, not one twice


# ---------------------------------------------------------------------------------------------- export_policy
def test_export_policy_ships_weights_evaluations_and_provenance(tmp_path):
    """A tiny student checkpoint (optimizer state and teacher copy inside) shipped to a tmp export folder: the
    shipped file holds the same weights without either, PROVENANCE.md gains its section (command line, commit,
    wall time, the flat evaluation as JSON, a terrain line and the nominal lines, the note) next to an existing
    one, and shipping it again (without terrain) replaces the section instead of adding a second."""
    src = make_student_checkpoint(tmp_path)
    raw = torch.load(src, weights_only=True)
    assert "optimizer_state_dict" in raw and "teacher_state_dict" in raw      # what shipping must drop
    folder = tmp_path / "export"
    folder.mkdir()
    (folder / "PROVENANCE.md").write_text("# Provenance\n\n## other.pt\n\n- Trained by: `elsewhere`\n")
    out = folder / "tiny_student.pt"
    args = ["--checkpoint", str(src), "--out", str(out), "--command-line", "python scripts/train_student.py tiny",
            "--wall-s", "12", "--commit", "abc1234", "--episodes", "2", "--seconds", "0.5",
            "--terrain", "stairs:step_height=0.1,step_width=0.3", "--nominal"]
    run_script("export_policy", *args, "--note", "first")
    first = (folder / "PROVENANCE.md").read_text().split("## tiny_student.pt", 1)[1]
    stairs = [line for line in first.splitlines() if "`stairs:step_height=0.1,step_width=0.3`: success" in line]
    assert len(stairs) == 2 and stairs[1].endswith("--nominal`)")     # randomized, then nominal
    assert "  - flat: {" in first and "walking criterion" in first and "- Note: first" in first
    shipped = torch.load(out, weights_only=True)
    assert "optimizer_state_dict" not in shipped and "teacher_state_dict" not in shipped
    ckpt, orig = Checkpoint.load(out), Checkpoint.load(src)
    assert ckpt.kind == "student" and ckpt.iteration == orig.iteration
    assert ckpt.weights.keys() == orig.weights.keys()
    assert all(torch.equal(ckpt.weights[k], orig.weights[k]) for k in orig.weights)
    assert out.stat().st_size < src.stat().st_size
    run_script("export_policy", *args[:-3], "--note", "second")     # shipped again, without terrain / nominal
    text = (folder / "PROVENANCE.md").read_text()
    assert text.count("## tiny_student.pt") == 1 and text.count("## other.pt") == 1 and "first" not in text
    section = text.split("## tiny_student.pt", 1)[1]
    assert "- Trained by: `python scripts/train_student.py tiny`" in section
    assert "- Commit: `abc1234`" in section and "- Training wall time: 12 s" in section
    assert "student weights, no optimizer state" in section and "- Note: second" in section
    evaluation = next(line for line in section.splitlines() if line.startswith("- Evaluation ("))
    metrics = json.loads(evaluation.split("): ", 1)[1])
    assert metrics["episodes"] == 2 and metrics["seconds"] == 0.5
    assert np.isfinite(metrics["mean_lin_vel_error"]) and 0.0 <= metrics["fall_rate"] <= 1.0
    assert "--episodes 2 --seconds 0.5 --seed 123" in evaluation
    assert "stairs" not in section and "Nominal dynamics" not in section      # the new section only
