"""Videos of an env that a person wants to watch, rendered fast on software EGL (llvmpipe).

`EnvRenderer` films one env of a `LeggedEnv` from a *render model*: the env's robot (and terrain geom) built
again by `build_spec`, compiled for rendering only, so training and evaluation models are never touched (their
rollouts stay those of evaluate.py). It adds

* the robot's real meshes where the robot package ships them (example-robot-data's ANYmal C: COLLADA .dae
  with .jpg textures), converted once with pycollada into .obj/.png files cached under
  ~/.cache/legged_lbc/meshes and attached as visual-only geoms (no collisions, no mass) at the URDF's visual
  origins; the collision primitives are hidden. Without pycollada or the meshes: the primitive look, with a
  one-line warning;
* on heightfield terrain, a per-tile texture: height-coded colour, hill shading, dark step edges, contour lines
  and a 1 m grid, so relief reads at a glance (re-made when the env's tile changes);
* a camera that follows the base smoothly, and an overlay: green arrow = commanded, blue arrow = measured base
  velocity (horizontal), with the numbers as text;
* a gradient sky dome instead of MuJoCo's skybox (cheaper on llvmpipe, see `add_sky_dome`).

Each frame copies the env's qpos (mapped by joint names) into the render model's MjData and runs only the
kinematics. What keeps a frame cheap on llvmpipe (no multisampling, no shadow pass, no reflection) is set,
with its measurements, in `_add_visual_style` (legged_lbc/sim/robot.py); at 640x480 a frame costs ~20-30 ms
on the 2-core CPU with the meshes (simplified to 25k triangles) and the overlay.
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from legged_lbc.sim.assets import find_urdf
from legged_lbc.sim.robot import build_spec

MESH_GROUP = 2           # visual meshes (shown by default)
HIDDEN_GROUP = 3         # collision primitives of the robot when meshes are shown (hidden by default)
CONVERTER_VERSION = 1    # bump to invalidate cached conversions
MESH_CLUSTER_M = 0.005   # mesh simplification for rendering (vertex clustering): 57k → 25k triangles
MESH_TEXTURE_SIZE = 512  # the package's 2048² textures, downscaled: sharp enough at 640x480, 16x less memory
TERRAIN_TEXTURE_SIZE = 1024
CMD_RGBA = (0.15, 0.8, 0.2, 1.0)
MEAS_RGBA = (0.2, 0.45, 1.0, 1.0)


def cache_dir() -> Path:
    """~/.cache/legged_lbc (or $XDG_CACHE_HOME/legged_lbc)."""
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / "legged_lbc"


# ---------------------------------------------------------------------------------------------- robot meshes
@dataclass
class VisualMesh:
    """One URDF <visual> mesh: the link it belongs to, the mesh file, its origin in the link frame and scale."""

    link: str
    file: Path
    pos: np.ndarray
    quat: np.ndarray      # wxyz
    scale: np.ndarray


def rpy_to_quat(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes X, Y, Z) → MuJoCo quaternion wxyz."""
    r, p, y = (0.5 * float(a) for a in rpy)
    qx = np.array([math.cos(r), math.sin(r), 0.0, 0.0])
    qy = np.array([math.cos(p), 0.0, math.sin(p), 0.0])
    qz = np.array([math.cos(y), 0.0, 0.0, math.sin(y)])
    out, tmp = np.zeros(4), np.zeros(4)
    mujoco.mju_mulQuat(tmp, qz, qy)
    mujoco.mju_mulQuat(out, tmp, qx)
    return out


def urdf_visual_meshes(urdf: Path) -> list[VisualMesh]:
    """The mesh visuals of a URDF; `package://` paths are resolved against the folders above the URDF."""
    urdf = Path(urdf)
    out = []
    for link in ET.parse(urdf).getroot().iter("link"):
        for vis in link.findall("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            origin = vis.find("origin")
            xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
            rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
            scale = [float(v) for v in mesh.get("scale", "1 1 1").split()]
            out.append(VisualMesh(link.get("name"), _resolve_mesh_path(urdf, mesh.get("filename")), np.array(xyz),
                                  rpy_to_quat(rpy), np.array(scale if len(scale) == 3 else scale * 3)))
    return out


def _resolve_mesh_path(urdf: Path, filename: str) -> Path:
    if filename.startswith("file://"):
        return Path(filename[len("file://"):])
    if not filename.startswith("package://"):
        return (urdf.parent / filename).resolve()
    rel = Path(filename[len("package://"):])      # <package>/<path inside it>
    for parent in urdf.parents:                   # the folder holding <package>, or the package itself
        for candidate in (parent / rel, parent / Path(*rel.parts[1:])):
            if candidate.is_file():
                return candidate
    return urdf.parent / Path(*rel.parts[1:])     # missing: reported by the caller


@dataclass
class ConvertedPart:
    """One material's triangles of a converted mesh: an .obj, and a .png texture or a flat colour."""

    obj: Path
    texture: Path | None
    rgba: tuple[float, float, float, float]


def convert_mesh(src: Path, cache: Path | None = None, cluster: float = MESH_CLUSTER_M) -> list[ConvertedPart]:
    """A .dae/.obj/.stl mesh as MuJoCo-readable parts. .obj and .stl are used as they are (untextured); .dae
    is converted with pycollada (one .obj per material, textures as downscaled .png), simplified by vertex
    clustering with cubes of `cluster` metres (0: not at all), cached by content hash. Raises ImportError
    without pycollada and FileNotFoundError for a missing file."""
    src = Path(src)
    if not src.is_file():
        raise FileNotFoundError(f"mesh {src} not found")
    if src.suffix.lower() in (".obj", ".stl"):
        return [ConvertedPart(src, None, (0.5, 0.5, 0.55, 1.0))]
    if src.suffix.lower() != ".dae":
        raise ValueError(f"unsupported mesh format {src.suffix} ({src})")
    digest = hashlib.sha1(src.read_bytes()).hexdigest()[:12]
    folder = (cache or cache_dir() / "meshes") / f"{src.stem}-{digest}-c{cluster * 1e3:g}mm-v{CONVERTER_VERSION}"
    index = folder / "parts.txt"
    if index.is_file():
        parts = _read_index(folder, index)
        if all(p.obj.is_file() and (p.texture is None or p.texture.is_file()) for p in parts):
            return parts
    import collada  # noqa: F401  (ImportError → the caller's fallback)

    folder.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():     # pycollada builds numpy.matrix objects (PendingDeprecationWarning)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        parts = _convert_collada(src, folder, cluster)
    tmp = index.with_suffix(".tmp")
    tmp.write_text("".join(f"{p.obj.name}\t{p.texture.name if p.texture else '-'}\t"
                           f"{' '.join(f'{c:.6g}' for c in p.rgba)}\n" for p in parts))
    tmp.replace(index)     # written last: a half-finished conversion is redone
    return parts


def _read_index(folder: Path, index: Path) -> list[ConvertedPart]:
    parts = []
    for line in index.read_text().splitlines():
        obj, tex, rgba = line.split("\t")
        parts.append(ConvertedPart(folder / obj, None if tex == "-" else folder / tex,
                                   tuple(float(c) for c in rgba.split())))
    return parts


def _cluster_vertices(acc: dict, cell: float) -> None:
    """Simplify a part for rendering by vertex clustering: vertices within one `cell`-sized cube merge into
    their mean, triangles that collapse are dropped. Texture coordinates and normals stay per corner."""
    v = np.concatenate(acc["v"])
    _, inv, counts = np.unique(np.floor(v / cell).astype(np.int64), axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, inv, v)
    acc["v"] = [merged / counts[:, None]]
    faces = []
    for vi, ti, ni in acc["f"]:
        g = inv[vi]
        keep = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
        faces.append((g[keep], None if ti is None else ti[keep], None if ni is None else ni[keep]))
    acc["f"] = faces


def _convert_collada(src: Path, folder: Path, cluster: float = 0.0) -> list[ConvertedPart]:
    import collada
    from PIL import Image

    doc = collada.Collada(str(src), ignore=[collada.common.DaeUnsupportedError, collada.common.DaeBrokenRefError])
    unit = float(doc.assetInfo.unitmeter or 1.0)
    up = doc.assetInfo.upaxis
    to_z_up = {"Y_UP": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),
               "X_UP": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)}.get(up, np.eye(3))
    by_material: dict[str, dict] = {}
    for geom in doc.scene.objects("geometry"):
        for prim in geom.primitives():
            if isinstance(prim, collada.polylist.BoundPolylist):
                prim = prim.triangleset()
            if not isinstance(prim, collada.triangleset.BoundTriangleSet) or len(prim) == 0:
                continue
            key = prim.material.id if prim.material is not None else "default"
            acc = by_material.setdefault(key, {"material": prim.material, "v": [], "vt": [], "vn": [], "f": []})
            nv, nt, nn = (sum(len(a) for a in acc[k]) for k in ("v", "vt", "vn"))
            acc["v"].append((np.asarray(prim.vertex, float) * unit) @ to_z_up.T)
            vi = np.asarray(prim.vertex_index, int) + nv
            ti = ni = None
            if prim.texcoordset and prim.texcoord_indexset and len(prim.texcoordset[0]):
                acc["vt"].append(np.asarray(prim.texcoordset[0], float)[:, :2])
                ti = np.asarray(prim.texcoord_indexset[0], int) + nt
            if prim.normal is not None and prim.normal_index is not None and len(prim.normal):
                acc["vn"].append(np.asarray(prim.normal, float) @ to_z_up.T)
                ni = np.asarray(prim.normal_index, int) + nn
            acc["f"].append((vi, ti, ni))
    parts = []
    if cluster > 0:
        for acc in by_material.values():
            _cluster_vertices(acc, cluster)
    for k, (key, acc) in enumerate(by_material.items()):
        textured = all(ti is not None for _, ti, _ in acc["f"])
        normals = all(ni is not None for _, _, ni in acc["f"])
        obj = folder / f"part{k}.obj"
        lines = [f"# {src.name} material {key} (converted by legged_lbc.eval.video)\n"]
        lines += [f"v {x:.6g} {y:.6g} {z:.6g}\n" for x, y, z in np.concatenate(acc["v"])]
        if textured:
            lines += [f"vt {u:.6g} {v:.6g}\n" for u, v in np.concatenate(acc["vt"])]
        if normals:
            lines += [f"vn {x:.5g} {y:.5g} {z:.5g}\n" for x, y, z in np.concatenate(acc["vn"])]
        for vi, ti, ni in acc["f"]:
            cols = [vi + 1]
            if textured or normals:
                cols.append(ti + 1 if textured else None)
            if normals:
                cols.append(ni + 1)
            for t in range(len(vi)):
                corners = []
                for c in range(3):
                    idx = [str(col[t, c]) if col is not None else "" for col in cols]
                    corners.append("/".join(idx))
                lines.append("f " + " ".join(corners) + "\n")
        obj.write_text("".join(lines))
        texture, rgba = None, (0.6, 0.6, 0.62, 1.0)
        effect = getattr(acc["material"], "effect", None)
        diffuse = getattr(effect, "diffuse", None)
        if isinstance(diffuse, collada.material.Map) and textured:
            image = diffuse.sampler.surface.image
            path = Path(image.path) if image.path else None
            if path is not None and not path.is_absolute():
                path = src.parent / path
            if path is not None and path.is_file():
                texture = folder / f"part{k}.png"
                with Image.open(path) as im:
                    im = im.convert("RGB")
                    if max(im.size) > MESH_TEXTURE_SIZE:
                        im = im.resize((MESH_TEXTURE_SIZE, MESH_TEXTURE_SIZE), Image.LANCZOS)
                    im.save(texture)
                rgba = (1.0, 1.0, 1.0, 1.0)
        elif isinstance(diffuse, tuple) and len(diffuse) >= 3:
            rgba = tuple(float(c) for c in diffuse[:3]) + (1.0,)
        parts.append(ConvertedPart(obj, texture, rgba))
    return parts


def add_robot_meshes(spec: mujoco.MjSpec, urdf: Path, cache: Path | None = None) -> int:
    """Add the URDF's visual meshes to `spec` as visual-only geoms (group MESH_GROUP, no contacts, no mass) on
    the bodies of their links, and hide the robot's other geoms (group HIDDEN_GROUP). Returns the number of
    mesh geoms added; 0 (spec unchanged, one warning) if the URDF has none that can be loaded."""
    visuals = [v for v in urdf_visual_meshes(urdf) if _has_body(spec, v.link)]
    if not visuals:
        warnings.warn(f"{Path(urdf).name} has no visual meshes: rendering the collision primitives", stacklevel=2)
        return 0
    try:
        converted = {v.file: convert_mesh(v.file, cache) for v in visuals}
    except ImportError:
        warnings.warn("pycollada is not installed (pip install pycollada): rendering the robot's collision "
                      "primitives instead of its meshes", stacklevel=2)
        return 0
    except (OSError, ValueError, RuntimeError) as exc:
        warnings.warn(f"cannot load the robot's meshes ({exc}): rendering its collision primitives", stacklevel=2)
        return 0
    for body in spec.bodies:
        if body.name != "world":
            for geom in body.geoms:
                geom.group = HIDDEN_GROUP
    assets: dict[Path, str] = {}
    count = 0
    for v in visuals:
        body = spec.body(v.link)
        for part in converted[v.file]:
            key = part.obj
            if key not in assets:
                name = f"vis_{v.file.stem}_{part.obj.stem}_{len(assets)}"
                mesh = spec.add_mesh(name=name, file=str(part.obj))
                mesh.scale = v.scale
                mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
                if part.texture is not None:
                    spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(part.texture))
                spec.add_material(name=name, rgba=list(part.rgba), specular=0.3, shininess=0.4,
                                  textures=["", name if part.texture is not None else ""])
                assets[key] = name
            name = assets[key]
            geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, material=name,
                                 pos=v.pos, quat=v.quat)
            geom.contype, geom.conaffinity, geom.group = 0, 0, MESH_GROUP
            geom.density, geom.mass = 0.0, 0.0
            count += 1
    return count


def _has_body(spec: mujoco.MjSpec, name: str) -> bool:
    return any(b.name == name for b in spec.bodies)


# ---------------------------------------------------------------------------------------------- terrain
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


# ---------------------------------------------------------------------------------------------- renderer
class EnvRenderer:
    """Renders env `env_id` of a `LeggedEnv` into RGB frames (height, width, 3) from its own render model."""

    def __init__(self, env, env_id: int = 0, width: int = 640, height: int = 480, meshes: bool = True,
                 overlay: bool = True, distance: float = 2.5, elevation: float = -20.0, azimuth: float = 120.0,
                 mesh_cache: Path | None = None, frame_dt: float | None = None) -> None:
        """`frame_dt`: simulated seconds between two `render` calls (default: the env's policy step), for the
        camera's and the measured velocity's smoothing."""
        self.env, self.k = env, int(env_id)
        self.frame_dt = float(frame_dt or env.dt)
        self.width, self.height, self.overlay = int(width), int(height), overlay
        env_model = env.sim.models[self.k]
        self.heightfield = bool(getattr(env.terrain_stage, "heightfield", False))
        # The env's robot as its terrain stage builds it (MjSpec.copy() of the env's spec loses its materials
        # in MuJoCo 4.0.1), plus the visuals.
        spec = build_spec(env.robot.cfg, env.robot.sim_cfg, with_floor=not self.heightfield)
        if self.heightfield:
            env.terrain_stage.add_to_spec(spec)
        self.num_mesh_geoms = add_robot_meshes(spec, find_urdf(env.robot.cfg.urdf), mesh_cache) if meshes else 0
        if self.heightfield:
            hname = env_model.hfield(env.terrain_stage.hfield_id).name
            n = TERRAIN_TEXTURE_SIZE
            spec.add_texture(name="terrain_map", type=mujoco.mjtTexture.mjTEXTURE_2D,
                             builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT, rgb1=[0.6, 0.6, 0.6], width=n, height=n)
            spec.add_material(name="terrain_map", textures=["", "terrain_map"], specular=0.1, shininess=0.1,
                              reflectance=0.0)
            for geom in spec.worldbody.geoms:
                if geom.type == mujoco.mjtGeom.mjGEOM_HFIELD and geom.hfieldname == hname:
                    geom.material = "terrain_map"
        spec.visual.global_.offwidth, spec.visual.global_.offheight = self.width, self.height
        zfar = env_model.vis.map.zfar * env_model.stat.extent
        add_sky_dome(spec, radius=min(40.0, 0.4 * zfar))
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        m.stat.extent, m.stat.center = env_model.stat.extent, env_model.stat.center   # without the dome's size
        fill_sky_texture(m)
        self.dome_mocap = int(m.body_mocapid[m.body("sky_dome").id])
        for i in range(m.nlight):     # the sun from one side, not straight down: slopes and risers differ in brightness
            if m.light_type[i] == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL:
                d = np.array([0.35, -0.45, -1.0])
                m.light_dir[i] = d / np.linalg.norm(d)
        self._qpos_map = _joint_qpos_map(env_model, m)
        self.base_id = m.body(env.robot.cfg.base_body).id
        self._base_qpos = int(m.jnt_qposadr[m.body_jntadr[self.base_id]])
        if self.heightfield:
            self.hfield_id = m.hfield(env_model.hfield(env.terrain_stage.hfield_id).name).id
            self.tex_id = m.texture("terrain_map").id
        self._shown_tile = None

        self._gl = mujoco.GLContext(self.width, self.height)
        self._gl.make_current()
        scale = mujoco.mjtFontScale.mjFONTSCALE_100 if self.height < 400 else (
            mujoco.mjtFontScale.mjFONTSCALE_150 if self.height < 900 else mujoco.mjtFontScale.mjFONTSCALE_200)
        self._con = mujoco.MjrContext(m, scale.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self.scene = mujoco.MjvScene(m, maxgeom=2000)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0     # the dome instead
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance, self.camera.elevation = distance, elevation
        self.azimuth_offset = azimuth
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._buf = np.empty((self.height, self.width, 3), np.uint8)
        self._lookat: np.ndarray | None = None
        self._heading: np.ndarray | None = None
        self._meas = np.zeros(3)
        self._lookat_reset = True

    # -------------------------------------------------------------- per frame
    def render(self) -> np.ndarray:
        """The env's current state as an RGB image (height, width, 3) uint8."""
        env, k, m, d = self.env, self.k, self.model, self.data
        self._gl.make_current()
        if self.heightfield:
            tile = env.terrain_stage.tiles[k]
            if tile is not None and tile is not self._shown_tile:
                self.show_tile(tile)
        src, dst = self._qpos_map
        d.qpos[dst] = env.sim.qpos[k][src]
        self._update_camera()
        d.mocap_pos[self.dome_mocap] = self.camera.lookat
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_camlight(m, d)
        mujoco.mjv_updateScene(m, d, self.option, None, self.camera, mujoco.mjtCatBit.mjCAT_ALL.value, self.scene)
        cmd, meas = self._velocities()
        if self.overlay:
            self._add_arrows(cmd, meas)
        mujoco.mjr_render(self._rect, self.scene, self._con)
        if self.overlay:
            self._draw_text(cmd, meas)
        mujoco.mjr_readPixels(self._buf, None, self._rect, self._con)
        return np.flipud(self._buf)

    def show_tile(self, tile) -> None:
        """Write the env's heightfield tile and its texture into the render model and upload both."""
        from legged_lbc.terrain import update_heightfield

        update_heightfield(self.model, self.hfield_id, tile, set_friction=False)
        m, t = self.model, self.tex_id
        adr, n = int(m.tex_adr[t]), int(m.tex_width[t] * m.tex_height[t] * m.tex_nchannel[t])
        m.tex_data[adr:adr + n] = terrain_texture(tile, int(m.tex_width[t])).ravel()
        self._gl.make_current()
        mujoco.mjr_uploadHField(m, self._con, self.hfield_id)
        mujoco.mjr_uploadTexture(m, self._con, t)
        self._shown_tile = tile
        self._lookat = None    # a new episode: the camera jumps to the robot

    def _update_camera(self) -> None:
        """Look at the base, low-pass filtered (0.25 s) and with the view turning after its heading (1.5 s)."""
        q = self.data.qpos[self._base_qpos:self._base_qpos + 7]   # the free joint: pos, quat (wxyz)
        pos = q[:3].copy()
        w, x, y, z = q[3:7]
        x_axis = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z)])
        heading = x_axis / max(np.linalg.norm(x_axis), 1e-9)
        dt = self.frame_dt
        self._lookat_reset = self._lookat is None or np.linalg.norm(pos - self._lookat) > 1.5
        if self._lookat_reset:
            self._lookat, self._heading = pos, heading
        else:
            self._lookat = self._lookat + min(1.0, dt / 0.25) * (pos - self._lookat)
            h = self._heading + min(1.0, dt / 1.5) * (heading - self._heading)
            self._heading = h / max(np.linalg.norm(h), 1e-9)
        self.camera.lookat[:] = self._lookat
        self.camera.azimuth = math.degrees(math.atan2(self._heading[1], self._heading[0])) + self.azimuth_offset

    def _velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """Commanded (vx, vy, wz; vx, vy in the heading frame) and measured base velocity (world vx, vy and wz),
        the measured one low-pass filtered over 0.2 s (the trot's within-stride swings are ~±0.2 m/s)."""
        env, k = self.env, self.k
        cmd = np.asarray(env.commands.commands[k], float)
        meas = np.array([env.state.lin_vel_w[k, 0], env.state.lin_vel_w[k, 1], env.state.ang_vel_b[k, 2]], float)
        if self._lookat_reset:
            self._meas = meas
        self._meas = self._meas + min(1.0, self.frame_dt / 0.2) * (meas - self._meas)
        return cmd, self._meas

    def _yaw(self) -> float:
        w, x, y, z = self.data.qpos[self._base_qpos + 3:self._base_qpos + 7]
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def _add_arrows(self, cmd: np.ndarray, meas: np.ndarray) -> None:
        """Green: the command, blue: the measured velocity; horizontal arrows from 0.4 m above the base."""
        yaw = self._yaw()
        c, s = math.cos(yaw), math.sin(yaw)
        cmd_w = np.array([c * cmd[0] - s * cmd[1], s * cmd[0] + c * cmd[1]])
        start = self.data.qpos[self._base_qpos:self._base_qpos + 3] + np.array([0.0, 0.0, 0.4])
        for vec, rgba, dz in ((cmd_w, CMD_RGBA, 0.0), (meas[:2], MEAS_RGBA, 0.06)):
            if np.linalg.norm(vec) < 0.03 or self.scene.ngeom >= self.scene.maxgeom:
                continue
            g = self.scene.geoms[self.scene.ngeom]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                                np.array(rgba, np.float32))
            a = start + np.array([0.0, 0.0, dz])
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, 0.02, a, a + np.array([vec[0], vec[1], 0.0]))
            self.scene.ngeom += 1

    def overlay_lines(self, cmd: np.ndarray, meas: np.ndarray) -> list[str]:
        """The overlay's two text lines (command, measurement); vx, vy in the heading frame."""
        yaw = self._yaw()
        c, s = math.cos(yaw), math.sin(yaw)
        mx, my = c * meas[0] + s * meas[1], -s * meas[0] + c * meas[1]
        return [f"cmd  {math.hypot(cmd[0], cmd[1]):.2f} m/s   vx {cmd[0]:+.2f}  vy {cmd[1]:+.2f}  wz {cmd[2]:+.2f}",
                f"meas {math.hypot(mx, my):.2f} m/s   vx {mx:+.2f}  vy {my:+.2f}  wz {meas[2]:+.2f}"]

    def _draw_text(self, cmd: np.ndarray, meas: np.ndarray) -> None:
        lines = list(zip(self.overlay_lines(cmd, meas), (CMD_RGBA, MEAS_RGBA)))
        font = mujoco.mjtFont.mjFONT_NORMAL
        line_h = 1.35 * self._con.charHeight / self.height
        char_w = self._con.charWidth
        box_w = min(1.0, max(sum(int(char_w[min(ord(ch), 126)]) for ch in t) for t, _ in lines) / self.width + 0.03)
        box_h = max(1, int(self.height * (line_h * len(lines) + 0.02)))
        box = mujoco.MjrRect(0, self.height - box_h, max(1, int(box_w * self.width)), box_h)
        mujoco.mjr_rectangle(box, 0.0, 0.0, 0.0, 0.45)   # also sets the viewport mjr_text's coordinates refer to
        for i, (text, rgba) in enumerate(lines):
            r, g, b = (min(1.0, c + 0.25) for c in rgba[:3])
            y = (box_h - line_h * self.height * (i + 1)) / box_h
            mujoco.mjr_text(font.value, text, self._con, 0.012 * self.width / box.width, y, r, g, b)

    def close(self) -> None:
        if self._con is not None:
            self._gl.make_current()
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> "EnvRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _joint_qpos_map(src: mujoco.MjModel, dst: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(src qpos indices, dst qpos indices) of the joints the two models share by name."""
    sizes = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4}
    a, b = [], []
    for j in range(dst.njnt):
        name = dst.joint(j).name
        try:
            i = src.joint(name).id
        except KeyError:
            continue
        if src.jnt_type[i] != dst.jnt_type[j]:
            continue
        n = sizes.get(int(dst.jnt_type[j]), 1)
        a.extend(range(src.jnt_qposadr[i], src.jnt_qposadr[i] + n))
        b.extend(range(dst.jnt_qposadr[j], dst.jnt_qposadr[j] + n))
    return np.array(a, dtype=int), np.array(b, dtype=int)


class VideoWriter:
    """H.264 MP4 (yuv420p, plays everywhere) via imageio-ffmpeg. x264's `veryfast` preset: 7 instead of 18 ms
    of CPU per 640x480 frame (measured; the encoder runs beside the renderer on the same 2 cores) for a 3 %
    larger file."""

    def __init__(self, path: str | Path, fps: float, quality: float = 7, preset: str = "veryfast") -> None:
        import imageio.v2 as imageio

        self.path, self.frames = str(path), 0
        self._writer = imageio.get_writer(self.path, fps=fps, codec="libx264", quality=quality,
                                          macro_block_size=8, pixelformat="yuv420p",
                                          ffmpeg_params=["-preset", preset])

    def append(self, frame: np.ndarray) -> None:
        self._writer.append_data(frame)
        self.frames += 1

    def close(self) -> None:
        self._writer.close()
