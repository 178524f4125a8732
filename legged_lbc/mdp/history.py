"""The student's observation history: the last W frames of an observation group per env, in a ring buffer
(one frame written per step, no shifting), read out oldest first on demand.

Padding rule at an episode's start: the whole window holds the episode's first frame (W copies), so a window
never mixes two episodes and the student sees a robot that has stood still in its first pose. The ONNX
export's metadata and the deploy runner apply the same rule (docs/design.md §8).
"""

from __future__ import annotations

import numpy as np

PADDING_RULE = "repeat_first_frame"
"""The name of the padding rule, as written into export metadata."""


class ObservationHistory:
    """(N, W, D) frames per env; `push` appends the current step's frames, `window` returns them oldest first."""

    def __init__(self, num_envs: int, window: int, dim: int) -> None:
        if window < 1:
            raise ValueError(f"history window must hold at least the current frame, got {window}")
        self.buf = np.zeros((num_envs, window, dim), dtype=np.float32)
        self.head = window - 1
        """Slot of the newest frame."""

    @property
    def length(self) -> int:
        return self.buf.shape[1]

    def push(self, frames: np.ndarray, fresh: np.ndarray) -> None:
        """Append (N, D) frames; envs where `fresh` (N,) bool is set start a new episode with this frame
        (their whole window becomes copies of it: the padding rule)."""
        self.head = (self.head + 1) % self.length
        self.buf[:, self.head] = frames
        ids = np.flatnonzero(fresh)
        if ids.size:
            self.buf[ids] = frames[ids, None, :]

    def window(self) -> np.ndarray:
        """(N, W, D) the last W frames, oldest first (a copy)."""
        return np.roll(self.buf, -(self.head + 1), axis=1)
