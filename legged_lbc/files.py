"""Atomic file writes: a temporary file in the target's folder, then `os.replace`, so a crash or a kill
never leaves half a file where a reader (a resume, a loader) expects a whole one."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable


def write_atomic(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Call `write(f)` on a temporary file beside `path`, fsync it and rename it over `path`. The file gets
    the usual permissions (0666 less the umask; mkstemp would leave 0600)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def remove_partial_writes(folder: str | Path, pattern: str = "*.tmp") -> list[Path]:
    """Delete the temporaries of `write_atomic` that a killed process (SIGKILL, power loss) left in `folder`;
    the files themselves are never partial. Returns what was removed."""
    stale = sorted(Path(folder).glob(pattern))
    for p in stale:
        p.unlink(missing_ok=True)
    return stale
