"""Locate robot descriptions shipped by the `example-robot-data` wheel (never vendored here)."""

from __future__ import annotations

import importlib.metadata
from functools import lru_cache
from pathlib import Path

_ROBOTS_PREFIX = "cmeel.prefix/share/example-robot-data/robots/"


@lru_cache(maxsize=1)
def example_robot_data_dir() -> Path:
    """Return the `robots/` folder of the installed example-robot-data package."""
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError as exc:
        raise RuntimeError(
            "example-robot-data is not installed; run `make install` (pip install -r requirements.txt)"
        ) from exc
    for f in files:
        s = str(f)
        if s.startswith(_ROBOTS_PREFIX):
            path = Path(f.locate())
            return Path(str(path)[: str(path).index("/robots/") + len("/robots")])
    raise RuntimeError("example-robot-data is installed but ships no robots/ folder")


def find_urdf(relative_path: str) -> Path:
    """Return the absolute path of a URDF given relative to example-robot-data's robots/ folder."""
    path = example_robot_data_dir() / relative_path
    if not path.is_file():
        available = sorted(p.relative_to(example_robot_data_dir()).as_posix()
                           for p in example_robot_data_dir().glob("*/*/*.urdf"))
        raise FileNotFoundError(f"URDF '{relative_path}' not found in example-robot-data; available: {available}")
    return path
