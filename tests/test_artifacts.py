"""The shipped artifacts are there and are what they claim to be: every tracked file under export/ exists (a missing
one fails, naming it), and each shipped ONNX file is, numerically, the export of the checkpoint next to it (outputs
equal, to 1e-5, to a fresh export's and to PyTorch's on recorded and random inputs); the check catches an ONNX file
whose largest weight tensor is scaled by 1.05."""

from __future__ import annotations

import subprocess

import pytest

from legged_lbc import REPO_ROOT

from artifact_checks import export_to, onnx_export_mismatch, reference_inputs, scaled_onnx_copy  # noqa: E402

EXPORT = REPO_ROOT / "export" / "anymal_c"
SHIPPED_ONNX = {"student": (EXPORT / "student.onnx", EXPORT / "student.pt"),
                "teacher_rough": (EXPORT / "teacher_rough.onnx", EXPORT / "teacher_rough.pt"),
                "student_anydrive_lstm": (EXPORT / "finetuned/student_anydrive_lstm.onnx",
                                          EXPORT / "finetuned/student_anydrive_lstm.pt")}
NEEDS_REFERENCE = {"student_anydrive_lstm": REPO_ROOT.parent / "shared/reference/actuators/anydrive_v3_lstm.pt"}
"""Shipped policies whose env (their target world's drive) reads a file of ../shared/reference: checked where it is."""
REQUIRED = [EXPORT / n for n in ("teacher_flat.pt", "teacher_rough.pt", "teacher_rough.onnx", "student.pt",
                                 "student.onnx", "baselines/student_dagger_300.pt", "baselines/student_bc_300.pt",
                                 "actuators/sea_fit.pt", "PROVENANCE.md", "finetuned/student_anydrive_lstm.pt",
                                 "finetuned/student_anydrive_lstm.onnx", "finetuned/PROVENANCE.md")]
"""Artifacts the tests read; also checked where the tree is not a git checkout."""


def tracked_export_files() -> list[str]:
    """Files under export/ that git tracks (empty outside a git checkout)."""
    try:
        out = subprocess.run(["git", "ls-files", "export"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return []
    return out.stdout.split() if out.returncode == 0 else []


def test_every_tracked_artifact_is_present():
    """A tracked (or required) artifact that is missing, empty or a Git LFS pointer fails, naming the file."""
    names = sorted(set(tracked_export_files()) | {str(p.relative_to(REPO_ROOT)) for p in REQUIRED})
    assert len(names) >= len(REQUIRED)
    bad = []
    for name in names:
        path = REPO_ROOT / name
        if not path.is_file():
            bad.append(f"{name}: missing")
        elif path.stat().st_size == 0:
            bad.append(f"{name}: empty")
        elif path.suffix in (".pt", ".onnx") and path.read_bytes()[:40].startswith(b"version https://git-lfs"):
            bad.append(f"{name}: a Git LFS pointer, not the file")
    assert not bad, "shipped artifacts missing or broken (restore them: git checkout -- export/): " + "; ".join(bad)


@pytest.fixture(scope="module", params=list(SHIPPED_ONNX))
def shipped(request, tmp_path_factory):
    """(shipped ONNX, its checkpoint, a fresh export of that checkpoint, inputs to compare them on)."""
    onnx_path, ckpt = SHIPPED_ONNX[request.param]
    assert onnx_path.is_file(), f"{onnx_path.relative_to(REPO_ROOT)} is missing"
    needed = NEEDS_REFERENCE.get(request.param)
    if needed is not None and not needed.is_file():
        pytest.skip(f"{request.param}'s env reads {needed}, which is absent here")
    fresh = export_to(ckpt, tmp_path_factory.mktemp(request.param) / "fresh.onnx")
    return onnx_path, ckpt, fresh, reference_inputs(ckpt)


def test_shipped_onnx_is_the_export_of_its_checkpoint(shipped):
    onnx_path, ckpt, fresh, inputs = shipped
    assert inputs[0][0].shape[0] >= 300       # recorded: 120 steps × 3 robots
    mismatch = onnx_export_mismatch(onnx_path, ckpt, fresh, inputs)
    assert mismatch is None, mismatch


def test_the_export_check_catches_a_weight_scaled_by_1_05(shipped, tmp_path):
    """The same check on a copy of the shipped file with its largest initializer × 1.05 fails, naming it."""
    onnx_path, ckpt, fresh, inputs = shipped
    name = scaled_onnx_copy(onnx_path, tmp_path / "perturbed.onnx", 1.05)
    mismatch = onnx_export_mismatch(tmp_path / "perturbed.onnx", ckpt, fresh, inputs)
    assert mismatch is not None and f"initializers that differ: ['{name}']" in mismatch, mismatch
