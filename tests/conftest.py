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
