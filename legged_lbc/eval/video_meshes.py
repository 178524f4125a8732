"""The robot's real meshes for videos: a URDF's <visual> meshes converted once into MuJoCo-readable files and
attached to a render model as visual-only geoms (legged_lbc/eval/video.py builds the render model).

example-robot-data's ANYmal C ships COLLADA .dae meshes with .jpg textures, which MuJoCo cannot read. They are
converted with pycollada into one .obj per material (+ a downscaled .png texture), simplified by vertex
clustering (57k → 25k triangles), and cached by content hash under ~/.cache/legged_lbc/meshes. The geoms are
added at the URDF's visual origins with no contacts and no mass; the collision primitives are hidden
(HIDDEN_GROUP). Without pycollada or the meshes: the primitive look, with a one-line warning.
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

MESH_GROUP = 2           # visual meshes (shown by default)
HIDDEN_GROUP = 3         # collision primitives of the robot when meshes are shown (hidden by default)
CONVERTER_VERSION = 1    # bump to invalidate cached conversions
MESH_CLUSTER_M = 0.005   # mesh simplification for rendering (vertex clustering): 57k → 25k triangles
MESH_TEXTURE_SIZE = 512  # the package's 2048² textures, downscaled: sharp enough at 640x480, 16x less memory


def cache_dir() -> Path:
    """~/.cache/legged_lbc (or $XDG_CACHE_HOME/legged_lbc)."""
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / "legged_lbc"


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
        lines = [f"# {src.name} material {key} (converted by legged_lbc.eval.video_meshes)\n"]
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
