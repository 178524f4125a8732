"""Put a `Heightfield` into MuJoCo: an hfield asset + world geom in an MjSpec, and in-place per-episode
updates of a compiled MjModel (no recompilation).

MuJoCo hfield: size = (radius_x, radius_y, elevation_z, base_z); data (nrow x ncol, row-major, row 0 at
y = -radius_y, column 0 at x = -radius_x) is normalised to [0, 1] and the surface is at
geom_z + data * elevation_z. We store data = (h - h_min) / (h_max - h_min), elevation_z = h_max - h_min and
put the geom at z = h_min, so the compiled vertex heights equal `hf.heights` (to float32 precision).
The surface between vertices is MuJoCo's triangulation (queries.height_at is bilinear; both agree at vertices).
"""

from __future__ import annotations

import mujoco
import numpy as np

from legged_lbc.sim.robot import WORLD_CONAFFINITY, WORLD_CONTYPE
from legged_lbc.terrain.generators import Heightfield

MIN_ELEVATION = 1e-4      # MuJoCo needs elevation_z > 0: used for a flat tile
DEFAULT_BASE_Z = 1.0      # thickness of the hfield's solid below its lowest point (m)


def hfield_layout(hf: Heightfield, base_z: float = DEFAULT_BASE_Z) -> tuple[np.ndarray, np.ndarray, float]:
    """Return (size (4,), normalised data (rows*cols,) float32, geom z) reproducing `hf.heights`."""
    h = np.asarray(hf.heights, dtype=np.float64)
    lo, hi = float(h.min()), float(h.max())
    elev = hi - lo
    if elev < MIN_ELEVATION:
        data = np.zeros(h.size, dtype=np.float32)
        elev = MIN_ELEVATION
    else:
        data = ((h - lo) / elev).astype(np.float32).ravel()
    rx, ry = hf.half_extent
    centre = hf.origin + np.array([rx, ry])
    if np.abs(centre).max() > 1e-6:
        raise ValueError(f"heightfield must be centred on (0, 0); its centre is {centre}")
    return np.array([rx, ry, elev, base_z]), data, lo


def add_heightfield(spec: mujoco.MjSpec, hf: Heightfield, name: str, base_z: float = DEFAULT_BASE_Z,
                    set_friction: bool = True) -> None:
    """Add hfield asset `name` and a world geom `name` (world contype/conaffinity) showing `hf`.

    Note MuJoCo combines the friction of a contact pair with max(): with `set_friction` the geom gets
    `hf.friction`; the foot geoms must not have a higher one for it to take effect."""
    size, data, z = hfield_layout(hf, base_z)
    rows, cols = hf.heights.shape
    spec.add_hfield(name=name, size=size.tolist(), nrow=rows, ncol=cols, userdata=data.tolist())
    geom = spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name, pos=[0, 0, z])
    geom.contype, geom.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
    if set_friction:
        geom.friction = [hf.friction, 0.005, 0.0001]


def hfield_geoms(model: mujoco.MjModel, hfield_id: int) -> np.ndarray:
    """Ids of the geoms using hfield `hfield_id`."""
    return np.flatnonzero((model.geom_type == mujoco.mjtGeom.mjGEOM_HFIELD) & (model.geom_dataid == hfield_id))


def update_heightfield(model: mujoco.MjModel, hfield_id: int, hf: Heightfield, base_z: float | None = None,
                       set_friction: bool = True) -> None:
    """Write `hf` into a compiled model in place (e.g. at env reset): hfield data and size, and for each geom
    using it its z position, bounding box and bounding radius (as the compiler would set them) and friction.

    The tile shape (rows, cols) must equal the compiled one. The cell size may differ (size changes).
    With rendering, call `mujoco.mjr_uploadHField` afterwards."""
    rows, cols = int(model.hfield_nrow[hfield_id]), int(model.hfield_ncol[hfield_id])
    if hf.heights.shape != (rows, cols):
        raise ValueError(f"hfield {hfield_id} is {rows}x{cols}; the new tile is {hf.heights.shape[0]}x"
                         f"{hf.heights.shape[1]} (tiles of one type must keep their shape)")
    if base_z is None:
        base_z = float(model.hfield_size[hfield_id, 3])
    size, data, z = hfield_layout(hf, base_z)
    adr = int(model.hfield_adr[hfield_id])
    model.hfield_data[adr:adr + rows * cols] = data
    model.hfield_size[hfield_id] = size
    rx, ry, elev, base = size
    for g in hfield_geoms(model, hfield_id):
        model.geom_pos[g, 2] = z
        model.geom_aabb[g] = [0.0, 0.0, (elev - base) / 2, rx, ry, (elev + base) / 2]
        model.geom_rbound[g] = np.sqrt(rx * rx + ry * ry + max(elev, base) ** 2)
        model.geom_size[g] = [rx, ry, 0.25 * elev + 0.5 * base]     # as the compiler sets it for hfields
        # A geom compiled at its body's origin is flagged "same frame as the body" and MuJoCo then ignores
        # geom_pos: after moving it, mark it "same orientation only" (else the surface stays at the old z).
        if model.geom_sameframe[g] == mujoco.mjtSameFrame.mjSAMEFRAME_BODY:
            model.geom_sameframe[g] = mujoco.mjtSameFrame.mjSAMEFRAME_BODYROT
        _refit_body_bvh(model, int(model.geom_bodyid[g]))
        if set_friction:
            model.geom_friction[g, 0] = hf.friction


def _refit_body_bvh(model: mujoco.MjModel, body: int) -> None:
    """Recompute the body's geom BVH boxes (body frame) from its geoms' aabb and pose, leaves up (the compiled
    tree is depth-first: children come after their parent). Only geoms with identity orientation are refit."""
    adr, num = int(model.body_bvhadr[body]), int(model.body_bvhnum[body])
    for k in range(adr + num - 1, adr - 1, -1):
        g = int(model.bvh_nodeid[k])
        if g >= 0:
            if not np.allclose(model.geom_quat[g], [1.0, 0.0, 0.0, 0.0]):
                continue
            model.bvh_aabb[k, :3] = model.geom_pos[g] + model.geom_aabb[g, :3]
            model.bvh_aabb[k, 3:] = model.geom_aabb[g, 3:]
        else:
            kids = [adr + int(c) for c in model.bvh_child[k] if c >= 0]
            lo = np.min([model.bvh_aabb[c, :3] - model.bvh_aabb[c, 3:] for c in kids], axis=0)
            hi = np.max([model.bvh_aabb[c, :3] + model.bvh_aabb[c, 3:] for c in kids], axis=0)
            model.bvh_aabb[k] = np.concatenate([(lo + hi) / 2, (hi - lo) / 2])
