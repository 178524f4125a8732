"""Videos of an env that a person wants to watch, rendered fast on software EGL (llvmpipe): the renderer, its
camera and overlay, and the MP4 writer.

`EnvRenderer` films one env of a `LeggedEnv` (or of a `Sim2SimEnv`, legged_lbc/eval/sim2sim.py: the policy in
another MuJoCo model) from a *render model*: the env's robot (and terrain geom) built again, compiled for
rendering only, so training and evaluation models are never touched (their rollouts stay those of evaluate.py).
It adds

* the robot's real meshes where the robot package ships them (legged_lbc/eval/video_meshes.py: example-robot-
  data's ANYmal C .dae meshes, converted once with pycollada and cached); another model is shown with its own
  collision geoms, coloured like ours;
* on heightfield terrain, a per-tile texture that makes relief readable (legged_lbc/eval/video_scenery.py),
  re-made when the env's tile changes, and a gradient sky dome instead of MuJoCo's skybox;
* a camera that follows the base smoothly, and an overlay: green arrow = commanded, blue arrow = measured base
  velocity (horizontal), with the numbers as text.

Each frame copies the env's qpos (mapped by joint names) into the render model's MjData and runs only the
kinematics; the camera and the overlay read the env's state (our base frame, also in another model). What keeps
a frame cheap on llvmpipe (no multisampling, no shadow pass, no reflection) is set, with its measurements, in
`_add_visual_style` (legged_lbc/sim/robot.py) and, for another model, by `_cheap_visuals`; at 640x480 a frame
costs ~20-30 ms on the 2-core CPU with the meshes (simplified to 25k triangles) and the overlay.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from legged_lbc.eval.video_meshes import add_robot_meshes
from legged_lbc.eval.video_scenery import TERRAIN_TEXTURE_SIZE, add_sky_dome, fill_sky_texture, terrain_texture
from legged_lbc.sim.assets import find_urdf
from legged_lbc.sim.robot import build_spec

CMD_RGBA = (0.15, 0.8, 0.2, 1.0)
MEAS_RGBA = (0.2, 0.45, 1.0, 1.0)


def render_spec(env) -> tuple[mujoco.MjSpec, str | None]:
    """A fresh MjSpec of env's robot and terrain geom for rendering, and the URDF whose meshes fit it (None: show
    the model's own geoms). A `Sim2SimEnv` builds its other model itself (`env.render_spec()`)."""
    if hasattr(env, "render_spec"):
        return env.render_spec()
    heightfield = bool(getattr(env.terrain_stage, "heightfield", False))
    # The env's robot as its terrain stage builds it (MjSpec.copy() of the env's spec loses its materials in
    # MuJoCo 4.0.1), plus the visuals.
    spec = build_spec(env.robot.cfg, env.robot.sim_cfg, with_floor=not heightfield)
    if heightfield:
        env.terrain_stage.add_to_spec(spec)
    return spec, str(find_urdf(env.robot.cfg.urdf))


def _cheap_visuals(spec: mujoco.MjSpec) -> None:
    """No multisampling and no shadows (each a whole extra pass on llvmpipe; robot.py's `_add_visual_style` has
    the measurements): for models that do not come from our `build_spec`."""
    spec.visual.quality.offsamples = 0
    for light in spec.lights:
        light.castshadow = False


class EnvRenderer:
    """Renders env `env_id` of a `LeggedEnv` (or `Sim2SimEnv`) into RGB frames (height, width, 3) from its own
    render model."""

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
        spec, urdf = render_spec(env)
        _cheap_visuals(spec)
        self.num_mesh_geoms = add_robot_meshes(spec, Path(urdf), mesh_cache) if meshes and urdf else 0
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
        pos = np.array(self.env.state.base_pos[self.k], dtype=float)
        x_axis = np.array(self.env.state.base_rot[self.k][:2, 0], dtype=float)   # our base frame's x axis, world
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
        rot = self.env.state.base_rot[self.k]
        return math.atan2(rot[1, 0], rot[0, 0])

    def _add_arrows(self, cmd: np.ndarray, meas: np.ndarray) -> None:
        """Green: the command, blue: the measured velocity; horizontal arrows from 0.4 m above the base."""
        yaw = self._yaw()
        c, s = math.cos(yaw), math.sin(yaw)
        cmd_w = np.array([c * cmd[0] - s * cmd[1], s * cmd[0] + c * cmd[1]])
        start = np.asarray(self.env.state.base_pos[self.k], dtype=float) + np.array([0.0, 0.0, 0.4])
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
