"""The scenery of videos: a texture that makes a heightfield tile's relief readable, and a gradient sky dome
(legged_lbc/eval/video.py puts both into its render model).

* `terrain_texture`: height-coded colour, hill shading, dark step edges, contour lines and a 1 m grid, in the
  layout of MuJoCo's hfield texture mapping (re-made by the renderer when the env's tile changes);
* `add_sky_dome` / `fill_sky_texture`: an unlit gradient-textured sphere seen from inside, instead of MuJoCo's
  skybox (cheaper on llvmpipe).
"""

from __future__ import annotations

import mujoco
import numpy as np

TERRAIN_TEXTURE_SIZE = 1024


_PALETTE = np.array([   # height-coded colour, low → high: slate, sage, sand, pale stone
    [0.36, 0.45, 0.55],
    [0.50, 0.60, 0.52],
    [0.78, 0.72, 0.55],
    [0.90, 0.87, 0.80],
])


def _bilinear(heights: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """heights (rows, cols) sampled at fractional grid coordinates gx (cols axis, (W,)) × gy (rows, (H,))."""
    rows, cols = heights.shape
    gx, gy = np.clip(gx, 0, cols - 1), np.clip(gy, 0, rows - 1)
    x0, y0 = np.minimum(gx.astype(int), cols - 2), np.minimum(gy.astype(int), rows - 2)
    fx, fy = gx - x0, gy - y0
    top = heights[y0][:, x0] * (1 - fx) + heights[y0][:, x0 + 1] * fx
    bottom = heights[y0 + 1][:, x0] * (1 - fx) + heights[y0 + 1][:, x0 + 1] * fx
    return top * (1 - fy)[:, None] + bottom * fy[:, None]


def _nice_interval(span: float) -> float:
    """A contour interval giving at most 8 levels over `span` metres (at least 5 cm)."""
    for step in (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0):
        if span / step <= 8:
            return step
    return 5.0


def terrain_texture(hf, size: int = TERRAIN_TEXTURE_SIZE) -> np.ndarray:
    """(size, size, 3) uint8 image of a `Heightfield` for MuJoCo's hfield texture mapping (image row 0 at +y,
    column 0 at -x): colour by height, hill shading (light from the north-west), dark steep faces (step
    risers and edges), thin contour lines on slopes and a light 1 m grid."""
    rx, ry = hf.half_extent
    x = -rx + 2 * rx * (np.arange(size) + 0.5) / size
    y = ry - 2 * ry * (np.arange(size) + 0.5) / size
    h = _bilinear(np.asarray(hf.heights, float), (x - hf.origin[0]) / hf.cell_size, (y - hf.origin[1]) / hf.cell_size)
    texel_x, texel_y = 2 * rx / size, 2 * ry / size
    dzdy, dzdx = np.gradient(h, -texel_y, texel_x)
    slope = np.hypot(dzdx, dzdy)
    lo, hi = float(h.min()), float(h.max())
    span = max(hi - lo, 0.5)
    t = np.clip((h - lo) / span, 0.0, 1.0) * (len(_PALETTE) - 1)
    k = np.minimum(t.astype(int), len(_PALETTE) - 2)
    f = (t - k)[..., None]
    rgb = _PALETTE[k] * (1 - f) + _PALETTE[k + 1] * f
    sun = np.array([-0.5, 0.5, 1.0]) / np.sqrt(1.5)                 # from the north-west, 55° up
    normal_z = 1.0 / np.sqrt(1.0 + slope ** 2)
    lambert = (-dzdx * sun[0] - dzdy * sun[1] + sun[2]) * normal_z
    rgb *= np.clip(0.55 + 0.45 * lambert / sun[2], 0.45, 1.15)[..., None]
    steep = np.clip((slope - 0.6) / 0.8, 0.0, 1.0)[..., None]      # risers, step edges, cliffs
    rgb = rgb * (1 - 0.65 * steep)
    interval = _nice_interval(hi - lo)
    level = h / interval
    dist = np.abs(level - np.round(level)) * interval / np.maximum(slope * min(texel_x, texel_y), 1e-9)
    contour = np.clip(1.2 - dist, 0.0, 1.0) * ((slope > 0.03) & (slope < 0.6))   # ~1.5 texels wide
    rgb *= (1 - 0.2 * contour)[..., None]
    gx, gy = np.abs(x - np.round(x)) / texel_x, np.abs(y - np.round(y)) / texel_y   # 1 m grid, ~3 texels
    grid = np.maximum(np.clip(1.5 - gx, 0, 1)[None, :], np.clip(1.5 - gy, 0, 1)[:, None])
    rgb *= (1 - 0.3 * grid)[..., None]
    return (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)


# ---------------------------------------------------------------------------------------------- sky
SKY_ROWS = 64
SKY_GAIN = 0.6   # the dome is lit too (headlight ambient and diffuse on top of its emission): keep its colours
_SKY = np.array([   # (elevation deg, rgb): below the horizon a pale haze, then light to deeper blue
    [-90.0, 0.80, 0.82, 0.84],
    [-2.0, 0.86, 0.89, 0.92],
    [3.0, 0.88, 0.92, 0.97],
    [25.0, 0.68, 0.79, 0.92],
    [90.0, 0.45, 0.62, 0.86],
])


def _sphere_inside(n_az: int = 32, n_el: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit UV sphere seen from inside: vertices, texture coordinates (v = elevation), inward-facing triangles."""
    el = np.linspace(-np.pi / 2, np.pi / 2, n_el + 1)
    az = np.linspace(0.0, 2 * np.pi, n_az + 1)
    e, a = np.meshgrid(el, az, indexing="ij")
    verts = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)
    tex = np.stack([a / (2 * np.pi), (e + np.pi / 2) / np.pi], -1).reshape(-1, 2)
    i, j = np.meshgrid(np.arange(n_el), np.arange(n_az), indexing="ij")
    p = (i * (n_az + 1) + j).ravel()
    faces = np.concatenate([np.stack([p, p + n_az + 1, p + 1], 1), np.stack([p + 1, p + n_az + 1, p + n_az + 2], 1)])
    return verts, tex, faces


def add_sky_dome(spec: mujoco.MjSpec, radius: float) -> None:
    """A mocap body `sky_dome` with an unlit, gradient-textured sphere seen from inside: the background at a
    fraction of the cost of MuJoCo's skybox on llvmpipe (which samples a cube map on every background pixel:
    ~6-10 ms of a 640x480 frame, the dome ~2 ms). Call `fill_sky_texture` on the compiled model."""
    verts, tex, faces = _sphere_inside()
    mesh = spec.add_mesh(name="sky_dome", uservert=verts.ravel().tolist(), usertexcoord=tex.ravel().tolist(),
                         userface=faces.ravel().tolist())
    mesh.scale = [radius] * 3
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    spec.add_texture(name="sky_dome", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                     rgb1=[0.7, 0.8, 0.9], width=2, height=SKY_ROWS)
    spec.add_material(name="sky_dome", textures=["", "sky_dome"], emission=1.0, specular=0.0, shininess=0.0,
                      rgba=[SKY_GAIN, SKY_GAIN, SKY_GAIN, 1.0])
    body = spec.worldbody.add_body(name="sky_dome", mocap=True)
    geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="sky_dome", material="sky_dome")
    geom.contype, geom.conaffinity, geom.group = 0, 0, 0
    geom.density, geom.mass = 0.0, 0.0


def fill_sky_texture(model: mujoco.MjModel) -> None:
    """Write the dome's gradient (before the render context is made, or upload it afterwards)."""
    t = model.texture("sky_dome").id
    rows, cols = int(model.tex_height[t]), int(model.tex_width[t])
    elevation = 90.0 - 180.0 * (np.arange(rows) + 0.5) / rows        # texture row 0 is the top (v = 1)
    rgb = np.stack([np.interp(elevation, _SKY[:, 0], _SKY[:, c]) for c in (1, 2, 3)], -1)
    img = np.repeat((rgb * 255 + 0.5).astype(np.uint8)[:, None], cols, axis=1)
    adr = int(model.tex_adr[t])
    model.tex_data[adr:adr + img.size] = img.ravel()
