"""Shared fixtures: robots are compiled once per test session."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from legged_lbc.sim.robot import load_robot  # noqa: E402


@pytest.fixture(scope="session")
def anymal():
    return load_robot("anymal_c")


@pytest.fixture(scope="session")
def a1():
    return load_robot("a1")


def script_main(name: str):
    """scripts/<name>.py's `main`, imported in this process."""
    import importlib.util

    from legged_lbc import REPO_ROOT

    spec = importlib.util.spec_from_file_location(f"script_{name}", REPO_ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


def make_student_checkpoint(folder, history: int = 8):
    """A student checkpoint (tiny env, TCN over `history` past frames, the shipped rough teacher's head and
    normalization, an encoder re-initialized at PyTorch's default: latents of about ±1, a trained student's
    scale) written to folder/s.pt; returns its path."""
    import torch

    from legged_lbc import REPO_ROOT
    from legged_lbc.env import LeggedEnv
    from legged_lbc.learning.student_training import StudentRunner, load_student_config

    cfg = load_student_config(REPO_ROOT / "configs/student_rough.yaml",
                              ["env.num_envs=2", "env.num_threads=1", f"model.history={history}",
                               "env.episode_length_s=0.3"])
    env = LeggedEnv(cfg.env)
    runner = StudentRunner(env, cfg, None)
    runner.load_teacher(str(REPO_ROOT / "export/anymal_c/teacher_rough.pt"))
    torch.manual_seed(0)
    for m in runner.alg.student.encoder.modules():
        if hasattr(m, "reset_parameters"):
            m.reset_parameters()
    path = folder / "s.pt"
    runner.save(str(path))
    env.close()
    return path
