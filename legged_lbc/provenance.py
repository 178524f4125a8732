"""Facts recorded with every shipped artifact and benchmark: the commit it was made at and the CPU it ran on."""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path

from legged_lbc import REPO_ROOT


def git_commit() -> str:
    """The repository's HEAD commit, or 'unknown' outside a git checkout."""
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def cpu_name() -> str:
    """The CPU model (e.g. 'Intel(R) Xeon(R) Processor'): rollouts and speeds depend on it."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
