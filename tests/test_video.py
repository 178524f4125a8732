"""Videos (legged_lbc/eval/video*.py, scripts/play.py): the MP4, the render model (robot meshes, terrain
texture, overlay) and that the rendering settings leave the physics untouched."""

from __future__ import annotations

import json
import warnings

import mujoco
import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.eval import video, video_meshes, video_scenery
from legged_lbc.sim import robot as robot_module
from legged_lbc.terrain.generators import Heightfield

PHYSICS_ARRAYS = ["geom_type", "geom_size", "geom_pos", "geom_quat", "geom_friction", "geom_contype",
                  "geom_conaffinity", "geom_condim", "geom_solref", "geom_solimp", "geom_margin", "body_mass",
                  "body_inertia", "body_ipos", "body_iquat", "body_pos", "body_quat", "jnt_range", "dof_damping",
                  "dof_armature", "actuator_ctrlrange", "opt.timestep", "opt.impratio", "opt.cone"]


def _rollout(steps: int = 20) -> tuple[np.ndarray, mujoco.MjModel]:
    env = LeggedEnv(EnvConfig(num_envs=2, num_threads=1, seed=3))
    pattern = torch.linspace(-1.0, 1.0, env.num_actions).expand(env.num_envs, -1)
    for i in range(steps):   # zero actions, then a fixed swing (a drop alone does not depend on friction)
        env.step(torch.zeros(env.num_envs, env.num_actions) if i < steps // 2 else np.sin(i) * pattern)
    qpos, model = env.sim.qpos.copy(), env.sim.models[0]
    env.close()
    return qpos, model


def _field(model: mujoco.MjModel, name: str) -> np.ndarray:
    obj = model
    for part in name.split("."):
        obj = getattr(obj, part)
    return np.asarray(obj)


def test_visual_style_leaves_the_physics_unchanged(monkeypatch):
    """The rendering settings of robot.py's `_add_visual_style` (materials, textures, lights, vis.*) change no
    physics: a 20-step rollout gives bit-identical qpos with the style reduced to a bare material, and the
    physics arrays of the model are the same."""
    qpos, model = _rollout()
    monkeypatch.setattr(robot_module, "_add_visual_style", lambda spec: spec.add_material(name="grid"))
    bare_qpos, bare = _rollout()
    assert np.array_equal(qpos, bare_qpos)
    for name in PHYSICS_ARRAYS:
        assert np.array_equal(_field(model, name), _field(bare, name)), name
    assert model.ngeom == bare.ngeom and model.nbody == bare.nbody
    assert model.vis.quality.offsamples == 0 and not model.light_castshadow.any()   # cheap on llvmpipe


@pytest.fixture(scope="module")
def stairs_env():
    env = LeggedEnv(EnvConfig(num_envs=1, num_threads=1, terrain="stairs:step_height=0.12,step_width=0.3"))
    yield env
    env.close()


def test_render_model_follows_the_env_with_visual_only_meshes(stairs_env):
    """The render model: same bodies and masses as the env's model, mesh geoms that touch nothing and weigh
    nothing, the env's pose (every body where the env has it) and the env's heightfield tile."""
    env = stairs_env
    with video.EnvRenderer(env, 0, 160, 120) as r:
        image = r.render()
        assert image.shape == (120, 160, 3) and image.std() > 10
        m, em = r.model, env.sim.models[0]
        env.sim.sync([0])
        for b in range(em.nbody):
            rb = m.body(em.body(b).name).id
            assert m.body_mass[rb] == em.body_mass[b]
            assert np.allclose(r.data.xpos[rb], env.sim.datas[0].xpos[b], atol=1e-9)
        meshes = np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
        if r.num_mesh_geoms:     # pycollada installed
            robot_meshes = [g for g in meshes if m.body(m.geom_bodyid[g]).name != "sky_dome"]
            assert len(robot_meshes) == r.num_mesh_geoms
            assert not m.geom_contype[meshes].any() and not m.geom_conaffinity[meshes].any()
            assert (m.geom_group[robot_meshes] == video_meshes.MESH_GROUP).all()
        h = r.hfield_id
        assert np.array_equal(m.hfield_data, em.hfield_data)
        assert np.array_equal(m.hfield_size[h], em.hfield_size[env.terrain_stage.hfield_id])


def test_missing_mesh_library_falls_back_to_primitives(stairs_env, tmp_path, monkeypatch):
    """Without pycollada (and nothing cached) the robot is drawn with its primitives, after one warning."""
    monkeypatch.setitem(__import__("sys").modules, "collada", None)    # import collada → ImportError
    with pytest.warns(UserWarning, match="pycollada is not installed"):
        r = video.EnvRenderer(stairs_env, 0, 96, 64, mesh_cache=tmp_path)
    with r:
        assert r.num_mesh_geoms == 0
        assert r.render().std() > 10


def test_collada_conversion_is_cached(tmp_path):
    """A .dae becomes .obj parts MuJoCo compiles (textured where the .dae is), written once."""
    pytest.importorskip("collada")
    from legged_lbc.sim.assets import find_urdf

    visuals = video_meshes.urdf_visual_meshes(find_urdf("anymal_c_simple_description/urdf/anymal.urdf"))
    foot = next(v for v in visuals if v.file.name == "foot.dae")
    parts = video_meshes.convert_mesh(foot.file, tmp_path)
    assert parts and all(p.obj.is_file() for p in parts) and any(p.texture is not None for p in parts)
    stamp = parts[0].obj.stat().st_mtime_ns
    assert video_meshes.convert_mesh(foot.file, tmp_path)[0].obj.stat().st_mtime_ns == stamp
    spec = mujoco.MjSpec()
    spec.add_mesh(name="foot", file=str(parts[0].obj))
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="foot")
    model = spec.compile()
    assert 100 < model.mesh_facenum[0] < 848      # simplified (848 triangles in the .dae)


def test_terrain_texture_shades_height_and_darkens_step_edges():
    """Image row 0 is +y, column 0 is -x; treads take their colour from their height, risers are dark."""
    n = 41
    xs = np.linspace(-1.0, 1.0, n)
    heights = np.tile(np.where(xs > 0.5, 0.3, 0.0), (n, 1))   # one 0.3 m step up between x = 0.5 and 0.55
    hf = Heightfield(heights=heights, cell_size=0.05, origin=np.array([-1.0, -1.0]), spawn_xy=np.zeros(2),
                     spawn_z=0.0)
    img = video_scenery.terrain_texture(hf, 200).astype(float)     # 1 cm texels; texel c covers x = -1 + [c, c+1] cm
    row = img[37].mean(axis=1)                              # y = 0.625: off the 1 m grid lines
    low, riser, high = row[110:140].mean(), row[150:155].max(), row[160:195].mean()
    assert riser < 0.5 * low and riser < 0.5 * high
    assert np.abs(img[37, 110:140].mean(0) - img[37, 160:195].mean(0)).max() > 30   # height-coded colour
    assert row[99:101].min() < 0.85 * low                   # the grid line at x = 0
    heights[n // 2 + 5:] += 0.2                             # y >= 0.25 is higher: the top rows (+y) change
    img = video_scenery.terrain_texture(hf, 200).astype(float)
    assert abs(img[10, 120].mean() - img[190, 120].mean()) > 10
    assert img[78, 120].mean() < 0.6 * img[190, 120].mean()  # the riser along x at y = 0.25 (texture row 75)


def test_play_writes_an_mp4_with_the_overlay(tmp_path, capsys):
    """play.py: a playable H.264 MP4 with the requested size and frame rate, and the velocity overlay."""
    import importlib.util

    import imageio.v2 as imageio

    spec = importlib.util.spec_from_file_location("play", REPO_ROOT / "scripts" / "play.py")
    play = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(play)
    path = tmp_path / "walk.mp4"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        assert play.main(["--policy", str(REPO_ROOT / "export/anymal_c/teacher_flat.pt"), "--seconds", "0.3",
                          "--video", str(path), "--command", "0.6,0,0", "--fps", "25", "--width", "320",
                          "--height", "240"]) == 0
    stats = json.loads(capsys.readouterr().out)["video_stats"]
    reader = imageio.get_reader(path)
    meta = reader.get_meta_data()
    frames = np.stack([f for f in reader])
    assert meta["codec"] == "h264" and meta["fps"] == 25.0
    assert frames.shape == (8, 240, 320, 3) and stats["frames"] == 8      # 15 policy steps, every 2nd filmed
    corner = frames[-1, :40, :200].astype(int)         # the text box: green (command) and blue (measured) text
    green = (corner[..., 1] > corner[..., 0] + 60) & (corner[..., 1] > corner[..., 2] + 30)
    blue = (corner[..., 2] > corner[..., 0] + 60) & (corner[..., 2] > corner[..., 1] + 10)
    assert green.sum() > 20 and blue.sum() > 20
    assert frames[-1].std() > 10
