"""Allocation-free float32 inference of a small softsign MLP, for actuator nets evaluated every physics step.

At 3072 rows (256 envs × 12 joints) and width 32 the per-op overhead matters as much as the arithmetic.
The forward runs in numpy (single-threaded BLAS, see legged_lbc/sim/batched.py) into preallocated buffers: torch's
OpenMP pool would otherwise wake up at every physics step, next to the MuJoCo threads. Measured here:
1.15 ms per call through torch with 2 threads vs ~0.2 ms in numpy, 6-32-32-1, 3072 rows.
"""

from __future__ import annotations

import numpy as np
import torch


class FusedSoftsignMLP:
    """y = W_L softsign(… softsign(W_1 x + b_1) …) + b_L for a fixed number of rows; no autograd."""

    def __init__(self, weights: list[torch.Tensor], biases: list[torch.Tensor], num_rows: int) -> None:
        """`weights[k]` has shape (out, in) as in torch.nn.Linear; the last layer must have one output."""
        if weights[-1].shape[0] != 1:
            raise ValueError(f"last layer must have one output, got {tuple(weights[-1].shape)}")
        as_np = lambda t: t.detach().to(torch.float32).numpy()  # noqa: E731
        self.wt = [np.ascontiguousarray(as_np(w).T) for w in weights[:-1]]
        self.b = [as_np(b).reshape(-1).copy() for b in biases[:-1]]
        self.w_last = as_np(weights[-1]).reshape(-1).copy()
        self.b_last = np.float32(as_np(biases[-1]).reshape(-1)[0])
        self.num_rows = num_rows
        self.bufs = [np.empty((num_rows, w.shape[1]), dtype=np.float32) for w in self.wt]
        self.tmps = [np.empty((num_rows, w.shape[1]), dtype=np.float32) for w in self.wt]
        self.out = np.empty(num_rows, dtype=np.float32)

    def __call__(self, x: torch.Tensor | np.ndarray) -> torch.Tensor:
        """x (num_rows, in) float32 → (num_rows,); the result is a reused buffer: copy it before the next call."""
        h = x.numpy() if isinstance(x, torch.Tensor) else x
        for wt, b, buf, tmp in zip(self.wt, self.b, self.bufs, self.tmps):
            np.matmul(h, wt, out=buf)
            buf += b
            np.abs(buf, out=tmp)
            tmp += 1.0
            buf /= tmp
            h = buf
        np.matmul(h, self.w_last, out=self.out)
        self.out += self.b_last
        return torch.from_numpy(self.out)
