"""Terrain generators, spec strings, MuJoCo hfield round trip and vectorised queries."""

from __future__ import annotations


import mujoco
import numpy as np
import pytest

from legged_lbc.config import ConfigError
from legged_lbc.sim.robot import WORLD_CONAFFINITY, WORLD_CONTYPE
from legged_lbc.terrain import generators as G
from legged_lbc.terrain.mujoco_hfield import add_heightfield, update_heightfield
from legged_lbc.terrain.queries import foot_scan_points, height_at, normal_at, stack_tiles
from legged_lbc.terrain.spec import TerrainSpec, available_terrains, load_terrain_type


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


# ---------------------------------------------------------------------------------------------- generators
@pytest.mark.parametrize("name", ["flat", "hills", "slippery_hills", "steps", "stairs"])
def test_tiles_are_centred_with_valid_spawn(name: str) -> None:
    hf = TerrainSpec.parse(name).generate(rng())
    rows, cols = hf.heights.shape
    assert hf.heights.dtype == np.float64
    np.testing.assert_allclose(hf.origin + np.array(hf.half_extent), 0.0, atol=1e-9)
    assert hf.half_extent == pytest.approx((4.0, 4.0))
    # spawn_z is the max terrain height in the +-footprint square around the spawn
    fp = load_terrain_type(name).options["footprint"]
    xs, ys = hf.xs(), hf.ys()
    mask = (np.abs(ys - hf.spawn_xy[1]) <= fp)[:, None] & (np.abs(xs - hf.spawn_xy[0]) <= fp)[None, :]
    assert hf.spawn_z == pytest.approx(hf.heights[mask].max())
    assert np.linalg.norm(hf.forward_dir) == pytest.approx(1.0)
    assert hf.friction >= 0.1


def test_default_resolutions() -> None:
    assert TerrainSpec.parse("hills").generate(rng()).cell_size == 0.2   # Lee et al.'s 0.2 m hills grid (docs/design.md §4.1)
    for name in ("steps", "stairs"):
        assert 0.02 <= TerrainSpec.parse(name).generate(rng()).cell_size <= 0.05


def test_hills_amplitude_roughness_and_regeneration() -> None:
    smooth = G.hills(rng(1), roughness=0.0, frequency=0.6, amplitude=1.5)
    assert abs(smooth.heights[80, 80]) < 1e-12                      # spawn point at z = 0
    # amplitude is the full scale of the [0, 1] fractal noise (raisim's zScale): heights scale with it, a tile
    # spans less than it, about half of it on average
    np.testing.assert_allclose(G.hills(rng(1), 0.0, 0.6, 3.0).heights, 2 * smooth.heights, atol=1e-12)
    ptps = [np.ptp(G.hills(rng(i), 0.0, 0.6, 1.5).heights) for i in range(20)]
    assert max(ptps) < 1.5 and 0.35 * 1.5 < np.mean(ptps) < 0.65 * 1.5
    rough = G.hills(rng(1), roughness=0.03, frequency=0.6, amplitude=1.5)
    diff = rough.heights - smooth.heights                           # same seed: same smooth part
    assert np.abs(diff).max() <= 0.03 and np.abs(diff).max() > 0.025
    assert not np.allclose(G.hills(rng(2), 0.0, 0.6, 1.5).heights, smooth.heights)
    # higher frequency: steeper on average for the same amplitude
    lo = np.abs(np.diff(G.hills(rng(3), 0.0, 0.2, 1.0).heights, axis=1)).mean()
    hi = np.abs(np.diff(G.hills(rng(3), 0.0, 1.0, 1.0).heights, axis=1)).mean()
    assert hi > 2 * lo


def test_steps_blocks() -> None:
    hf = G.steps(rng(4), width=0.3, height=0.2)
    h = hf.heights
    assert h.min() >= 0.0 and h.max() <= 0.2 and h.max() > 0.15
    nb = int(round(0.3 / hf.cell_size))
    assert hf.params["width"] == pytest.approx(nb * hf.cell_size)
    # runs of constant height along a row away from the pad are whole blocks (edges may be cut)
    row = h[20]
    edges = np.flatnonzero(np.diff(row) != 0) + 1
    runs = np.diff(np.concatenate([[0], edges, [len(row)]]))
    assert np.all(runs[1:-1] == nb) and np.all(runs <= nb)
    # flat pad at spawn level, spawn_z from it
    xs, ys = hf.xs(), hf.ys()
    pad = (np.abs(ys) <= 0.5)[:, None] & (np.abs(xs) <= 0.5)[None, :]
    assert np.all(h[pad] == 0.0) and hf.spawn_z == 0.0


@pytest.mark.parametrize("direction", ["up", "down"])
@pytest.mark.parametrize("step_width,step_height", [(0.3, 0.12), (0.1, 0.2), (0.45, 0.02)])
def test_stairs_geometry(direction: str, step_width: float, step_height: float) -> None:
    hf = G.stairs(rng(5), step_width=step_width, step_height=step_height, direction=direction)
    h = hf.heights
    assert np.all(h == h[:1])                                       # constant along y
    prof = h[0]
    levels = np.round(prof / step_height, 9)
    assert np.allclose(levels, np.round(levels))                    # every tread is a whole number of rises
    rises = np.diff(prof)[np.diff(prof) != 0]
    sign = 1.0 if direction == "up" else -1.0
    np.testing.assert_allclose(rises, sign * step_height, atol=1e-12)  # each rise exactly one step_height
    assert len(rises) >= 5
    nw = int(round(step_width / hf.cell_size))
    edges = np.flatnonzero(np.diff(prof) != 0) + 1
    assert np.all(np.diff(edges) == nw)                            # treads of equal (rounded) width
    # spawn on a flat landing at z = 0 ('down': the top landing), walking +x
    xs = hf.xs()
    assert hf.spawn_z == 0.0 and np.all(prof[np.abs(xs - hf.spawn_xy[0]) <= 0.5] == 0.0)
    assert (prof.max() if direction == "up" else -prof.min()) >= 5 * step_height
    np.testing.assert_allclose(hf.forward_dir, [1.0, 0.0])


def test_friction_distributions() -> None:
    r = rng(6)
    normal = [G.flat(r, tile_size=1.0).friction for _ in range(400)]
    slippery = [G.slippery_hills(r, tile_size=1.0, cell_size=0.1).friction for _ in range(400)]
    assert np.mean(normal) == pytest.approx(0.7, abs=0.04) and np.std(normal) == pytest.approx(0.2, abs=0.03)
    assert np.mean(slippery) == pytest.approx(0.3, abs=0.03) and np.std(slippery) == pytest.approx(0.1, abs=0.02)
    assert min(normal) >= 0.1 and min(slippery) >= 0.1


# ---------------------------------------------------------------------------------------------- spec strings
def test_spec_parsing() -> None:
    assert set(available_terrains()) == {"flat", "hills", "slippery_hills", "steps", "stairs"}
    s = TerrainSpec.parse("stairs:step_height=0.12,step_width=0.3")
    assert s.name == "stairs" and s.fixed == {"step_height": 0.12, "step_width": 0.3}
    assert s.free_params == [] and s.params()["direction"] == "up"
    assert str(TerrainSpec.parse(str(s))) == str(s)
    h = TerrainSpec.parse(" hills : amplitude = 1.0 , roughness=0.03,frequency=0.6 ")
    assert h.fixed == {"amplitude": 1.0, "roughness": 0.03, "frequency": 0.6}
    f = TerrainSpec.parse("flat")
    assert f.fixed == {} and f.free_params == []
    d = TerrainSpec.parse("stairs:direction=down")
    assert d.free_params == ["step_width", "step_height"]
    assert d.generate(rng()).heights.min() < 0


@pytest.mark.parametrize("text,needles", [
    ("gravel", ["unknown terrain type 'gravel'", "flat", "hills", "stairs", "steps"]),
    ("stairs:riser=0.1", ["no parameter 'riser'", "direction", "step_height", "step_width"]),
    ("stairs:step_height=0.5", ["step_height", "0.5", "outside its range [0.02, 0.2]"]),
    ("hills:amplitude=-1", ["amplitude", "range [0.2, 3]"]),
    ("stairs:step_height", ["cannot parse", "TYPE[:key=value,...]"]),
    ("stairs:", ["cannot parse", "TYPE[:key=value,...]"]),
    ("stairs:step_height=0.1,,step_width=0.3", ["cannot parse", "TYPE[:key=value,...]"]),
    ("stairs:step_height=0.1,step_height=0.12", ["given twice", "TYPE[:key=value,...]"]),
    (":step_height=0.1", ["cannot parse", "TYPE[:key=value,...]"]),
    ("", ["cannot parse", "TYPE[:key=value,...]"]),
    ("stairs:step_height=abc", ["expects a number", "TYPE[:key=value,...]"]),
    ("stairs:direction=sideways", ["must be one of", "up", "down"]),
    ("flat:amplitude=1", ["no parameter 'amplitude'", "(none)"]),
])
def test_spec_errors(text: str, needles: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        TerrainSpec.parse(text)
    for needle in needles:
        assert needle in str(err.value), (needle, str(err.value))


def test_yaml_validation(tmp_path) -> None:
    (tmp_path / "bad_option.yaml").write_text("type: bad_option\ngenerator: flat\noptions: {cel_size: 0.1}\n")
    (tmp_path / "bad_grid.yaml").write_text(
        "type: bad_grid\ngenerator: steps\nparams:\n  width: {range: [0.1, 0.5], grid: 0.3, default: 0.2}\n")
    (tmp_path / "bad_key.yaml").write_text("type: bad_key\ngenerator: flat\nparms: {}\n")
    with pytest.raises(ConfigError, match="unknown option 'cel_size'.*cell_size"):
        load_terrain_type("bad_option", tmp_path)
    with pytest.raises(ConfigError, match="whole number of grid steps"):
        load_terrain_type("bad_grid", tmp_path)
    with pytest.raises(ConfigError, match="parms"):
        load_terrain_type("bad_key", tmp_path)


# ---------------------------------------------------------------------------------------------- MuJoCo
def compile_with(hf: G.Heightfield) -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = mujoco.MjSpec()
    add_heightfield(spec, hf, "terrain")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


GROUP0 = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)   # rays see geom group 0 (the hfield) only


def ray_heights(model: mujoco.MjModel, data: mujoco.MjData, xy: np.ndarray, top: float = 50.0) -> np.ndarray:
    gid = np.zeros(1, np.int32)
    out = []
    for x, y in xy:
        dist = mujoco.mj_ray(model, data, np.array([x, y, top]), np.array([0.0, 0.0, -1.0]), GROUP0, 1, -1, gid)
        assert dist >= 0 and gid[0] == 0
        out.append(top - dist)
    return np.array(out)


@pytest.mark.parametrize("text", ["hills:roughness=0.03,amplitude=2.0,frequency=0.8", "steps:height=0.3",
                                  "stairs:direction=down,step_height=0.2", "flat"])
def test_height_at_matches_mj_ray(text: str) -> None:
    hf = TerrainSpec.parse(text).generate(rng(7))
    model, data = compile_with(hf)
    assert model.geom_contype[0] == WORLD_CONTYPE and model.geom_conaffinity[0] == WORLD_CONAFFINITY
    assert model.geom_friction[0, 0] == pytest.approx(hf.friction)
    r = rng(8)
    # at the vertices: exact (float32 data)
    ij = r.integers(0, hf.heights.shape[0], size=(100, 2))
    vxy = np.stack([hf.origin[0] + ij[:, 1] * hf.cell_size, hf.origin[1] + ij[:, 0] * hf.cell_size], axis=-1)
    np.testing.assert_allclose(ray_heights(model, data, vxy), hf.heights[ij[:, 0], ij[:, 1]], atol=1e-5)
    # anywhere: within the cell's interpolation tolerance
    xy = r.uniform(-3.99, 3.99, size=(300, 2))
    check_within_cell_tolerance(hf, model, data, xy)


def check_within_cell_tolerance(hf: G.Heightfield, model: mujoco.MjModel, data: mujoco.MjData, xy: np.ndarray) -> None:
    """Bilinear h00 + a tx + b ty + T tx ty and either triangulation of the cell differ by T tx (1 - ty) or
    similar, so by at most |T| / 4 with the twist T = h00 - h01 - h10 + h11 (0 on planar cells)."""
    ours = height_at(hf.heights, hf.cell_size, hf.origin, xy[None])[0]
    c = ((xy - hf.origin) / hf.cell_size).astype(int)
    h = hf.heights
    twist = h[c[:, 1], c[:, 0]] - h[c[:, 1], c[:, 0] + 1] - h[c[:, 1] + 1, c[:, 0]] + h[c[:, 1] + 1, c[:, 0] + 1]
    err = np.abs(ray_heights(model, data, xy) - ours)
    assert np.all(err <= np.abs(twist) / 4 + 1e-5), (err.max(), np.abs(twist).max())


def test_height_at_smooth_hills_tight() -> None:
    hf = G.hills(rng(9), roughness=0.0, frequency=0.5, amplitude=1.0, octaves=2)   # no octave finer than the grid
    model, data = compile_with(hf)
    xy = rng(10).uniform(-3.9, 3.9, size=(300, 2))
    check_within_cell_tolerance(hf, model, data, xy)
    ours = height_at(hf.heights, hf.cell_size, hf.origin, xy[None])[0]
    np.testing.assert_allclose(ray_heights(model, data, xy), ours, atol=5e-3)   # ~mm on smooth hills


def test_update_heightfield_matches_fresh_compile_and_collides() -> None:
    a = G.hills(rng(11), 0.0, 0.4, 2.0)
    b = G.hills(rng(12), 0.01, 0.3, 0.4)
    spec = mujoco.MjSpec()
    add_heightfield(spec, a, "terrain")
    body = spec.worldbody.add_body(name="ball", pos=[0.5, -0.3, 3.0])
    body.add_freejoint()
    ball = body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0], contype=2, conaffinity=1, group=3)
    ball.mass = 1.0
    model = spec.compile()
    update_heightfield(model, 0, b)
    fresh, _ = compile_with(b)
    for name in ("hfield_size", "hfield_data"):
        np.testing.assert_array_equal(getattr(model, name), getattr(fresh, name))
    for name in ("geom_pos", "geom_aabb", "geom_rbound", "geom_friction"):
        np.testing.assert_allclose(getattr(model, name)[0], getattr(fresh, name)[0], atol=1e-12)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    xy = rng(13).uniform(-3.9, 3.9, size=(50, 2))
    fresh_data = mujoco.MjData(fresh)
    mujoco.mj_forward(fresh, fresh_data)
    np.testing.assert_allclose(ray_heights(model, data, xy, top=10.0), ray_heights(fresh, fresh_data, xy, top=10.0),
                               atol=1e-9)
    # a ball dropped on the updated terrain rests on it
    data.qpos[2] = height_at(b.heights, b.cell_size, b.origin, np.array([[[0.5, -0.3]]]))[0, 0] + 0.3
    for _ in range(1500):
        mujoco.mj_step(model, data)
    ground = height_at(b.heights, b.cell_size, b.origin, data.qpos[None, None, :2])[0, 0]
    assert data.qpos[2] == pytest.approx(ground + 0.1, abs=0.02)
    with pytest.raises(ValueError, match="keep their shape"):
        update_heightfield(model, 0, G.steps(rng(), 0.3, 0.1))


# ---------------------------------------------------------------------------------------------- queries
def reference_bilinear(h: np.ndarray, cs: float, origin: np.ndarray, x: float, y: float) -> float:
    fx = np.clip((x - origin[0]) / cs, 0, h.shape[1] - 1)
    fy = np.clip((y - origin[1]) / cs, 0, h.shape[0] - 1)
    c, r = min(int(fx), h.shape[1] - 2), min(int(fy), h.shape[0] - 2)
    tx, ty = fx - c, fy - r
    return (h[r, c] * (1 - tx) * (1 - ty) + h[r, c + 1] * tx * (1 - ty) + h[r + 1, c] * (1 - tx) * ty
            + h[r + 1, c + 1] * tx * ty)


def test_height_at_batch_and_mixed_tiles() -> None:
    tiles = [G.hills(rng(i), 0.02, 0.5, 1.0, tile_size=2.0) for i in range(3)] + [G.steps(rng(5), 0.2, 0.1, tile_size=2.0)]
    H, cs, org = stack_tiles(tiles)
    assert H.shape == (4, 81, 81) and cs.tolist() == [0.05, 0.05, 0.05, 0.025]
    xy = rng(14).uniform(-1.3, 1.3, size=(4, 7, 2))                 # includes points off the tile (clamped)
    out = height_at(H, cs, org, xy)
    ref = np.array([[reference_bilinear(t.heights, t.cell_size, t.origin, *p) for p in pts] for t, pts in zip(tiles, xy)])
    np.testing.assert_allclose(out, ref, atol=1e-12)
    # one shared tile for all envs
    shared = height_at(tiles[0].heights, 0.05, tiles[0].origin, xy)
    np.testing.assert_allclose(shared[0], ref[0], atol=1e-12)
    assert height_at(H.astype(np.float32), cs, org, xy).dtype == np.float32


def test_normal_at_plane() -> None:
    xs = -2 + 0.05 * np.arange(81)
    plane = 0.3 * xs[None, :] - 0.2 * xs[:, None]
    H = np.stack([plane, np.zeros_like(plane)])
    xy = rng(15).uniform(-1.8, 1.8, size=(2, 5, 2))
    expected = np.array([-0.3, 0.2, 1.0]) / np.linalg.norm([-0.3, 0.2, 1.0])
    for delta in (None, 0.03):
        n = normal_at(H, 0.05, np.array([-2.0, -2.0]), xy, delta=delta)
        assert n.shape == (2, 5, 3)
        np.testing.assert_allclose(n[0], np.broadcast_to(expected, (5, 3)), atol=1e-9)
        np.testing.assert_allclose(n[1], np.broadcast_to([0, 0, 1.0], (5, 3)), atol=1e-12)


def test_foot_scan_points() -> None:
    feet = rng(16).uniform(-1, 1, size=(3, 4, 2))
    pts = foot_scan_points(feet, radius=0.12, n=8)
    assert pts.shape == (3, 4, 9, 2)
    np.testing.assert_allclose(pts[:, :, 0], feet)
    np.testing.assert_allclose(np.linalg.norm(pts[:, :, 1:] - feet[:, :, None], axis=-1), 0.12)
    np.testing.assert_allclose(pts[:, :, 3] - feet, np.broadcast_to([0.0, 0.12], (3, 4, 2)), atol=1e-12)  # 90°


def test_heightfield_terrain_adapter() -> None:
    from legged_lbc.terrain.queries import HeightfieldTerrain
    tiles = [G.hills(rng(i), 0.0, 0.5, 1.0, tile_size=2.0) for i in range(3)]
    terrain = HeightfieldTerrain(3, (81, 81))
    xy = rng(20).uniform(-0.9, 0.9, size=(3, 5, 2))
    np.testing.assert_allclose(terrain.height_at(xy), 0.0)
    for i, t in enumerate(tiles):
        terrain.set(i, t)
    terrain.set(2, G.flat(rng(), tile_size=2.0, cell_size=0.1))     # smaller tile: padded
    ref = stack_tiles(tiles[:2] + [G.flat(rng(), tile_size=2.0, cell_size=0.1)])
    np.testing.assert_allclose(terrain.height_at(xy), height_at(*ref, xy))
    np.testing.assert_allclose(terrain.normal_at(xy)[2], np.broadcast_to([0, 0, 1.0], (5, 3)))


def test_difficulty_sweeps_span_each_range_and_include_the_targets(tmp_path):
    from legged_lbc.eval.difficulty import SWEEPS, markdown_table, plot_sweeps

    ends = {"hills": (0.2, 3.0), "steps": (0.05, 0.3), "stairs_up": (0.02, 0.2), "stairs_down": (0.02, 0.2)}
    for name, sweep in SWEEPS.items():
        vals = sweep.values(6)
        assert vals[0] == pytest.approx(ends[name][0]) and vals[-1] == pytest.approx(ends[name][1])
        assert sweep.target in vals and len(vals) >= 6
        TerrainSpec.parse(sweep.spec(vals[-1]))          # every point is a valid spec
    rows = [{"sweep": "steps", "terrain": "steps:width=0.3,height=0.1", "param": "height", "value": v,
             "success_rate": 1.0 - v, "fall_rate": v, "mean_progress_m": 3.0} for v in (0.05, 0.1, 0.3)]
    assert markdown_table(rows).count("\n") == 4
    plot_sweeps(rows, tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 1000
