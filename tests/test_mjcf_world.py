"""The target world in another MJCF (issue #24; legged_lbc/learning/mjcf_world.py): in our own model through the
MJCF path it is the student's env bit for bit (full randomization, terrain, keyed draws per global env index); in
MuJoCo Menagerie's ANYmal C its frames are the deploy runner's bit for bit; the fine-tune's critic reads only the
student's history; a 2-iteration fine-tune there writes a student checkpoint that evaluates, and resumes; bad worlds
are refused with one line. The shipped student (and its ONNX export) is the policy throughout."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError, load_config
from legged_lbc.eval.sim2sim import MENAGERIE_ANYMAL_C, OURS
from legged_lbc.learning.checkpoint import STUDENT, Checkpoint
from legged_lbc.learning.student_training import StudentTrainConfig
from legged_lbc.mdp.env_random import global_env_offset

STUDENT_PT = REPO_ROOT / "export/anymal_c/student.pt"
STUDENT_ONNX = REPO_ROOT / "export/anymal_c/student.onnx"
CONFIG = REPO_ROOT / "configs/student_rl_menagerie.yaml"
ROBOT_ONLY = ["rewards.weights.foot_clearance=0", "rewards.weights.body_collision=0"]
"""What the target world refuses to reward (terrain, contact forces), as env overrides."""
needs_menagerie = pytest.mark.skipif(not MENAGERIE_ANYMAL_C.is_file(),
                                     reason=f"Menagerie's ANYmal C not at {MENAGERIE_ANYMAL_C}")


def _student_env(overrides: list[str]):
    """The shipped student's training env (terrain curriculum, randomization, noise), small."""
    data = Checkpoint.load(STUDENT_PT).config
    return load_config(StudentTrainConfig, data=data, overrides=[f"env.{o}" for o in overrides]).env


def _world(env_cfg, mjcf=OURS):
    from legged_lbc.learning.mjcf_world import MjcfWorldEnv

    return MjcfWorldEnv(env_cfg, mjcf)


def test_in_our_model_the_mjcf_world_is_the_student_env_bit_for_bit():
    """Our model through the MJCF path (load_foreign_robot, foreign_state) = EstimateRewardEnv: every group, reward,
    done and the student's window equal over 15 steps of random actions on the student's terrain with its whole
    randomization (friction, payload, motor strength, encoder offsets, pushes, noise); the same attributes; a reset
    draws the same joints, FTG phases and commands (only the spawn height differs: the world stands on the model's
    own feet)."""
    from legged_lbc.learning.target_world import EstimateRewardEnv

    cfg = _student_env(["num_envs=3", "num_threads=1", "seed=5", "terrain=curriculum:hills,stairs:direction=up",
                        "randomization.push.interval_s=[0.1,0.2]", *ROBOT_ONLY])
    ref, world = EstimateRewardEnv(cfg), _world(cfg)
    try:
        assert set(vars(ref)) <= set(vars(world))
        assert world.obs_layout.as_dict() == ref.obs_layout.as_dict()
        assert np.abs(world.sim.qpos - ref.sim.qpos).max() < 2e-3
        world.sim.set_state(np.arange(3), ref.sim.qpos, ref.sim.qvel)
        world._read_state()
        o_ref, o_world = ref.refresh_observations(), world.refresh_observations()
        gen = torch.Generator().manual_seed(0)
        for _ in range(15):
            for k in o_ref.keys():
                assert torch.equal(o_ref[k], o_world[k]), k
            act = 0.5 * torch.randn(3, ref.num_actions, generator=gen)
            (o_ref, r_ref, d_ref, _), (o_world, r_world, d_world, _) = ref.step(act), world.step(act)
            assert torch.equal(r_ref, r_world) and torch.equal(d_ref, d_world)
        assert np.array_equal(ref.observation_history(), world.observation_history())
        assert (ref.external_force != 0).any()                 # the pushes ran, identically
        for env in (ref, world):
            env.reset_envs(np.array([1]))
        idx = ref.robot.qpos_idx
        assert np.array_equal(ref.sim.qpos[:, idx], world.sim.qpos[:, idx])
        assert np.allclose(ref.sim.qpos[:, [0, 1, 3, 4, 5, 6]], world.sim.qpos[:, [0, 1, 3, 4, 5, 6]], atol=1e-12)
        assert np.array_equal(ref.actions_stage.ftg.phase, world.actions_stage.ftg.phase)
        assert np.array_equal(ref.commands.commands, world.commands.commands)
    finally:
        ref.close()
        world.close()


def test_a_ranks_share_of_the_world_draws_what_one_process_draws_for_those_envs():
    cfg = _student_env(["num_envs=4", "num_threads=1", "terrain=flat", *ROBOT_ONLY])
    whole = _world(cfg)
    cfg.num_envs = 2
    with global_env_offset(2):
        share = _world(cfg)
    try:
        assert np.array_equal(whole.sim.qpos[2:], share.sim.qpos)
        assert np.array_equal(whole.commands.commands[2:], share.commands.commands)
        assert np.array_equal(whole.randomizer.motor_scale[2:], share.randomizer.motor_scale)
        assert torch.equal(whole.get_observations()["student"][2:], share.get_observations()["student"])
    finally:
        whole.close()
        share.close()


@needs_menagerie
def test_in_menagerie_the_worlds_frames_are_the_deploy_runners():
    """Menagerie's own physics (2 ms, 10 physics steps per policy step, its 45 kg, condim-6 feet), driven by the ONNX
    student through the deploy runner fed with the world's state: the runner's o_t and 101-frame window equal the
    world's student group and history exactly, its joint targets the world's to 1e-12."""
    from legged_lbc.deploy.runner import PolicyRunner

    cfg = _student_env(["num_envs=2", "num_threads=1", "terrain=flat", "seed=5",
                        "randomization.observation_noise.enabled=false", "randomization.joint_pos_offset_rad=0",
                        *ROBOT_ONLY])
    env = _world(cfg, str(MENAGERIE_ANYMAL_C))
    try:
        m = env.robot.model
        assert m.opt.timestep == 0.002 and env.cfg.decimation == 10 and env.dt == cfg.policy_dt == 0.02
        assert env.robot.info["mass_kg"] < 48 and (m.geom_condim[env.robot.foot_geoms] == 6).all()
        runner = PolicyRunner(STUDENT_ONNX, num_robots=2, expected_layout=env.observation_layout(),
                              expected_history=cfg.student_history)
        runner.reset(phases=env.actions_stage.ftg.phase.copy())
        obs = env.get_observations()
        for _ in range(20):
            s = env.sensed
            runner.step(s.q, s.qd, s.base_quat, s.ang_vel_b, s.lin_vel_b, env.commands.commands)
            assert np.array_equal(runner.observation, obs["student"].numpy())
            assert np.array_equal(runner.window(), env.observation_history())
            obs, _, done, _ = env.step(torch.from_numpy(runner.raw_actions))
            assert np.abs(runner.joint_targets - env.joint_targets).max() < 1e-12 and not done.any()
        assert (env.state.base_pos[:, 2] > 0.4).all()          # the student walks in Menagerie's model
    finally:
        env.close()


@needs_menagerie
def test_on_steps_every_menagerie_foot_starts_above_the_ground_under_it():
    """A foot beyond the spawn point may stand over a higher step: the robot is raised until every foot sphere's
    bottom is drop_height above the highest ground under it (centre and rim)."""
    import mujoco

    from legged_lbc.terrain import height_at

    cfg = _student_env(["num_envs=16", "num_threads=1", "terrain=steps:width=0.3,height=0.2", *ROBOT_ONLY])
    env = _world(cfg, str(MENAGERIE_ANYMAL_C))
    try:
        r, d, tq = env.robot, mujoco.MjData(env.robot.model), env.terrain_stage.query
        rim = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        clearance = []
        for i in range(cfg.num_envs):
            d.qpos[:] = env.sim.qpos[i]
            mujoco.mj_kinematics(r.model, d)
            c = d.geom_xpos[r.foot_geoms]
            pts = (c[:, None, :2] + r.foot_radius[:, None, None] * rim).reshape(1, -1, 2)
            ground = height_at(tq.heights[i:i + 1], tq.cell_size[i:i + 1], tq.origin[i:i + 1], pts).reshape(4, 5)
            clearance.append(c[:, 2] - r.foot_radius - ground.max(axis=1))
        clearance = np.array(clearance)
        assert clearance.min() >= cfg.init_state.drop_height - 1e-9
        assert np.isclose(clearance.min(axis=1), cfg.init_state.drop_height).sum() >= cfg.num_envs // 2  # not too high
    finally:
        env.close()


def _menagerie_cfg(extra=()):
    from legged_lbc.learning.student_rl_training import load_student_rl_config

    small = ["env.num_envs=4", "env.num_threads=1", "num_steps_per_env=8", "env.episode_length_s=0.14",
             f"target.mjcf={MENAGERIE_ANYMAL_C}", "algorithm.warmup_max_iterations=1", *extra]
    return load_student_rl_config(CONFIG, small, student=str(STUDENT_PT))


@needs_menagerie
def test_the_menagerie_fine_tunes_critic_reads_only_the_students_history():
    from legged_lbc.learning.mjcf_world import MjcfWorldEnv
    from legged_lbc.learning.student_rl_training import StudentRLRunner, rsl_rl_student_rl_config
    from legged_lbc.learning.target_world import target_env_class

    cfg = _menagerie_cfg(["env.terrain=flat"])
    rl = rsl_rl_student_rl_config(cfg)
    assert rl["obs_groups"] == {"actor": ["student"], "critic": ["student"]} and "teacher" not in rl
    env = target_env_class(cfg.target)(cfg.env)
    assert isinstance(env, MjcfWorldEnv) and env.robot.info["mjcf"] == str(MENAGERIE_ANYMAL_C)
    runner = StudentRLRunner(env, cfg, None)
    try:
        runner.init_student(str(STUDENT_PT))
        alg = runner.alg
        assert alg.teacher is None and alg.sequence_critic and alg.critic.obs_groups == ["student"]
        obs = env.get_observations()
        other = obs.clone()
        for group in ("policy", "privileged", "critic"):
            other[group] = obs[group] + 1.0
        window = torch.from_numpy(env.observation_history())
        values = []
        with torch.no_grad():
            for o in (obs, other, obs.clone().update({"student": obs["student"] + 1.0})):
                alg.critic.prime(window[:, :-1])
                values.append(alg.critic(o))
        assert torch.equal(values[0], values[1]) and not torch.allclose(values[0], values[2])
    finally:
        runner.logger.bar.close()
        env.close()


@needs_menagerie
def test_a_two_iteration_menagerie_fine_tune_writes_a_student_checkpoint_that_evaluates_and_resumes(tmp_path):
    from legged_lbc.eval.policies import evaluate_policy, policy_env_config
    from legged_lbc.learning.checkpoint import latest_checkpoint
    from legged_lbc.learning.mjcf_world import MjcfWorldEnv
    from legged_lbc.learning.student_rl_training import train_student_rl

    per_iteration = 8 * 4 * 0.02                                  # steps x envs x policy dt of robot time
    cfg = _menagerie_cfg(["env.terrain=curriculum:hills,stairs:direction=up", f"target.robot_time_s={2 * per_iteration}"])
    holder: dict = {}
    stats: list[dict] = []
    train_student_rl(cfg, tmp_path, runner_holder=holder, on_iteration=lambda it, s: stats.append(dict(s)))
    assert cfg.max_iterations == 2 and isinstance(holder["runner"].env, MjcfWorldEnv)
    assert [s["robot_time_s"] for s in stats] == pytest.approx([per_iteration, 2 * per_iteration])
    assert all(np.isfinite(s["mean_reward"]) for s in stats)  # 7-step episodes end inside each 8-step rollout
    path = latest_checkpoint(tmp_path)
    ckpt = Checkpoint.load(path).require_kind(STUDENT)
    assert path.name == "model_1.pt" and ckpt.iteration == 1 and "teacher" not in ckpt.infos
    assert ckpt.data["rl_state"]["actor_updates"] == 1          # one warm-up iteration, then the actor learned
    shipped = Checkpoint.load(STUDENT_PT).weights
    assert any(not torch.equal(shipped[k], v) for k, v in ckpt.weights.items() if k in shipped)
    assert ckpt.config["env"]["decimation"] == 4 and ckpt.config["env"]["sim"]["timestep"] == 0.005  # the student's env
    assert list(tmp_path.glob("events.out.tfevents.*"))
    result = evaluate_policy(path, policy_env_config(path), episodes=2, seconds=0.3, seed=0)
    assert result.episodes == 2 and np.isfinite(result.mean_progress_m)
    cfg.target.robot_time_s = 3 * per_iteration
    train_student_rl(cfg, tmp_path, resume=True)
    resumed = Checkpoint.load(latest_checkpoint(tmp_path))
    assert resumed.iteration == 2 and resumed.data["rl_state"]["actor_updates"] == 2


def test_a_world_missing_a_joint_and_other_bad_worlds_are_refused_with_one_line(tmp_path):
    def refused(extra, match):
        with pytest.raises(ConfigError, match=match) as info:
            _menagerie_cfg(extra)
        assert "\n" not in str(info.value)

    if MENAGERIE_ANYMAL_C.is_file():
        tree = ET.parse(MENAGERIE_ANYMAL_C)
        next(j for j in tree.getroot().iter("joint") if j.get("name") == "LF_KFE").set("name", "LF_KNEE")
        tree.write(tmp_path / "no_kfe.xml")
        refused([f"target.mjcf={tmp_path / 'no_kfe.xml'}"], r"target.mjcf: .* lacks the policy's joints \['LF_KFE'\]")
        refused(["env.latency.action_steps=[1,1]"], "target.mjcf: latency is not supported in another MJCF")
        refused(["env.sim.timestep=0.0051"], r"not a whole number of the model's 0.002 s timesteps")
        with pytest.raises(ConfigError, match=r"lacks the policy's joints \['LF_KFE'\]"):
            _world(_student_env(["num_envs=1", *ROBOT_ONLY]), str(tmp_path / "no_kfe.xml"))
    refused(["target.mjcf=no/such/world.xml"], r"target.mjcf 'no/such/world.xml' does not exist")
    refused([f"target.mjcf={OURS}", "target.enabled=false"], "set target.enabled=true")
