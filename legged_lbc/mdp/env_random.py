"""Random numbers per env, keyed by the env's global index: counter-based and vectorized.

Every draw for env i is a hash of (seed, stream, global index of i, the number of draws env i has made on the
stream). An env's numbers therefore depend only on its own history, never on how many envs share its process:
K ranks of N envs (data-parallel training, `learning/distributed.py`) draw what one process with K × N envs
draws (docs/design.md §7). The hash is SplitMix64's finalizer (Steele et al. 2014) over numpy uint64 arrays,
so a draw for any subset of envs is one vectorized call.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

import numpy as np

STREAM_ENV = 0           # initial states, commands, FTG phases
STREAM_RANDOMIZATION = 1  # episode parameters, pushes, observation noise
STREAM_TERRAIN = 2       # tile seeds, categorical terrain parameters
STREAM_LATENCY = 3       # per-episode delays
STREAM_ESTIMATE = 24     # the target world's state-estimate noise

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)

_ENV_OFFSET = [0]


@contextmanager
def global_env_offset(offset: int) -> Iterator[None]:
    """Envs built inside are envs `offset .. offset + N - 1` of a larger set (a rank's share in data-parallel
    training): their random streams and terrain types are those of one process holding all envs."""
    previous, _ENV_OFFSET[0] = _ENV_OFFSET[0], int(offset)
    try:
        yield
    finally:
        _ENV_OFFSET[0] = previous


def current_env_offset() -> int:
    """The global index of the first env built now (0 outside `global_env_offset`)."""
    return _ENV_OFFSET[0]


def _mix(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finalizer (uint64 in, uint64 out; wraps modulo 2**64)."""
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


class EnvRandom:
    """Draws for subsets of `num_envs` envs; each call advances the counters of the envs it draws for."""

    def __init__(self, seed: int, stream: int, num_envs: int, offset: int | None = None) -> None:
        """`offset`: the global index of env 0 (default: `current_env_offset()`)."""
        offset = current_env_offset() if offset is None else int(offset)
        key = _mix(np.array([int(seed) & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64)
                   + np.array([stream + 1], dtype=np.uint64) * _GOLDEN)
        self.num_envs = int(num_envs)
        self._env_keys = _mix(key ^ _mix(np.arange(offset, offset + num_envs, dtype=np.uint64) * _GOLDEN))
        self.counter = np.zeros(num_envs, dtype=np.uint64)
        """(N,) draws made per env."""

    def _bits(self, env_ids: np.ndarray | None, per_env: int) -> np.ndarray:
        if env_ids is None:
            ids = slice(None)
        else:
            ids = np.asarray(env_ids)
            ids = np.flatnonzero(ids) if ids.dtype == bool else ids.astype(np.int64)
        keys = _mix(self._env_keys[ids] + self.counter[ids] * _GOLDEN)
        self.counter[ids] += np.uint64(1)
        cols = (np.arange(1, per_env + 1, dtype=np.uint64) * _M2)[None]
        return _mix(keys[:, None] ^ cols)

    def random(self, env_ids: np.ndarray | None, shape: tuple[int, ...] = ()) -> np.ndarray:
        """Uniform in [0, 1): (len(env_ids), *shape); `env_ids` None: all envs."""
        shape = tuple(shape)
        k = int(np.prod(shape, dtype=np.int64))
        bits = self._bits(env_ids, k)
        return ((bits >> _S11).astype(np.float64) * 2.0 ** -53).reshape(len(bits), *shape)

    def uniform(self, env_ids: np.ndarray | None, low: float | np.ndarray = 0.0, high: float | np.ndarray = 1.0,
                shape: tuple[int, ...] = ()) -> np.ndarray:
        """Uniform in [low, high) (broadcast against (n, *shape))."""
        u = self.random(env_ids, shape)
        return np.asarray(low) + (np.asarray(high) - np.asarray(low)) * u

    def normal(self, env_ids: np.ndarray | None, mean: float | np.ndarray = 0.0, std: float | np.ndarray = 1.0,
               shape: tuple[int, ...] = ()) -> np.ndarray:
        """Gaussian (Box-Muller over two uniforms per number)."""
        shape = tuple(shape)
        u = self.random(env_ids, (2, *shape))
        z = np.sqrt(-2.0 * np.log1p(-u[:, 0])) * np.cos(2.0 * np.pi * u[:, 1])
        return np.asarray(mean) + np.asarray(std) * z

    def integers(self, env_ids: np.ndarray | None, low: int, high: int, shape: tuple[int, ...] = ()) -> np.ndarray:
        """Integers in [low, high)."""
        u = self.random(env_ids, shape)
        return np.minimum(low + np.floor(u * (high - low)).astype(np.int64), high - 1)

    def seeds(self, env_ids: np.ndarray | None) -> np.ndarray:
        """(n,) uint64 seeds for a numpy Generator per env (e.g. a terrain tile's own generator)."""
        return self._bits(env_ids, 1)[:, 0]
