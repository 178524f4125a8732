"""Heightfield terrain in the env, curriculum statistics, domain randomization and terrain commands (the terrain
evaluation and its scripts are in test_terrain_scripts.py). All tiny: a few envs, a few steps; the flat default
must stay as it was (obs sizes 124/79/203, one shared model)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.config import load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.mdp.env_random import STREAM_ENV, EnvRandom
from legged_lbc.mdp.observation_terms import SCAN_POINTS, SCAN_RADIUS, ObservationLayout
from legged_lbc.mdp.randomization import RandomizationConfig
from legged_lbc.terrain.queries import scan_offsets
from legged_lbc.terrain import CurriculumConfig, height_at
from legged_lbc.mdp.terrain_stage import TerrainStage
from legged_lbc.learning.training import TeacherRunner, TrainConfig

SIZES = {"policy": 124, "privileged": 79, "critic": 203}
LAYOUT = ObservationLayout.build(num_joints=12, num_feet=4, num_actions=16)
FRICTION, EXT_FORCE = LAYOUT.slice("privileged", "friction"), LAYOUT.slice("privileged", "external_force")
JOINT_POS, JOINT_VEL, COMMANDS = (LAYOUT.slice("policy", t) for t in ("joint_pos", "joint_vel", "commands"))
HARD = "curriculum:steps:height=0.3,width=0.2,stairs:direction=down,step_height=0.2,hills:amplitude=3.0"


def _env(terrain: str = "rough", n: int = 4, **kw) -> LeggedEnv:
    return LeggedEnv(EnvConfig(num_envs=n, num_threads=1, terrain=terrain, **kw))


def _zero(env: LeggedEnv) -> torch.Tensor:
    return torch.zeros(env.num_envs, env.num_actions)


def _tile_from_model(env: LeggedEnv, i: int) -> np.ndarray:
    """Env i's vertex heights as MuJoCo holds them (normalised data × elevation + geom z)."""
    m, hid = env.sim.models[i], env.terrain_stage.hfield_id
    rows, cols, adr = m.hfield_nrow[hid], m.hfield_ncol[hid], m.hfield_adr[hid]
    geom = np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_HFIELD)[0]
    data = m.hfield_data[adr:adr + rows * cols].astype(np.float64).reshape(rows, cols)
    return data * m.hfield_size[hid, 2] + m.geom_pos[geom, 2]


def _sizes(env: LeggedEnv) -> dict[str, int]:
    return {k: int(v.shape[-1]) for k, v in env.get_observations().items()}


def test_flat_default_unchanged():
    env = LeggedEnv(EnvConfig(num_envs=2, num_threads=1))
    assert _sizes(env) == SIZES and not env.terrain_stage.heightfield
    assert env.sim.models[0] is env.sim.models[1]           # one shared model, a plane
    assert env.robot.model.geom("floor").type == mujoco.mjtGeom.mjGEOM_PLANE
    cfg = load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml")
    assert cfg.env.terrain == "flat" and cfg.env.randomization == RandomizationConfig()
    env.close()


def test_rough_env_steps_with_correct_sizes():
    env = _env("rough", 4)
    types = [env.terrain_stage.specs[t].name for t in env.terrain_stage.type_of_env]
    assert types == ["hills", "steps", "stairs", "hills"]
    assert env.sim.models[0] is not env.sim.models[1]
    for _ in range(10):
        obs, rew, done, extras = env.step(_zero(env))
    assert _sizes(env) == SIZES
    assert all(torch.isfinite(v).all() for v in obs.values()) and torch.isfinite(rew).all()
    assert "floor" not in [env.robot.model.geom(i).name for i in range(env.robot.model.ngeom)]
    env.close()


def test_spawn_feet_above_terrain_and_not_inside_blocks():
    env = _env(HARD, 6)
    for i, d in enumerate(env.sim.datas):   # set_state ran mj_forward: no contact at all at spawn
        assert d.ncon == 0, f"env {i} ({env.terrain_stage.tiles[i].type}) touches something at spawn"
    r = env.robot.model.geom_size[env.robot.model.geom("foot_LF").id, 0]
    pts = env.foot_pos_w[:, :, None, :2] + r * np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]])
    ground = env.terrain.height_at(pts.reshape(6, -1, 2)).reshape(6, 4, 5).max(axis=2)
    assert (env.foot_pos_w[:, :, 2] - env.robot.foot_clearance - ground > 0.0).all()
    stairs = [i for i in range(6) if env.terrain_stage.tiles[i].type == "stairs"]
    assert np.allclose(env.state.base_pos[stairs, 0], -3.0) and np.allclose(env.state.gravity_b[stairs, 2], -1.0)
    assert np.allclose(np.arctan2(env.state.base_rot[stairs, 1, 0], env.state.base_rot[stairs, 0, 0]), 0.0)
    env.close()


def test_height_scan_matches_bilinear_query_on_the_env_tile():
    env = _env(HARD, 3)
    for _ in range(5):
        env.step(_zero(env))
    scan = scan_offsets(SCAN_RADIUS, SCAN_POINTS)
    for i in range(3):
        tile = _tile_from_model(env, i)
        assert np.abs(tile - env.terrain_stage.tiles[i].heights).max() < 1e-4 * max(1.0, np.ptp(tile))
        pts = env.foot_pos_w[i, :, None, :2] + scan                      # (4, 9, 2)
        h = height_at(tile, env.terrain_stage.cell_size, env.terrain_stage.base_tile.origin, pts.reshape(1, -1, 2))
        expect = np.clip(env.foot_pos_w[i, :, 2:3] - h.reshape(4, 9), -1.0, 1.0).ravel()
        np.testing.assert_allclose(np.clip(env.foot_scan[i], -1.0, 1.0), expect, atol=1e-3)
        scan_obs = env.get_observations()["privileged"][i, env.observation_layout().slice("privileged", "foot_scan")]
        np.testing.assert_allclose(scan_obs.numpy(), expect, atol=1e-3)
    env.close()


def test_update_from_a_flat_compile_matches_a_fresh_compile():
    """A tile compiled flat has its geom at the body origin (MuJoCo then ignores geom_pos): the update must
    also fix geom_sameframe, geom_size and the body BVH, or the surface stays at the compiled height."""
    from legged_lbc.terrain import add_heightfield, generators as G, update_heightfield

    def compiled(tile):
        spec = mujoco.MjSpec()
        add_heightfield(spec, tile, "terrain")
        return spec.compile()

    down = G.stairs(np.random.default_rng(0), 0.3, 0.2, "down")
    model, fresh = compiled(G.flat(np.random.default_rng(0), cell_size=0.025)), compiled(down)
    update_heightfield(model, 0, down)
    for name in ("geom_pos", "geom_size", "geom_sameframe", "geom_aabb", "bvh_aabb", "hfield_size"):
        np.testing.assert_allclose(getattr(model, name), getattr(fresh, name), atol=1e-6, err_msg=name)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    assert data.geom_xpos[0, 2] == pytest.approx(down.heights.min())


def test_tile_regenerates_at_reset():
    env = _env("steps", 2)
    before = [_tile_from_model(env, i) for i in range(2)]
    q_before = env.terrain_stage.query.heights.copy()
    env.reset_envs(np.array([0]))
    assert not np.allclose(_tile_from_model(env, 0), before[0])
    assert not np.allclose(env.terrain_stage.query.heights[0], q_before[0])
    np.testing.assert_array_equal(_tile_from_model(env, 1), before[1])
    env.close()


def test_curriculum_stats_in_extras_and_update_hook(tmp_path):
    cfg = load_config(TrainConfig, data={"env": {
        "num_envs": 3, "num_threads": 1, "terrain": "rough", "episode_length_s": 0.1,
        "curriculum": {"n_evaluate": 1, "n_traj": 1, "max_wait": 0, "n_particle": 2, "velocity_window_s": 0.02},
        # every env commanded to walk: steps slower than MIN_COMMAND record no traversability
        "commands": {"lin_vel_x": [0.5, 1.0], "zero_prob": 0.0}},
        "num_steps_per_env": 4})
    env = LeggedEnv(cfg.env)
    logs = [env.step(_zero(env))[3]["log"] for _ in range(5)]
    log = next(lg for lg in logs if "/curriculum/hills/amplitude_mean" in lg)
    for key in ("/curriculum/steps/height_std", "/curriculum/stairs/step_height_mean",
                "/curriculum/stairs/step_width_std", "/curriculum/hills/roughness_mean"):
        assert key in log and np.isfinite(log[key])
    runner = TeacherRunner(env, cfg, log_dir=None)
    runner.logger.on_iteration(5, {})                 # what the runner calls after each iteration
    assert all(f.counts["updates"] == 1 for f in env.terrain_stage.filters)
    log = next(lg for lg in (env.step(_zero(env))[3]["log"] for _ in range(6)) if "/curriculum/steps/height_mean" in lg)
    assert 0.0 <= log["/curriculum/stairs/desirable_share"] <= 1.0
    paths = env.save_curriculum_plots(tmp_path)
    assert sorted(p.name for p in paths) == ["curriculum_hills.png", "curriculum_stairs.png", "curriculum_steps.png"]
    assert all(p.stat().st_size > 1000 for p in paths)
    runner.save(str(tmp_path / "model_5.pt"))            # the curriculum travels with the checkpoint
    state = env.curriculum_state()
    env.close()

    env2 = LeggedEnv(cfg.env)
    assert env2.curriculum_state() != state
    runner2 = TeacherRunner(env2, cfg, log_dir=None)
    runner2.load(str(tmp_path / "model_5.pt"))
    assert env2.curriculum_state() == state
    assert [len(f.history) for f in env2.terrain_stage.filters] == [1, 1, 1]
    env2.close()

    # Fine-tuning an exported checkpoint (no optimizer; its lr in infos) continues its curriculum and lr.
    data = torch.load(tmp_path / "model_5.pt", weights_only=True)
    data.pop("optimizer_state_dict")
    data["infos"]["learning_rate"] = 3e-4
    torch.save(data, tmp_path / "exported.pt")
    env3 = LeggedEnv(cfg.env)
    runner3 = TeacherRunner(env3, cfg, log_dir=None)
    runner3.load(str(tmp_path / "exported.pt"), load_cfg={"actor": True, "critic": True, "optimizer": False,
                                                          "iteration": False})
    assert env3.curriculum_state() != state
    assert runner3.continue_curriculum(str(tmp_path / "exported.pt"))
    continued = env3.curriculum_state()
    for name, f in state.items():   # same particles; its clock restarts with the new run's iteration count
        assert continued[name]["particles"] == f["particles"] and continued[name]["replay"] == f["replay"]
        assert continued[name]["last_update"] == 0
        assert [h["iteration"] for h in continued[name]["history"]] == [h["iteration"] - 5 for h in f["history"]]
    runner3.continue_learning_rate(str(tmp_path / "exported.pt"))
    assert runner3.alg.learning_rate == pytest.approx(3e-4)
    for _ in range(6):                    # episodes of 5 steps end: trajectories for the filters
        env3.step(_zero(env3))
    runner3.logger.on_iteration(1, {})   # due at the new run's first iteration, not the old run's 6th
    assert all(f.counts["updates"] == 2 for f in env3.terrain_stage.filters)
    env3.close()

    # Another mix (more stairs envs; a new type): every filter starts from its type's saved one, a new type fresh.
    # A filter whose free parameters changed (hills with its frequency fixed) starts fresh too.
    for terrain, kept in (("curriculum:hills,stairs,steps,stairs", True), ("curriculum:slippery_hills", False),
                          ("curriculum:hills,slippery_hills", True), ("curriculum:hills:frequency=0.6,hills", True)):
        cfg.env.terrain, cfg.env.num_envs = terrain, 4
        env4 = LeggedEnv(cfg.env)
        runner4 = TeacherRunner(env4, cfg, log_dir=None)
        assert runner4.continue_curriculum(str(tmp_path / "exported.pt")) == kept
        mixed = env4.curriculum_state()
        if "frequency" in terrain:
            assert mixed["hills1"]["particles"] == state["hills"]["particles"]
            assert mixed["hills0"]["params"] == ["roughness", "amplitude"] and mixed["hills0"]["generation"] == 0
        elif terrain.endswith("slippery_hills") and kept:
            assert mixed["hills"]["particles"] == state["hills"]["particles"]
            assert mixed["slippery_hills"]["generation"] == 0 and mixed["slippery_hills"]["last_update"] == 0
        elif kept:
            assert sorted(mixed) == ["hills", "stairs1", "stairs3", "steps"]
            for name, saved in (("hills", "hills"), ("stairs1", "stairs"), ("stairs3", "stairs"), ("steps", "steps")):
                assert mixed[name]["particles"] == state[saved]["particles"]
        env4.close()


def test_randomization_friction_mass_motor_encoder_noise_per_env():
    r = RandomizationConfig()
    r.friction.enabled = True
    r.added_mass_kg, r.com_offset_m, r.motor_strength = [1.0, 5.0], [-0.05, 0.05], [0.8, 1.2]
    r.joint_pos_offset_rad = 0.05
    r.observation_noise.enabled = True
    env = _env("flat", 4, randomization=r)
    base, feet = env.randomizer.base_id, env.randomizer.foot_geoms
    masses = np.array([m.body_mass[base] for m in env.sim.models])
    assert len(set(masses)) == 4 and (masses > env.randomizer.nominal_mass).all()
    assert len({tuple(m.body_ipos[base]) for m in env.sim.models}) == 4
    fr = np.array([m.geom_friction[feet, 0] for m in env.sim.models])
    np.testing.assert_allclose(fr, env.friction)
    assert len(np.unique(fr)) == 16 and all((m.geom_priority[feet] == 1).all() for m in env.sim.models)
    obs, *_ = env.step(_zero(env))
    np.testing.assert_allclose(obs["privileged"][:, FRICTION].numpy(), env.friction, rtol=1e-6)
    assert env.randomizer.motor_scale.std() > 0
    off = env.randomizer.q_offset
    clean = obs["critic"][:, :LAYOUT.size("policy")].numpy()      # the critic sees the policy terms without noise
    np.testing.assert_allclose(clean[:, JOINT_POS], env.state.q + off - env.robot.default_joint_pos, atol=1e-5)
    noise = obs["policy"].numpy() - clean
    assert np.abs(noise[:, JOINT_POS]).max() <= 0.01 + 1e-6 and np.abs(noise[:, JOINT_VEL]).max() > 0.1
    assert np.abs(noise[:, COMMANDS]).max() == 0.0    # commands are exact
    old = env.friction.copy()
    env.reset_envs(np.array([0]))
    assert not np.allclose(env.friction[0], old[0]) and np.allclose(env.friction[1:], old[1:])
    env.close()


def test_pushes_appear_in_external_force():
    r = RandomizationConfig()
    r.push.enabled, r.push.interval_s, r.push.duration_s, r.push.force_n = True, [0.02, 0.02], [0.1, 0.1], [100.0, 100.0]
    env = _env("hills", 2, randomization=r)
    obs, *_ = env.step(_zero(env))
    f = env.external_force.copy()
    np.testing.assert_allclose(np.linalg.norm(f[:, :2], axis=1), 100.0)
    np.testing.assert_allclose(obs["privileged"][:, EXT_FORCE].numpy() * 100.0, f, rtol=1e-5)
    env.sim.sync()
    for i, d in enumerate(env.sim.datas):
        np.testing.assert_allclose(d.xfrc_applied[env.randomizer.base_id, :3], f[i])
    on = []
    for _ in range(8):   # the 0.1 s push stops after 5 policy steps, the next starts 0.02 s later
        obs, *_ = env.step(_zero(env))
        np.testing.assert_allclose(obs["privileged"][:, EXT_FORCE].numpy() * 100.0, env.external_force, rtol=1e-5)
        on.append(bool(env.external_force.any()))
    assert on[:3] == [True] * 3 and False in on[3:6] and on[-1]
    env.close()



@pytest.mark.parametrize("directional_threshold, speed_fraction, speed, expected", [
    (None, 0.5, 0.25, [1.0, 1.0]), (1.0, 0.5, 0.25, [1.0, 0.0]), (1.0, 0.5, 0.35, [1.0, 1.0]),
    (1.0, 0.75, 0.35, [1.0, 0.0]), (1.0, 0.75, 0.46, [1.0, 1.0])])
def test_stairs_traversability_can_ask_for_a_share_of_the_commanded_speed(directional_threshold, speed_fraction,
                                                                          speed, expected):
    """Hills and stairs envs walking at `speed` under a 0.6 m/s command: Lee et al.'s 0.2 m/s threshold (docs/design.md
    §4.2) counts both as traversing at 0.25 m/s; `directional_velocity_threshold: 1.0` asks stairs for
    `speed_fraction` of the commanded speed (0.3 m/s at one half, 0.45 m/s at three quarters)."""
    cfg = CurriculumConfig(velocity_window_s=0.02, directional_velocity_threshold=directional_threshold,
                           speed_fraction=speed_fraction)
    stage = TerrainStage("curriculum:hills,stairs", 2, 0, cfg, edge_margin=0.5)
    vel, cmd = np.array([[speed, 0.0, 0.0]] * 2), np.array([[0.6, 0.0, 0.0]] * 2)
    for _ in range(20):
        stage.track(vel, cmd, yaw=np.zeros(2))
    ids = np.arange(2)
    assert stage.traversability(ids, np.zeros(2, bool)).tolist() == expected
    assert stage.traversability(ids, np.ones(2, bool)).tolist() == [0.0, 0.0]     # a fall


def test_stairs_commands_hold_the_tile_heading():
    """On stairs ωz steers back to the stair direction (legged_gym's heading command), so a robot that drifts
    does not end up walking along the steps; elsewhere ωz is the sampled one."""
    from legged_lbc.mdp.commands import CommandSampler
    from legged_lbc.env_config import CommandConfig

    cs = CommandSampler(CommandConfig(), 4, 0.02, EnvRandom(0, STREAM_ENV, 4))
    cs.steers = np.array([True, True, True, False])
    cs.commands[:] = cs.drawn[:] = [[0.6, 0.0, 0.0], [0.6, 0.0, 0.0], [0.0, 0.0, 0.0], [0.6, 0.0, 0.3]]
    cs.heading[:] = [0.4, np.pi - 0.1, 0.4, 0.4]
    cs.hold_heading(np.array([0.0, -np.pi + 0.1, 0.0, 0.0]))
    np.testing.assert_allclose(cs.commands[:, 2], [0.2, -0.1, 0.0, 0.3])   # wrapped; standing still; not stairs
    cs.heading[0] = 3.0
    cs.hold_heading(np.zeros(4))
    assert cs.commands[0, 2] == 1.0                                      # clipped to ang_vel_z

    env = _env("curriculum:stairs:step_height=0.02,hills:amplitude=0.2", 2, curriculum={"velocity_window_s": 0.02})
    env.commands.fixed = np.array([0.6, 0.0, 0.0])
    env.reset_envs(np.arange(2))
    assert env.commands.heading[0] == pytest.approx(env.terrain_stage.tiles[0].spawn_yaw)
    env.commands.heading[:] += 0.5                   # as if the robot had turned 0.5 rad away from the stairs
    env.step(_zero(env))
    assert env.commands.commands[0, 2] == pytest.approx(0.25, abs=0.02)
    assert env.commands.commands[1, 2] == 0.0          # hills: the fixed command's ωz
    for _ in range(3):
        env.step(_zero(env))
    assert (env.terrain_stage._tr_count > 0).all()      # the steering ωz is no command change for the curriculum
    env.close()


def test_heading_commands_steer_a_share_of_the_omnidirectional_envs():
    """`heading_prob`: that share of the non-stairs commands steers ωz to a random heading (legged_gym's heading
    commands), the rest keep the drawn ωz; forward-only envs always steer to the tile heading."""
    from legged_lbc.mdp.commands import CommandSampler
    from legged_lbc.env_config import CommandConfig

    n = 4000
    cs = CommandSampler(CommandConfig(heading_prob=0.3, zero_prob=0.0), n, 0.02, EnvRandom(0, STREAM_ENV, n))
    cs.forward_only = np.arange(n) % 4 == 0
    cs.resample(np.arange(n))
    free = ~cs.forward_only
    assert cs.steers[cs.forward_only].all()
    assert abs(cs.steers[free].mean() - 0.3) < 0.03
    assert np.all(np.abs(cs.heading[free & cs.steers]) <= np.pi) and cs.heading[free & cs.steers].std() > 1.5
    drawn_wz = cs.commands[:, 2].copy()
    cs.hold_heading(np.zeros(n))
    np.testing.assert_allclose(cs.commands[~cs.steers, 2], drawn_wz[~cs.steers])
    steered = cs.steers & free
    np.testing.assert_allclose(cs.commands[steered, 2], np.clip(0.5 * cs.heading[steered], -1.0, 1.0))
    assert np.all(cs.drawn[:, 2] == drawn_wz)           # the drawn command does not change with steering

