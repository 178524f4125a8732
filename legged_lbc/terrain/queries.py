"""Vectorised terrain queries over a batch of per-env tiles (numpy, no loop over envs).

Tiles are stacked as `heights (N, rows, cols)` (see `stack_tiles`), with the Heightfield convention
heights[n, r, c] at x = origin[n, 0] + c * cell_size[n], y = origin[n, 1] + r * cell_size[n]. A single
(rows, cols) tile is shared by all envs. Points outside a tile take the height of its nearest edge.
Keep the stacked array C-contiguous (a non-contiguous view is copied on every call).
The env queries terrain through `TerrainQuery`: `HeightfieldTerrain` (per-env tiles) or `FlatTerrain` (a plane).
"""

from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np

from legged_lbc.terrain.generators import Heightfield


def stack_tiles(tiles: Sequence[Heightfield], dtype: type = np.float64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack tiles into (heights (N, R, C), cell_size (N,), origin (N, 2)). Tiles of different shapes are
    edge-padded to the largest one (padding lies outside the tile, where queries clamp to the edge anyway)."""
    rows = max(t.heights.shape[0] for t in tiles)
    cols = max(t.heights.shape[1] for t in tiles)
    out = np.empty((len(tiles), rows, cols), dtype=dtype)
    for i, t in enumerate(tiles):
        r, c = t.heights.shape
        out[i] = np.pad(t.heights, ((0, rows - r), (0, cols - c)), mode="edge") if (r, c) != (rows, cols) else t.heights
    cell = np.array([t.cell_size for t in tiles], dtype=np.float64)
    origin = np.stack([np.asarray(t.origin, dtype=np.float64) for t in tiles])
    return out, cell, origin


def _axis(coord: np.ndarray, lo: np.ndarray | float, inv: np.ndarray | float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell index (clamped to [0, n-2]) and fractional offset along one axis (no size-2 broadcasting: slow)."""
    f = coord - lo
    f *= inv
    np.clip(f, 0.0, n - 1, out=f)
    i = f.astype(np.intp)
    np.minimum(i, n - 2, out=i)
    f -= i
    return i, f


def _cells(heights: np.ndarray, cell_size: float | np.ndarray, origin: np.ndarray | Sequence[float],
           xy: np.ndarray, tile_ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray]:
    """Flat height array, flat index of each point's (r, c) corner, cols, and fractional offsets tx, ty.
    `tile_ids` (n,): xy (n, K, 2) lies on these tiles of `heights` (cell_size and origin given for them)."""
    if heights.ndim == 2:
        heights = heights[None]
    n_tiles, rows, cols = heights.shape
    xy = np.asarray(xy, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    cs = np.asarray(cell_size, dtype=np.float64)
    if origin.ndim == 2:
        ox, oy = origin[:, 0:1], origin[:, 1:2]
    else:
        ox, oy = float(origin[0]), float(origin[1])
    inv = 1.0 / cs[:, None] if cs.ndim == 1 else 1.0 / float(cs)
    ix, tx = _axis(xy[..., 0], ox, inv, cols)
    iy, ty = _axis(xy[..., 1], oy, inv, rows)
    base = iy
    base *= cols
    base += ix
    if tile_ids is not None:
        base += (np.asarray(tile_ids, dtype=np.intp) * (rows * cols))[:, None]
    elif n_tiles > 1:
        if n_tiles != xy.shape[0]:
            raise ValueError(f"{n_tiles} tiles for {xy.shape[0]} envs")
        base += (np.arange(n_tiles, dtype=np.intp) * (rows * cols))[:, None]
    return heights.reshape(-1), base, cols, tx, ty


def _corners(flat: np.ndarray, base: np.ndarray, cols: int) -> np.ndarray:
    """(4, ...) heights at corners (r, c), (r, c+1), (r+1, c), (r+1, c+1); `base` is consumed."""
    buf = np.empty((4,) + base.shape, dtype=flat.dtype)
    for k, step in enumerate((0, 1, cols - 1, 1)):
        if step:
            base += step
        np.take(flat, base, out=buf[k], mode="clip")  # indices are in range; 'clip' avoids buffering
    return buf


def height_at(heights: np.ndarray, cell_size: float | np.ndarray, origin: np.ndarray | Sequence[float],
              xy: np.ndarray, tile_ids: np.ndarray | None = None) -> np.ndarray:
    """Bilinear terrain height (N, K) at points xy (N, K, 2) on tiles heights (N, R, C) or one (R, C).
    `cell_size` is a scalar or (N,), `origin` (2,) or (N, 2). The result has the dtype of `heights`.
    `tile_ids` (n,): the points (n, K, 2) lie on these of the tiles (cell_size and origin (n,) / (n, 2) theirs)."""
    flat, base, cols, tx, ty = _cells(heights, cell_size, origin, xy, tile_ids)
    h = _corners(flat, base, cols)           # in place below, to avoid temporaries (allocation is slow here)
    h[1] -= h[0]
    h[1] *= tx
    h[0] += h[1]                             # along x on row r
    h[3] -= h[2]
    h[3] *= tx
    h[2] += h[3]                             # along x on row r + 1
    h[2] -= h[0]
    h[2] *= ty
    h[0] += h[2]
    return h[0]


def normal_at(heights: np.ndarray, cell_size: float | np.ndarray, origin: np.ndarray | Sequence[float],
              xy: np.ndarray, delta: float | None = None, tile_ids: np.ndarray | None = None) -> np.ndarray:
    """Unit terrain normal (N, K, 3) at xy (N, K, 2). With `delta=None` the gradient is the finite difference
    of the cell's vertices (exact for the bilinear surface); with `delta` (m) it is a central difference of
    `height_at` at +-delta, a smoother estimate across step edges."""
    if delta is None:
        flat, base, cols, tx, ty = _cells(heights, cell_size, origin, xy, tile_ids)
        h00, h01, h10, h11 = _corners(flat, base, cols).astype(np.float64, copy=False)
        cs = np.asarray(cell_size, dtype=np.float64)
        inv = 1.0 / cs[:, None] if cs.ndim == 1 else 1.0 / float(cs)
        dx0, dx1 = h01 - h00, h11 - h10          # x differences on rows r and r + 1
        dy0, dy1 = h10 - h00, h11 - h01          # y differences on columns c and c + 1
        dx1 -= dx0
        dx1 *= ty
        dx0 += dx1
        dy1 -= dy0
        dy1 *= tx
        dy0 += dy1
        gx, gy = dx0, dy0
        gx *= inv
        gy *= inv
    else:
        xy = np.asarray(xy, dtype=np.float64)
        offsets = np.array([[delta, 0.0], [-delta, 0.0], [0.0, delta], [0.0, -delta]])
        pts = (xy[:, :, None, :] + offsets).reshape(xy.shape[0], -1, 2)
        h = height_at(heights, cell_size, origin, pts, tile_ids).reshape(xy.shape[0], xy.shape[1], 4)
        gx = (h[..., 0] - h[..., 1]) / (2 * delta)
        gy = (h[..., 2] - h[..., 3]) / (2 * delta)
    inv_norm = 1.0 / np.sqrt(gx * gx + gy * gy + 1.0)
    out = np.empty(gx.shape + (3,))
    np.multiply(gx, -inv_norm, out=out[..., 0])
    np.multiply(gy, -inv_norm, out=out[..., 1])
    out[..., 2] = inv_norm
    return out


def scan_offsets(radius: float, n: int) -> np.ndarray:
    """(n + 1, 2) offsets: the centre, then n points on a circle of `radius` (angles 2*pi*k/n)."""
    ang = np.arange(n) * 2 * np.pi / n
    return np.concatenate([np.zeros((1, 2)), radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)])


def foot_scan_points(foot_xy: np.ndarray, radius: float, n: int) -> np.ndarray:
    """Scan points (N, F, n + 1, 2) around each foot (N, F, 2): one under the foot and n on a circle (world
    axes: the circle does not turn with the base)."""
    return foot_xy[:, :, None, :] + scan_offsets(radius, n)


class HeightfieldTerrain:
    """Per-env tiles in one preallocated (N, R, C) array; implements the env's `TerrainQuery` protocol
    (`height_at(xy)`, `normal_at(xy)` with xy (N, K, 2)). Call `set(env_id, hf)` at each env reset."""

    def __init__(self, n_envs: int, shape: tuple[int, int], dtype: type = np.float64) -> None:
        self.heights = np.zeros((n_envs,) + tuple(shape), dtype=dtype)
        self.cell_size = np.ones(n_envs)
        self.origin = np.zeros((n_envs, 2))
        self.origin[:] = -0.5 * (np.array(shape[::-1]) - 1)   # placeholder: flat, centred, 1 m cells

    def set(self, env_id: int, hf: Heightfield) -> None:
        """Replace env `env_id`'s tile (edge-padded if smaller than the array's tile shape)."""
        rows, cols = self.heights.shape[1:]
        r, c = hf.heights.shape
        if r > rows or c > cols:
            raise ValueError(f"tile {r}x{c} is larger than the terrain array's {rows}x{cols}")
        self.heights[env_id] = np.pad(hf.heights, ((0, rows - r), (0, cols - c)), mode="edge")
        self.cell_size[env_id] = hf.cell_size
        self.origin[env_id] = hf.origin

    def height_at(self, xy: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        if env_ids is None:
            return height_at(self.heights, self.cell_size, self.origin, xy)
        return height_at(self.heights, self.cell_size[env_ids], self.origin[env_ids], xy, tile_ids=env_ids)

    def normal_at(self, xy: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        if env_ids is None:
            return normal_at(self.heights, self.cell_size, self.origin, xy)
        return normal_at(self.heights, self.cell_size[env_ids], self.origin[env_ids], xy, tile_ids=env_ids)

    def ground_under(self, env_ids: np.ndarray, centres: np.ndarray, radius: np.ndarray | float) -> np.ndarray:
        """(n, F) the highest ground of envs `env_ids` under F discs: centres (n, F, 2), radii `radius` (F,) or a
        scalar; sampled at each centre and four rim points (the spawn check of a foot sphere)."""
        rim = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        r = np.broadcast_to(np.asarray(radius, dtype=float), centres.shape[1:2])
        pts = (centres[:, :, None] + r[None, :, None, None] * rim).reshape(len(env_ids), -1, 2)
        ground = self.height_at(pts, np.asarray(env_ids))
        return ground.reshape(len(env_ids), centres.shape[1], -1).max(axis=2)


class TerrainQuery(Protocol):
    """Vectorized terrain lookups for all envs (each env may own its own tile), or for the envs `env_ids`."""

    def height_at(self, xy: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        """(N, K, 2) world xy → (N, K) terrain height; with `env_ids` (n,), xy (n, K, 2) of those envs."""

    def normal_at(self, xy: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        """(N, K, 2) world xy → (N, K, 3) unit surface normals; `env_ids` as in `height_at`."""


class FlatTerrain:
    """An infinite plane at z = 0."""

    def height_at(self, xy: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        return np.zeros(xy.shape[:-1])

    def normal_at(self, xy: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        n = np.zeros(xy.shape[:-1] + (3,))
        n[..., 2] = 1.0
        return n
