"""Heightfield terrain in the env: one tile per env (its own MjModel's hfield), regenerated with a fresh seed
at every reset, spawn poses, tile-edge terminations, and the particle-filter curriculum's statistics.

`EnvConfig.terrain` forms:
  `TYPE[:key=value,...]`            one terrain spec for all envs (free parameters at their defaults);
  `curriculum:TYPE[:k=v,...],TYPE`  env i gets type i % k; its free parameters come from that type's
                                    particle filter at each reset (docs/design.md §4);
  `rough`                           = `curriculum:hills,steps,stairs`.
Unfixed categorical parameters (stairs `direction`) are drawn at random, or in evaluation alternate over
the envs of a type (half the stairs episodes up, half down). `flat` is a plane in the robot's own model:
`FlatStage`, whose hooks do nothing (`make_terrain_stage` picks the stage).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from legged_lbc.config import ConfigError
from legged_lbc.mdp.env_random import STREAM_TERRAIN, EnvRandom, current_env_offset
from legged_lbc.terrain import (CurriculumConfig, Heightfield, ParticleFilterCurriculum, TerrainSpec, add_heightfield,
                                height_at, update_heightfield)
from legged_lbc.terrain.generators import GENERATORS
from legged_lbc.terrain.queries import FlatTerrain, HeightfieldTerrain
from legged_lbc.sim.robot import Robot, SimConfig, build_spec, load_robot, load_robot_config

ALIASES = {"rough": "curriculum:hills,steps,stairs"}

DIRECTIONAL_TYPES = ("stairs",)
"""Types whose features run along the tile's forward direction: the robot spawns facing it and its
commands walk forward (vx >= 0, no turning)."""
HFIELD = "terrain"
MIN_COMMAND = 0.1
"""m/s: steps with a slower commanded speed are not counted in the traversability."""


def parse_terrain(text: str) -> tuple[list[TerrainSpec], bool]:
    """Terrain specs of an `EnvConfig.terrain` string and whether it is a curriculum."""
    text = ALIASES.get(text.strip(), text.strip())
    if not text.startswith("curriculum:"):
        return [TerrainSpec.parse(text)], False
    body = text[len("curriculum:"):]
    items: list[str] = []
    for token in body.split(","):
        token = token.strip()
        if "=" in token and ":" not in token and items:   # key=value continuing the previous spec
            items[-1] += "," + token
        elif token:
            items.append(token)
    if not items:
        raise ConfigError(f"terrain {text!r}: 'curriculum:' needs terrain types, e.g. 'curriculum:hills,steps,stairs'")
    return [TerrainSpec.parse(t) for t in items], True


def filter_names(specs: list[TerrainSpec]) -> list[str]:
    """The curriculum filters' names: the type, with its position in the mix where a type repeats ('hills3')."""
    names = [s.name for s in specs]
    return [n if names.count(n) == 1 else f"{n}{i}" for i, n in enumerate(names)]


def filter_type(name: str) -> str:
    """The terrain type of a `filter_names` name ('hills3' -> 'hills')."""
    return name.rstrip("0123456789")


@dataclass
class Spawn:
    """Spawn poses of the reset envs."""

    xy: np.ndarray          # (n, 2)
    z: np.ndarray           # (n,) terrain height to stand on (max under the footprint)
    yaw: np.ndarray         # (n,) tile heading, used where `directional`
    directional: np.ndarray  # (n,) bool
    friction: np.ndarray | None  # (n,) the tile's ground friction; None on flat ground (the model's)


class FlatStage:
    """Flat ground: a plane in the robot's own model; every terrain hook of the env does nothing."""

    heightfield = False
    """The envs share one MjModel with a plane (nothing terrain-related is written per env)."""

    def __init__(self, num_envs: int) -> None:
        self.n = num_envs
        self.query = FlatTerrain()
        self.directional = np.zeros(num_envs, dtype=bool)

    def build_robot(self, robot: str, sim: SimConfig) -> Robot:
        return load_robot(robot, sim)

    def reset(self, env_ids: np.ndarray, models: list[mujoco.MjModel]) -> Spawn:
        n = len(env_ids)
        return Spawn(np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool), None)

    def off_tile(self, base_xy: np.ndarray) -> np.ndarray:
        return np.zeros(len(base_xy), dtype=bool)

    def track(self, lin_vel_w: np.ndarray, commands: np.ndarray, yaw: np.ndarray) -> None:
        pass

    def end_episodes(self, env_ids: np.ndarray, fell: np.ndarray) -> None:
        pass

    def end_iteration(self, iteration: int) -> bool:
        return False

    def log(self) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any], restart_at: int | None = None, by_type: bool = False) -> None:
        pass

    def save_plots(self, folder: str | Path) -> list[Path]:
        return []


class TerrainStage:
    """Per-env heightfield tiles, their spawn points, edge checks and the curriculum bookkeeping."""

    heightfield = True
    """Each env's MjModel holds its own heightfield tile."""

    def __init__(self, text: str, num_envs: int, seed: int, curriculum_cfg: CurriculumConfig,
                 edge_margin: float, evaluation: bool = False, policy_dt: float = 0.02,
                 nominal_friction: bool = False) -> None:
        self.specs, self.use_curriculum = parse_terrain(text)
        self.n, self.edge_margin, self.evaluation = num_envs, edge_margin, evaluation
        self.rng = EnvRandom(seed, STREAM_TERRAIN, num_envs)
        """Tile seeds and categorical parameters, keyed by global env index (mdp/env_random.py)."""
        self.nominal_friction = nominal_friction
        k = len(self.specs)
        global_index = current_env_offset() + np.arange(num_envs)   # K ranks of N envs: one process's K × N
        self.type_of_env = global_index % k
        self.rank_in_type = global_index // k
        self.names = filter_names(self.specs)
        self.filters = ([ParticleFilterCurriculum(s, curriculum_cfg, np.random.default_rng([seed, STREAM_TERRAIN, i]))
                         for i, s in enumerate(self.specs)] if self.use_curriculum else [])
        self.velocity_alpha = min(1.0, policy_dt / max(curriculum_cfg.velocity_window_s, 1e-9))
        self.warmup_steps = int(round(curriculum_cfg.velocity_window_s / policy_dt))
        probes = [s.generate(np.random.default_rng(0)) for s in self.specs]
        self.cell_size = min(p.cell_size for p in probes)
        half = probes[0].half_extent
        for s, p in zip(self.specs, probes):
            if np.abs(np.subtract(p.half_extent, half)).max() > 1e-6:
                raise ConfigError(f"terrain {text!r}: all types need the same tile size; '{s}' is "
                                  f"{2 * p.half_extent[0]:g} m, '{self.specs[0]}' {2 * half[0]:g} m")
        self.base_tile = GENERATORS["flat"](np.random.default_rng(0), tile_size=2 * half[0], cell_size=self.cell_size)
        self.half_extent = np.array(self.base_tile.half_extent)
        self.query = HeightfieldTerrain(num_envs, self.base_tile.shape, dtype=np.float32)
        for i in range(num_envs):
            self.query.set(i, self.base_tile)
        self.directional = np.array([self.specs[t].name in DIRECTIONAL_TYPES for t in self.type_of_env])
        cap = curriculum_cfg.velocity_threshold
        directional_cap = cap if curriculum_cfg.directional_velocity_threshold is None \
            else curriculum_cfg.directional_velocity_threshold
        self.velocity_threshold = np.where(self.directional, directional_cap, cap)   # (N,) m/s
        self.speed_fraction = curriculum_cfg.speed_fraction
        self.particle = np.full(num_envs, -1, dtype=np.int64)
        self.tiles: list[Heightfield | None] = [None] * num_envs
        self._tr_sum = np.zeros(num_envs)
        self._tr_count = np.zeros(num_envs)
        self._v_avg = np.zeros((num_envs, 2))   # heading-frame base velocity, averaged over the window
        self._age = np.zeros(num_envs, dtype=np.int64)
        self._last_cmd = np.zeros((num_envs, 3))
        self.hfield_id = -1
        self._grid_pts: np.ndarray | None = None

    # ------------------------------------------------------------------ model
    def build_robot(self, robot: str, sim: SimConfig) -> Robot:
        """The robot without a floor, with the terrain's hfield geom."""
        rcfg = load_robot_config(robot)
        spec = build_spec(rcfg, sim, with_floor=False)
        self.add_to_spec(spec)
        model = spec.compile()
        self.bind(model)
        return Robot(cfg=rcfg, sim_cfg=sim, model=model, spec=spec)

    def add_to_spec(self, spec: mujoco.MjSpec) -> None:
        """Add the hfield asset and its world geom (flat until the first reset)."""
        add_heightfield(spec, self.base_tile, HFIELD)
        spec.geom(HFIELD).material = "grid"     # the checker of robot.py's visual style (rendering only)

    def bind(self, model: mujoco.MjModel) -> None:
        self.hfield_id = model.hfield(HFIELD).id

    # ------------------------------------------------------------------ resets
    def _params(self, i: int, u: float) -> tuple[int, dict[str, Any]]:
        """Env i's particle and tile parameters; `u` in [0, 1) picks an unfixed categorical parameter."""
        t = int(self.type_of_env[i])
        spec = self.specs[t]
        if self.use_curriculum:
            handle, params = self.filters[t].assign()
        else:
            handle, params = -1, spec.params()
        for name, p in spec.type.params.items():   # unfixed categorical parameters
            if not p.numeric and name not in spec.fixed:
                j = int(self.rank_in_type[i]) if self.evaluation else int(u * len(p.choices))
                params[name] = p.choices[j % len(p.choices)]
        return handle, params

    def _on_grid(self, hf: Heightfield) -> Heightfield:
        """`hf` resampled (bilinear, exact at its vertices) onto the common grid of all types."""
        if hf.heights.shape == self.base_tile.shape:
            return hf
        if self._grid_pts is None:
            xs, ys = self.base_tile.xs(), self.base_tile.ys()
            self._grid_pts = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(1, -1, 2)
        pts = self._grid_pts
        heights = height_at(hf.heights, hf.cell_size, hf.origin, pts).reshape(self.base_tile.shape)
        return Heightfield(heights=heights, cell_size=self.cell_size, origin=self.base_tile.origin.copy(),
                           spawn_xy=hf.spawn_xy, spawn_z=hf.spawn_z, spawn_yaw=hf.spawn_yaw,
                           forward_dir=hf.forward_dir, friction=hf.friction, type=hf.type, params=hf.params)

    def reset(self, env_ids: np.ndarray, models: list[mujoco.MjModel]) -> Spawn:
        """New tiles (fresh seeds) for `env_ids`, written into their models and the query arrays."""
        n = len(env_ids)
        out = Spawn(np.zeros((n, 2)), np.zeros(n), np.zeros(n), self.directional[env_ids], np.zeros(n))
        choice, seeds = self.rng.random(env_ids), self.rng.seeds(env_ids)
        for k, i in enumerate(env_ids):  # per-env tile generation and model writes (resets only)
            handle, params = self._params(int(i), float(choice[k]))
            spec = self.specs[self.type_of_env[i]]
            tile_rng = np.random.default_rng(int(seeds[k]))
            hf = self._on_grid(spec.type.generate(tile_rng, params, nominal_friction=self.nominal_friction))
            update_heightfield(models[i], self.hfield_id, hf)
            self.query.set(int(i), hf)
            self.tiles[i] = hf
            self.particle[i] = handle
            out.xy[k], out.z[k], out.yaw[k], out.friction[k] = hf.spawn_xy, hf.spawn_z, hf.spawn_yaw, hf.friction
        self._tr_sum[env_ids] = 0.0
        self._tr_count[env_ids] = 0.0
        self._v_avg[env_ids] = 0.0
        self._age[env_ids] = 0
        return out

    # ------------------------------------------------------------------ per step
    def off_tile(self, base_xy: np.ndarray) -> np.ndarray:
        """(N,) True where the base is within `edge_margin` of its tile's edge (a time-out, not a fall)."""
        return (np.abs(base_xy) > self.half_extent - self.edge_margin).any(axis=1)

    def track(self, lin_vel_w: np.ndarray, commands: np.ndarray, yaw: np.ndarray) -> None:
        """Accumulate ν: the base velocity in the heading frame, averaged over `velocity_window_s` (the trot's
        within-stride velocity swings are ~±0.2 m/s, as large as the threshold), projected on the commanded
        direction, above min(threshold, speed_fraction (default one half) x the commanded speed). Counted on steps
        with a commanded speed of at least MIN_COMMAND, once the window has seen only the current command (the
        first window of an episode and after each command change are skipped: a perfect walker would otherwise
        lose ~1 s per change, and with new commands every 4-8 s land inside the desirable band on trivial
        terrain)."""
        c, s = np.cos(yaw), np.sin(yaw)
        v_heading = np.stack([c * lin_vel_w[:, 0] + s * lin_vel_w[:, 1], -s * lin_vel_w[:, 0] + c * lin_vel_w[:, 1]], 1)
        self._v_avg += self.velocity_alpha * (v_heading - self._v_avg)
        changed = np.any(commands != self._last_cmd, axis=1)
        self._last_cmd[:] = commands
        self._age = np.where(changed, 0, self._age + 1)
        speed = np.linalg.norm(commands[:, :2], axis=1)
        counted = (speed >= MIN_COMMAND) & (self._age > self.warmup_steps)
        proj = np.sum(self._v_avg * commands[:, :2], axis=1) / np.maximum(speed, 1e-9)
        self._tr_sum += counted & (proj > np.minimum(self.velocity_threshold, self.speed_fraction * speed))
        self._tr_count += counted

    def end_episodes(self, env_ids: np.ndarray, fell: np.ndarray) -> None:
        """Record the finished trajectories' traversability (0 after a fall) in their filters."""
        if not self.use_curriculum:
            return
        tr = self.traversability(env_ids, fell)
        for i, t in zip(env_ids, tr):
            if self.particle[i] >= 0 and np.isfinite(t):
                self.filters[self.type_of_env[i]].record(int(self.particle[i]), float(t))

    def traversability(self, env_ids: np.ndarray, fell: np.ndarray) -> np.ndarray:
        """(len(env_ids),) share of the counted steps since reset that traversed; `fell` (N,) over all envs: 0
        after a fall; NaN where no step was counted."""
        count = self._tr_count[env_ids]
        tr = np.divide(self._tr_sum[env_ids], count, out=np.full(len(count), np.nan), where=count > 0)
        return np.where(np.asarray(fell, dtype=bool)[env_ids] & (count > 0), 0.0, tr)

    # ------------------------------------------------------------------ training loop
    def end_iteration(self, iteration: int) -> bool:
        """Let every filter update if it is due (once per training iteration). True if any updated."""
        return any([f.maybe_update(iteration) for f in self.filters])

    def log(self) -> dict[str, float]:
        """TensorBoard scalars `/curriculum/<type>/<param>_mean|_std`, `.../desirable_share` and the last update's
        mean traversability `.../traversability`."""
        out: dict[str, float] = {}
        for name, f in zip(self.names, self.filters):
            st = f.stats()
            for p in f.names:
                out[f"/curriculum/{name}/{p}_mean"] = st[f"{p}/mean"]
                out[f"/curriculum/{name}/{p}_std"] = st[f"{p}/std"]
            if np.isfinite(st["desirable"]):
                out[f"/curriculum/{name}/desirable_share"] = st["desirable"]
                out[f"/curriculum/{name}/traversability"] = st["traversability"]
        return out

    def state_dict(self) -> dict[str, Any]:
        """The filters' states by type name (empty without a curriculum)."""
        return {name: f.state_dict() for name, f in zip(self.names, self.filters)}

    def load_state_dict(self, state: dict[str, Any], restart_at: int | None = None, by_type: bool = False) -> None:
        """Restore `state_dict()`; the terrain types must be the same as when it was saved. `restart_at`: the
        iteration this run continues from when its count starts anew (`ParticleFilterCurriculum.restart_at`).
        `by_type` (fine-tuning with another mix, e.g. `curriculum:hills,stairs,steps,hills,flat` after `rough`):
        a filter without a saved one of its name and free parameters starts from the first saved filter of its
        type with the same free parameters, or fresh if there is none (a new type, or a parameter now fixed);
        at least one filter must continue."""
        if by_type:
            state = self._by_type(state)
        if (not state) if by_type else (set(state) != set(self.names if self.filters else [])):
            raise ConfigError(f"curriculum state has terrain types {sorted(state)}, this env {sorted(self.names)}; "
                              f"resume with the terrain setting the run was started with")
        for name, f in zip(self.names, self.filters):
            if name in state:
                f.load_state_dict(state[name])
            if restart_at is not None:
                f.restart_at(restart_at)

    def _by_type(self, state: dict[str, Any]) -> dict[str, Any]:
        out = {}
        for name, spec, f in zip(self.names, self.specs, self.filters):
            same_type = [s for n, s in state.items() if filter_type(n) == spec.name and f.fits(s)]
            if name in state and f.fits(state[name]):
                out[name] = state[name]
            elif same_type:
                out[name] = same_type[0]
        return out

    def save_plots(self, folder: str | Path) -> list[Path]:
        """One PNG of the particle history per terrain type: `curriculum_<type>.png`."""
        paths = []
        for name, f in zip(self.names, self.filters):
            path = Path(folder) / f"curriculum_{name}.png"
            f.plot_history(path)
            paths.append(path)
        return paths


def make_terrain_stage(text: str, num_envs: int, seed: int, curriculum_cfg: CurriculumConfig,
                       edge_margin: float, evaluation: bool = False, policy_dt: float = 0.02,
                       nominal_friction: bool = False) -> FlatStage | TerrainStage:
    """`FlatStage` for 'flat', else a heightfield `TerrainStage` (arguments as `TerrainStage`)."""
    if text.strip() == "flat":
        return FlatStage(num_envs)
    return TerrainStage(text, num_envs, seed, curriculum_cfg, edge_margin, evaluation, policy_dt, nominal_friction)


def check_curriculum_state(text: str, curriculum_cfg: CurriculumConfig, state: dict[str, Any]) -> None:
    """Raise a one-line ConfigError if a checkpoint's curriculum `state` does not fit envs with terrain `text`
    (other types, other free parameters or another particle count); checked before any env is built."""
    specs, use = ([], False) if text.strip() == "flat" else parse_terrain(text)
    names = filter_names(specs) if use else []
    if set(state) != set(names):
        raise ConfigError(f"the checkpoint's curriculum has terrain types {sorted(state)}, this config's env "
                          f"{sorted(names)}; resume with the terrain setting the run was started with")
    for name, spec in zip(names, specs):
        saved = state[name]
        f = ParticleFilterCurriculum(spec, curriculum_cfg, np.random.default_rng(0))
        if not f.fits(saved) or len(saved.get("particles", [])) != curriculum_cfg.n_particle:
            raise ConfigError(f"the checkpoint's curriculum filter '{name}' has parameters {saved.get('params')} and "
                              f"{len(saved.get('particles', []))} particles, this config's {f.names} and "
                              f"{curriculum_cfg.n_particle}; resume with the curriculum settings the run was started with")
