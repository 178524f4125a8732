"""Heightfield terrain generators (flat, hills, steps, stairs, slippery_hills), numpy only.

Convention (same as MuJoCo's hfield): `heights[r, c]` is the terrain height (m) at the grid vertex
x = origin[0] + c * cell_size, y = origin[1] + r * cell_size, i.e. rows run along y and columns along x.
The tile is centred on (0, 0). Each generator takes an `np.random.Generator` (a new one per episode gives
a new terrain), its terrain parameters and generator options (from `terrains/<type>.yaml`), and returns a
`Heightfield` with a valid spawn pose and a sampled ground friction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np


@dataclass
class Heightfield:
    """A terrain tile: vertex heights (rows along y, cols along x), spawn pose, friction."""

    heights: np.ndarray                 # (rows, cols) float64, metres
    cell_size: float                    # vertex spacing, m
    origin: np.ndarray                  # (2,) xy of vertex heights[0, 0]; tile centred on (0, 0)
    spawn_xy: np.ndarray                # (2,) robot spawn position
    spawn_z: float                      # max terrain height under the spawn footprint
    spawn_yaw: float = 0.0              # robot spawn heading (rad)
    forward_dir: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0]))  # unit xy, walking direction
    friction: float = 0.7               # sampled ground friction for this episode
    type: str = "flat"
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape  # type: ignore[return-value]

    @property
    def half_extent(self) -> tuple[float, float]:
        """(radius_x, radius_y) of the tile in metres."""
        rows, cols = self.heights.shape
        return (cols - 1) * self.cell_size / 2.0, (rows - 1) * self.cell_size / 2.0

    def xs(self) -> np.ndarray:
        return self.origin[0] + self.cell_size * np.arange(self.heights.shape[1])

    def ys(self) -> np.ndarray:
        return self.origin[1] + self.cell_size * np.arange(self.heights.shape[0])


def _grid(tile_size: float, cell_size: float) -> tuple[int, np.ndarray, np.ndarray]:
    """Vertex count per side and the 1-D vertex coordinates of a square tile centred on 0."""
    if cell_size <= 0 or tile_size <= 0:
        raise ValueError(f"tile_size ({tile_size}) and cell_size ({cell_size}) must be positive")
    n = int(round(tile_size / cell_size)) + 1
    half = (n - 1) * cell_size / 2.0
    coords = -half + cell_size * np.arange(n)
    return n, coords, coords.copy()


def _friction(rng: np.random.Generator, friction: dict[str, float] | None,
              default: tuple[float, float, float] = (0.7, 0.2, 0.1)) -> float:
    mean, std, lo = default
    if friction:
        mean, std, lo = friction.get("mean", mean), friction.get("std", std), friction.get("min", lo)
    return float(max(rng.normal(mean, std), lo))


def _finish(heights: np.ndarray, cell_size: float, xs: np.ndarray, ys: np.ndarray, spawn_xy: tuple[float, float],
            footprint: float, friction: float, type_: str, params: dict[str, Any],
            spawn_yaw: float = 0.0) -> Heightfield:
    """Build the Heightfield; spawn_z = max height within the +-footprint square around spawn_xy."""
    sx, sy = spawn_xy
    mx = np.abs(xs - sx) <= footprint + 1e-9
    my = np.abs(ys - sy) <= footprint + 1e-9
    spawn_z = float(heights[np.ix_(my, mx)].max()) if mx.any() and my.any() else 0.0
    fwd = np.array([np.cos(spawn_yaw), np.sin(spawn_yaw)])
    return Heightfield(heights=heights.astype(np.float64), cell_size=float(cell_size),
                       origin=np.array([xs[0], ys[0]]), spawn_xy=np.array([sx, sy], dtype=np.float64),
                       spawn_z=spawn_z, spawn_yaw=spawn_yaw, forward_dir=fwd, friction=friction,
                       type=type_, params=dict(params))


def flat(rng: np.random.Generator, tile_size: float = 8.0, cell_size: float = 0.1, footprint: float = 0.5,
         friction: dict[str, float] | None = None) -> Heightfield:
    """Flat ground at z = 0."""
    n, xs, ys = _grid(tile_size, cell_size)
    return _finish(np.zeros((n, n)), cell_size, xs, ys, (0.0, 0.0), footprint, _friction(rng, friction), "flat", {})


PERLIN_GRADIENTS = np.array([(1, 1), (-1, 1), (1, -1), (-1, -1), (1, 0), (-1, 0), (1, 0), (-1, 0),
                             (0, 1), (0, -1), (0, 1), (0, -1), (1, 1), (0, -1), (-1, 1), (0, -1)], dtype=np.float64)
"""Ken Perlin's 16 improved-noise gradients in the z = 0 plane (raisim's `PerlinNoise::Grad` sampled at z = 0)."""
_GRADIENT_X = np.ascontiguousarray(PERLIN_GRADIENTS[:, 0])
_GRADIENT_Y = np.ascontiguousarray(PERLIN_GRADIENTS[:, 1])


def _fade(t: np.ndarray) -> np.ndarray:
    """Perlin's quintic fade 6t⁵ − 15t⁴ + 10t³."""
    return t * t * t * (t * (t * 6 - 15) + 10)


def perlin_noise(rng: np.random.Generator, xs: np.ndarray, ys: np.ndarray, frequency: float) -> np.ndarray:
    """2-D Perlin gradient noise on the (ys, xs) grid, lattice spacing 1 / `frequency` m, values in about
    [-1, 1] (0 at lattice points); a random lattice offset and one random gradient per lattice point."""
    u = (xs - xs[0]) * frequency + rng.uniform(0, 1)
    v = (ys - ys[0]) * frequency + rng.uniform(0, 1)
    iu, iv = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - iu, v - iv
    which = rng.integers(0, len(PERLIN_GRADIENTS), size=(iv.max() + 2, iu.max() + 2))

    def corner(du: int, dv: int) -> np.ndarray:
        """Dot product of the lattice corner (iu + du, iv + dv)'s gradient with the offset to each vertex (the
        corner's gradient index gathered rows first, then columns: a 2-D fancy index of the whole grid is ~8x
        slower)."""
        g = which[iv + dv][:, iu + du]
        return _GRADIENT_X[g] * (fu - du)[None, :] + _GRADIENT_Y[g] * (fv - dv)[:, None]

    su, sv = _fade(fu)[None, :], _fade(fv)[:, None]
    c00, c10, c01, c11 = corner(0, 0), corner(1, 0), corner(0, 1), corner(1, 1)
    bottom = c00 + su * (c10 - c00)
    top = c01 + su * (c11 - c01)
    return bottom + sv * (top - bottom)


def fractal_noise(rng: np.random.Generator, xs: np.ndarray, ys: np.ndarray, frequency: float, octaves: int = 5,
                  gain: float = 0.45, lacunarity: float = 3.0) -> np.ndarray:
    """Fractal Perlin noise in [0, 1] as raisim's `TerrainGenerator` (used by Lee et al. 2020) makes it:
    0.5 + 0.5 · Σ gainⁱ · perlin(lacunarityⁱ · frequency · x) / Σ gainⁱ. It is not stretched to fill [0, 1]: a
    tile's peak-to-peak height is about half the full scale."""
    out = np.zeros((len(ys), len(xs)))
    amp, freq, bound = 1.0, frequency, 0.0
    for _ in range(octaves):
        out += amp * perlin_noise(rng, xs, ys, freq)
        bound += amp
        amp *= gain
        freq *= lacunarity
    return 0.5 + 0.5 * out / bound


def hills(rng: np.random.Generator, roughness: float = 0.0, frequency: float = 0.2, amplitude: float = 0.2,
          tile_size: float = 8.0, cell_size: float = 0.05, octaves: int = 5, gain: float = 0.45,
          lacunarity: float = 3.0, footprint: float = 0.5, friction: dict[str, float] | None = None,
          _type: str = "hills") -> Heightfield:
    """Fractal hills: `amplitude` (m) × fractal Perlin noise in [0, 1] at base `frequency` (1/m) — raisim's
    `zScale` convention — plus uniform roughness noise U[-roughness, roughness]; shifted so the smooth surface
    is at z = 0 at the spawn point (0, 0)."""
    n, xs, ys = _grid(tile_size, cell_size)
    smooth = amplitude * fractal_noise(rng, xs, ys, frequency, octaves, gain, lacunarity)
    smooth -= smooth[n // 2, n // 2]
    heights = smooth + rng.uniform(-roughness, roughness, size=smooth.shape)
    params = {"roughness": roughness, "frequency": frequency, "amplitude": amplitude}
    return _finish(heights, cell_size, xs, ys, (0.0, 0.0), footprint, _friction(rng, friction), _type, params)


def slippery_hills(rng: np.random.Generator, roughness: float = 0.0, frequency: float = 0.2, amplitude: float = 0.2,
                   tile_size: float = 8.0, cell_size: float = 0.05, octaves: int = 5, gain: float = 0.45,
                   lacunarity: float = 3.0, footprint: float = 0.5,
                   friction: dict[str, float] | None = None) -> Heightfield:
    """Hills with a low friction, N(0.3, 0.1) clipped >= 0.1 unless `friction` says otherwise."""
    friction = {"mean": 0.3, "std": 0.1, "min": 0.1, **(friction or {})}
    return hills(rng, roughness, frequency, amplitude, tile_size, cell_size, octaves, gain, lacunarity, footprint,
                 friction, _type="slippery_hills")


def steps(rng: np.random.Generator, width: float = 0.5, height: float = 0.05, tile_size: float = 8.0,
          cell_size: float = 0.025, spawn_pad: float = 0.5, footprint: float = 0.5,
          friction: dict[str, float] | None = None) -> Heightfield:
    """Random square blocks of side `width` (rounded to whole cells) with heights U[0, height]; a flat pad
    of half-size `spawn_pad` at z = 0 is cleared around the spawn point (0, 0)."""
    n, xs, ys = _grid(tile_size, cell_size)
    nb = max(1, int(round(width / cell_size)))
    off_r, off_c = rng.integers(0, nb, size=2)
    br = (np.arange(n) + off_r) // nb
    bc = (np.arange(n) + off_c) // nb
    blocks = rng.uniform(0.0, height, size=(br.max() + 1, bc.max() + 1))
    heights = blocks[np.ix_(br, bc)]
    pad_r = np.abs(ys) <= spawn_pad + 1e-9
    pad_c = np.abs(xs) <= spawn_pad + 1e-9
    heights[np.ix_(pad_r, pad_c)] = 0.0
    params = {"width": round(nb * cell_size, 10), "height": height}
    return _finish(heights, cell_size, xs, ys, (0.0, 0.0), footprint, _friction(rng, friction), "steps", params)


def stairs(rng: np.random.Generator, step_width: float = 0.5, step_height: float = 0.02, direction: str = "up",
           tile_size: float = 8.0, cell_size: float = 0.025, spawn_x: float = -3.0, landing: float = 1.0,
           top_landing: float = 1.0, footprint: float = 0.5, friction: dict[str, float] | None = None) -> Heightfield:
    """Straight stairs along +x, full tile width. The robot spawns at (spawn_x, 0) on a flat landing at z = 0
    that extends `landing` m ahead; 'up' climbs, 'down' descends (the spawn landing is then the top).
    Treads are whole cells (width rounded to cell_size); each rise is exactly `step_height`."""
    if direction not in ("up", "down"):
        raise ValueError(f"stairs direction must be 'up' or 'down', got {direction!r}")
    n, xs, ys = _grid(tile_size, cell_size)
    nw = max(1, int(round(step_width / cell_size)))
    j0 = int(np.searchsorted(xs, spawn_x + landing - 1e-9))
    j_top = int(np.searchsorted(xs, xs[-1] - top_landing - 1e-9))
    n_steps = max(1, (j_top - j0) // nw)
    j = np.arange(n)
    level = np.where(j >= j0, np.minimum((j - j0) // nw + 1, n_steps), 0)
    sign = 1.0 if direction == "up" else -1.0
    heights = np.repeat((sign * step_height * level)[None, :], n, axis=0)
    params = {"step_width": round(nw * cell_size, 10), "step_height": step_height, "direction": direction}
    return _finish(heights, cell_size, xs, ys, (spawn_x, 0.0), footprint, _friction(rng, friction), "stairs", params)


GENERATORS: dict[str, Callable[..., Heightfield]] = {
    "flat": flat,
    "hills": hills,
    "slippery_hills": slippery_hills,
    "steps": steps,
    "stairs": stairs,
}
