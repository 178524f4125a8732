"""The left–right / front–back mirrors (legged_lbc/learning/symmetry.py): data checks, the refusals, the terrain
queries and MuJoCo as ground truth, the rsl_rl contract and the training config wiring."""

from __future__ import annotations

from dataclasses import asdict
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError, load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.learning.symmetry import (MIRROR_RULES, MODES, REFLECTIONS, ObservationMirror, SymmetryAugmentation,
                                          check_mode, policy_asymmetry, transform_block)
from legged_lbc.learning.training import PPOConfig, TrainConfig, rsl_rl_config
from legged_lbc.mdp.observation_terms import ObservationLayout
from legged_lbc.mdp.observations import ObservationBuilder
from legged_lbc.terrain import queries

LAYOUT = ObservationLayout.build(12, 4, 16, student=True)
BODY_LAYOUT = ObservationLayout.build(12, 4, 16, student=True, privileged_body=True)
FLAT = REPO_ROOT / "configs" / "teacher_flat.yaml"


def _signs(name: str) -> np.ndarray:
    """The reflection S of a transform, as the signs of a polar vector."""
    return transform_block("polar", name)[1]


def _legs(name: str) -> np.ndarray:
    return transform_block("leg_scalar", name)[0]


@pytest.mark.parametrize("layout", [LAYOUT, BODY_LAYOUT], ids=["default", "privileged_body"])
def test_every_mirror_is_a_signed_permutation_involution_covering_every_term(layout):
    for mode in ("lr", "lr_fb"):
        m = ObservationMirror(layout, "ftg", mode)
        assert m.copies == 1 + len(MODES[mode])
        for group, perms in list(m.groups.items()) + [("actions", m.actions)]:
            size = 16 if group == "actions" else layout.size(group)
            for index, sign in perms:
                assert sorted(index.tolist()) == list(range(size)), group
                assert set(np.abs(sign).tolist()) == {1.0}
                x = np.random.default_rng(0).standard_normal((5, size))
                once = m.mirror(x, (index, sign))
                assert not np.allclose(once, x)          # a mirror changes something ...
                assert np.array_equal(m.mirror(once, (index, sign)), x)   # ... and twice is the identity
    assert set(MIRROR_RULES) == {t.name for terms in BODY_LAYOUT.groups.values() for t in terms}


def test_mirror_conventions():
    m = ObservationMirror(LAYOUT, "ftg", "lr")
    pol = np.arange(LAYOUT.size("policy"), dtype=float) + 1.0
    out = m.mirror(pol, m.groups["policy"][0])
    def at(term, v=out):
        return v[LAYOUT.slice("policy", term)]
    assert np.array_equal(at("commands"), [1, -2, -3])                  # (vx, vy, ωz) → (vx, −vy, −ωz)
    assert np.array_equal(at("ang_vel"), [-10, 11, -12])                # axial: x and z negated
    assert np.array_equal(at("joint_pos")[:3], [-16, 17, 18])            # LF ← RF, HAA negated
    act = m.mirror(np.arange(16.0) + 1, m.actions[0])
    assert np.array_equal(act[:4], [2, 1, 4, 3])                         # frequency offsets: legs swapped
    assert np.array_equal(act[4:7], [8, -9, 10])                         # LF residual ← RF's, y negated


def test_refusals_name_what_is_wrong():
    with pytest.raises(ConfigError, match="unknown mode 'xy'"):
        check_mode("xy")
    with pytest.raises(ConfigError, match="ppo.symmetry: unknown mode 'sideways'"):
        load_config(TrainConfig, FLAT, ["ppo.symmetry=sideways"])
    assert load_config(TrainConfig, FLAT, ["ppo.symmetry=off"]).ppo.symmetry == "off"   # YAML's off is False
    missing = {k: v for k, v in MIRROR_RULES.items() if k != "friction"}
    with pytest.raises(ConfigError, match=r"'privileged.friction' has no mirror rule"):
        ObservationMirror(LAYOUT, "ftg", "lr", rules=missing)
    wrong = dict(MIRROR_RULES, phase=("leg_scalar", 1))
    with pytest.raises(ConfigError, match=r"'policy.phase' has size 8, its mirror rule 'leg_scalar' x 1 covers 4"):
        ObservationMirror(LAYOUT, "ftg", "lr", rules=wrong)
    stairs = SimpleNamespace(terrain_stage=SimpleNamespace(directional=np.array([False, True])),
                             cfg=SimpleNamespace(terrain="curriculum:hills,stairs:direction=up"))
    with pytest.raises(ConfigError, match="front–back mirrors are invalid on directional terrain"):
        SymmetryAugmentation("lr_fb").bind(stairs)
    aug = SymmetryAugmentation("lr")
    aug.mirror = ObservationMirror(LAYOUT, "ftg", "lr")
    with pytest.raises(ConfigError, match="group 'depth' has no mirror"):
        aug(obs=TensorDict({"depth": torch.zeros(2, 3)}, batch_size=[2]))


class _Tile:
    def __init__(self, h, cell, origin):
        self.h, self.cell, self.origin = h, cell, origin

    def height_at(self, xy):
        return queries.height_at(self.h, self.cell, self.origin, xy)

    def normal_at(self, xy):
        return queries.normal_at(self.h, self.cell, self.origin, xy)


@pytest.mark.parametrize("name", ["lr", "fb", "lr+fb"])
def test_foot_scan_and_normals_mirror_with_the_terrain(name):
    """World-axes terms: the scan and normals of mirrored feet over the mirrored tile are the mirrored terms."""
    rng = np.random.default_rng(1)
    h, cell, origin = rng.uniform(0, 0.3, (1, 40, 50)), 0.1, np.array([-2.4, -1.9])
    tile_m, origin_m = h, origin.copy()
    for n in name.split("+"):     # reflect the grid: y → −y flips rows, x → −x flips columns
        axis = REFLECTIONS[n].axis
        tile_m = np.flip(tile_m, axis=2 - axis)
        origin_m[axis] = -(origin[axis] + (h.shape[2 - axis] - 1) * cell)
    feet = np.concatenate([rng.uniform(-1.2, 1.2, (3, 4, 2)), rng.uniform(0.2, 0.4, (3, 4, 1))], axis=2)
    m = ObservationMirror(ObservationLayout.build(12, 4, 16), "ftg", "lr_fb")
    t = m.transforms.index(name)
    feet_m = feet[:, _legs(name)] * _signs(name)
    scan, normals = ObservationBuilder.foot_scan(feet, _Tile(np.ascontiguousarray(h), cell, origin))
    scan_m, normals_m = ObservationBuilder.foot_scan(feet_m, _Tile(np.ascontiguousarray(tile_m), cell, origin_m))
    priv = {"foot_scan": scan, "foot_normals": normals}
    full = ObservationLayout.build(12, 4, 16)
    x = np.zeros((3, full.size("privileged")))
    for k, v in priv.items():
        x[:, full.slice("privileged", k)] = v
    mx = m.mirror(x, m.groups["privileged"][t])
    assert np.abs(mx[:, full.slice("privileged", "foot_scan")] - scan_m).max() < 1e-12
    assert np.abs(mx[:, full.slice("privileged", "foot_normals")] - normals_m).max() < 1e-12


# ------------------------------------------------------------------ MuJoCo as the ground truth
def _mirror_state(qpos, qvel, robot, name):
    """World reflection S of a free-base state: base position S p, attitude S R S (quaternion (w, det(S) S v)),
    linear velocity S v, angular velocity det(S) S ω (axial), joints through the joint mirror."""
    s, (ji, js) = _signs(name), transform_block("joints", name)
    det = np.prod(s)
    qp, qv = qpos.copy(), qvel.copy()
    qp[..., :3], qp[..., 4:7] = s * qpos[..., :3], det * s * qpos[..., 4:7]
    qv[..., :3], qv[..., 3:6] = s * qvel[..., :3], det * s * qvel[..., 3:6]
    qp[..., robot.qpos_idx] = qpos[..., robot.qpos_idx][..., ji] * js
    qv[..., robot.qvel_idx] = qvel[..., robot.qvel_idx][..., ji] * js
    return qp, qv


def _symmetrize_inertia(model, robot, name):
    """Give each body the exact mirror of its partner's inertial (mass, CoM, inertia; the base: averaged with its
    own mirror). The BVH MuJoCo built around the old inertial frames goes stale: the caller turns the midphase off."""
    swap = {"lr": dict(LF="RF", RF="LF", LH="RH", RH="LH"), "fb": dict(LF="LH", LH="LF", RF="RH", RH="RF")}[name]
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody)]
    s = _signs(name)
    qpos = model.qpos0.copy()
    qpos[robot.qpos_idx] = robot.default_joint_pos + 0.1
    qpos_m, _ = _mirror_state(qpos, np.zeros(model.nv), robot, name)
    d, dm = mujoco.MjData(model), mujoco.MjData(model)
    d.qpos[:], dm.qpos[:] = qpos, qpos_m
    mujoco.mj_forward(model, d)
    mujoco.mj_forward(model, dm)

    def set_inertial(b, com_w, inertia_w, frame):
        model.body_ipos[b] = frame[1].T @ (com_w - frame[0])
        w, v = np.linalg.eigh(frame[1].T @ inertia_w @ frame[1])
        v[:, 0] *= np.sign(np.linalg.det(v))
        mujoco.mju_mat2Quat(model.body_iquat[b], v.flatten())
        model.body_inertia[b] = w

    done: set[int] = set()
    for b in range(1, model.nbody):
        bm = names.index(swap[names[b][:2]] + names[b][2:]) if names[b][:2] in swap else b
        if b in done:
            continue
        r = d.ximat[b].reshape(3, 3)
        inertia = s[:, None] * (r @ np.diag(model.body_inertia[b]) @ r.T) * s[None]
        com = s * d.xipos[b]
        if bm == b:   # the base: halfway between itself and its mirror
            rm = dm.ximat[b].reshape(3, 3)
            com = 0.5 * (com + dm.xipos[b])
            inertia = 0.5 * (inertia + rm @ np.diag(model.body_inertia[b]) @ rm.T)
        set_inertial(bm, com, inertia, (dm.xpos[bm], dm.xmat[bm].reshape(3, 3)))
        model.body_mass[bm] = model.body_mass[b]
        done |= {b, bm}


def _mirrored_rollout(env, mirror, name, steps=6, seed=0):
    """Env 0 from a standing state, env 1 from its mirror, driven by random actions and their mirrors; returns the
    largest |mirror(o₀) − o₁| per term over the steps and the largest relative group error."""
    t = mirror.transforms.index(name)
    robot, rng = env.robot, np.random.default_rng(seed)
    env.reset_envs(np.arange(2))
    qpos, qvel = env.sim.qpos[0].copy(), np.zeros(robot.model.nv)
    q = robot.default_joint_pos + rng.uniform(-0.05, 0.05, 12)
    yaw, tilt = rng.uniform(-3, 3), 0.02
    quat = np.array([np.cos(yaw / 2), tilt, -tilt, np.sin(yaw / 2)])
    qpos[3:7], qpos[robot.qpos_idx], qpos[:2] = quat / np.linalg.norm(quat), q, [0.3, -0.2]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, qpos[3:7])
    feet = env.actions_stage.kin.forward(q[None])[0] @ rot.reshape(3, 3).T
    qpos[2] = -feet[:, 2].min() + robot.foot_clearance            # the lowest foot on the ground
    qvel[:6] = rng.uniform(-0.2, 0.2, 6)
    qvel[robot.qvel_idx] = rng.uniform(-0.5, 0.5, 12)
    qpos_m, qvel_m = _mirror_state(qpos, qvel, robot, name)
    env.sim.set_state(np.arange(2), np.stack([qpos, qpos_m]), np.stack([qvel, qvel_m]))
    cmd = np.array([0.5, 0.2, 0.4])
    env.commands.commands[:] = env.commands.drawn[:] = [cmd, cmd * transform_block("command", name)[1]]
    phase = rng.uniform(0, 2 * np.pi, 4)
    env.actions_stage.ftg.phase[:] = [phase, phase[_legs(name)]]
    env._read_state()
    obs = env.refresh_observations()
    worst: dict[str, float] = {}
    rel = 0.0
    for _ in range(steps):
        a = rng.normal(0.0, 0.3, 16)
        obs, *_ = env.step(torch.tensor(np.stack([a, mirror.mirror(a, mirror.actions[t])]), dtype=torch.float32))
        for g in ("policy", "privileged"):
            o0, o1 = obs[g][0].double().numpy(), obs[g][1].double().numpy()
            diff = mirror.mirror(o0, mirror.groups[g][t]) - o1
            rel = max(rel, float(np.linalg.norm(diff) / np.linalg.norm(o1)))
            layout = env.observation_layout()
            for term in layout.groups[g]:
                err = float(np.abs(diff[layout.slice(g, term.name)]).max())
                worst[term.name] = max(worst.get(term.name, 0.0), err)
    return worst, rel


@pytest.fixture(scope="module")
def pd_env():
    cfg = load_config(TrainConfig, FLAT, ["env.num_envs=2", "env.actuator.type=pd", "env.num_threads=1",
                                          "env.commands.resample_time_s=[100,100]"]).env
    env = LeggedEnv(cfg)
    yield env
    env.close()


def test_mirrored_state_reaches_the_mirrored_state(pd_env):
    """On a plane with ideal PD, 6 policy steps (0.12 s) of random actions with feet making contact:
    - with every body's inertial made the exact mirror of its partner's (and the stale BVH midphase off), the
      mirrored state reaches the mirrored observations to < 1e-3 in every term (measured: 1e-5 lr, 2e-4 fb:
      the solver's tolerance and contact rounding), left–right and front–back;
    - with the URDF as shipped, left–right to < 2 % of the observation norm (measured 0.5–0.7 %, joint velocities
      off by up to 0.05 rad/s): ANYmal C's URDF is not exactly symmetric (base CoM y −0.2 mm, hip/thigh inertias);
      front–back still less (base CoM 1.8 cm behind the hips' centre: 2–3.5 %, joint velocities off by up to
      0.28 rad/s)."""
    env = pd_env
    mirror = ObservationMirror(env.observation_layout(), "ftg", "lr_fb")
    _, rel_raw = _mirrored_rollout(env, mirror, "lr")
    assert rel_raw < 0.02
    _, rel_fb_raw = _mirrored_rollout(env, mirror, "fb")
    wrong = ObservationMirror(env.observation_layout(), "ftg", "lr", rules=dict(MIRROR_RULES, ang_vel=("polar", 1)))
    model = env.sim.models[0]
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    for name in ("lr", "fb"):
        saved = [a.copy() for a in (model.body_mass, model.body_ipos, model.body_iquat, model.body_inertia)]
        _symmetrize_inertia(model, env.robot, name)
        worst, rel = _mirrored_rollout(env, mirror, name)
        assert max(worst.values()) < 1e-3, (name, {k: v for k, v in worst.items() if v >= 1e-3})
        assert rel < 1e-4
        if name == "lr":   # the test can fail: a wrong rule (angular velocity as a polar vector) is caught
            _, rel_wrong = _mirrored_rollout(env, wrong, "lr")
            assert rel_wrong > 100 * rel
        model.body_mass[:], model.body_ipos[:], model.body_iquat[:], model.body_inertia[:] = saved
    assert rel_fb_raw > rel_raw       # front–back: the shipped robot's own asymmetry is larger


def test_augmentation_contract_and_policy_asymmetry(pd_env):
    """rsl_rl calls f(env=, obs=, actions=) and wants k×B rows, originals first; either input may be None."""
    from legged_lbc.learning.policy import load_policy

    env = pd_env
    obs = env.refresh_observations()
    aug = SymmetryAugmentation("lr_fb")
    obs4, act4 = aug(env=env, obs=obs, actions=torch.ones(2, 16))
    assert obs4.batch_size[0] == 8 and act4.shape == (8, 16)
    assert torch.equal(obs4["critic"][:2], obs["critic"]) and torch.equal(act4[:2], torch.ones(2, 16))
    twice, _ = SymmetryAugmentation("lr")(env=env, obs=SymmetryAugmentation("lr")(env=env, obs=obs)[0][2:])
    assert torch.equal(twice[2:]["policy"], obs["policy"])
    assert aug(env=env, obs=None, actions=torch.ones(2, 16))[0] is None
    teacher = load_policy(REPO_ROOT / "export" / "anymal_c" / "teacher_flat.pt", env)
    mirror = aug.mirror
    raw = policy_asymmetry(teacher, obs, mirror)
    assert raw["lr"] > 1e-3
    def symmetric(o):
        b = o.batch_size[0]
        a = teacher(SymmetryAugmentation("lr")(env=env, obs=o)[0])
        return 0.5 * (a[:b] + SymmetryAugmentation("lr")(env=env, actions=a[b:])[1][b:])
    assert policy_asymmetry(symmetric, obs, mirror)["lr"] < 1e-5


def test_training_config_wiring():
    off = rsl_rl_config(TrainConfig())["algorithm"]
    legacy = {k: v for k, v in asdict(PPOConfig()).items()
              if k not in ("symmetry", "symmetry_augmentation", "mirror_loss_coeff")}
    assert off == {"class_name": "PPO", **legacy}          # off: the algorithm config of before, key for key
    cfg = load_config(TrainConfig, FLAT, ["ppo.symmetry=lr", "ppo.mirror_loss_coeff=0.5"])
    sym = rsl_rl_config(cfg)["algorithm"]["symmetry_cfg"]
    assert sym["use_data_augmentation"] and sym["use_mirror_loss"] and sym["mirror_loss_coeff"] == 0.5
    assert isinstance(sym["data_augmentation_func"], SymmetryAugmentation)
    with pytest.raises(ConfigError, match="mirror_loss_coeff must be >= 0"):
        load_config(TrainConfig, FLAT, ["ppo.mirror_loss_coeff=-1"])


def test_one_training_iteration_with_mirrored_samples(tmp_path):
    from legged_lbc.learning.training import train

    seen = {}
    cfg = load_config(TrainConfig, FLAT, ["env.num_envs=4", "num_steps_per_env=4", "max_iterations=1",
                                          "ppo.symmetry=lr", "ppo.mirror_loss_coeff=0.1", "env.num_threads=1"])
    runner = train(cfg, tmp_path, on_iteration=lambda it, stats: seen.update(stats))
    assert runner.alg.symmetry is not None and runner.alg.symmetry.use_data_augmentation
    assert "symmetry" in seen["losses"] and np.isfinite(seen["losses"]["symmetry"])
    off = load_config(TrainConfig, FLAT, ["env.num_envs=4", "num_steps_per_env=4", "max_iterations=1",
                                          "env.num_threads=1"])
    assert train(off, tmp_path / "off").alg.symmetry is None
