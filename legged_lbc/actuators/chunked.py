"""One actuator instance per physics-thread chunk of envs, so each thread can evaluate its own envs' torques
between its own `mj_step` calls (`BatchedSim.step_in_chunks`) instead of the whole batch waiting at a
barrier in the main thread before every physics step. Actuator state (histories, hidden states) is per env,
so splitting the batch does not change the model."""

from __future__ import annotations

from typing import Callable

import numpy as np

from legged_lbc.actuators.base import Actuator


class ChunkedActuator:
    """`parts[k]` drives envs `chunks[k]` (contiguous ranges covering 0..N-1 in order)."""

    def __init__(self, make_part: Callable[[int], Actuator], chunks: list[range]) -> None:
        """`make_part(n)` builds an actuator for n envs; called once per chunk."""
        self.chunks = chunks
        self.parts = [make_part(len(c)) for c in chunks]
        self._starts = np.array([c.start for c in chunks])

    def reset(self, env_ids: np.ndarray) -> None:
        env_ids = np.asarray(env_ids)
        for part, c in zip(self.parts, self.chunks):
            local = env_ids[(env_ids >= c.start) & (env_ids < c.stop)] - c.start
            if local.size:
                part.reset(local)

    def compute_torque_chunk(self, k: int, q_target: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Torques of chunk k's envs (inputs are that chunk's rows)."""
        return self.parts[k].compute_torque(q_target, q, qd)

    def compute_torque(self, q_target: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The whole batch, chunk after chunk (the Actuator interface)."""
        return np.concatenate([p.compute_torque(q_target[c.start:c.stop], q[c.start:c.stop], qd[c.start:c.stop])
                               for p, c in zip(self.parts, self.chunks)])
