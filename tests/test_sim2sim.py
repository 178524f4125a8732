"""Sim-to-sim (legged_lbc/eval/sim2sim*.py, scripts/sim2sim.py, play.py with .onnx): an exported policy through
the deploy runner in another MuJoCo model (MuJoCo Menagerie's ANYmal C, read from ../shared/reference/): joints
mapped by name, the base frame fitted from the hips (also for a model whose base is yawed by 180°), a model
lacking joints refused naming them, a student's flat run and a teacher's terrain run reporting evaluate.py's
metrics, and in our own model the env reproduced to float32 rounding (student on flat, teacher with its privileged
group on hills). Also the domain-randomization options for the sim-to-sim gap (foot contact softness, torsional
and rolling friction, joint damping and frictionloss): each writes every env's own model, and off changes nothing."""

from __future__ import annotations

import hashlib
import json
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError, load_config
from legged_lbc.deploy.export import export_onnx
from legged_lbc.deploy.runner import load_session
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.eval.evaluation import eval_env_config, evaluate
from legged_lbc.eval.sim2sim import MENAGERIE_ANYMAL_C, OURS, Sim2SimEnv, run_sim2sim
from legged_lbc.eval.sim2sim_model import load_foreign_robot
from legged_lbc.eval.sim2sim_spec import LEGS, Sim2SimError
from legged_lbc.learning.policy import checkpoint_train_config, load_policy
from legged_lbc.mdp import randomization as randomization_module
from legged_lbc.terrain.mujoco_hfield import hfield_layout

TEACHER = REPO_ROOT / "export/anymal_c/teacher_rough.pt"
TEACHER_ONNX = REPO_ROOT / "export/anymal_c/teacher_rough.onnx"
from conftest import make_student_checkpoint  # noqa: E402

HILLS = "hills:amplitude=0.4"
needs_menagerie = pytest.mark.skipif(not MENAGERIE_ANYMAL_C.is_file(),
                                     reason=f"Menagerie's ANYmal C not at {MENAGERIE_ANYMAL_C}")


@pytest.fixture(scope="module")
def student(tmp_path_factory):
    """A student checkpoint (tiny env, TCN over 8 past frames, random encoder; the teacher's head) and its ONNX."""
    folder = tmp_path_factory.mktemp("student")
    make_student_checkpoint(folder, 8)
    export_onnx(folder / "s.pt", folder / "s.onnx", rollout_steps=5, rollout_envs=2)
    return folder / "s.pt", folder / "s.onnx"


@pytest.fixture(scope="module")
def meta():
    return load_session(TEACHER_ONNX)[1]


def _feet_in_base_frame(model: mujoco.MjModel, qpos: np.ndarray, base: int, geoms, rot=np.eye(3)) -> np.ndarray:
    d = mujoco.MjData(model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(model, d)
    return (d.geom_xpos[geoms] - d.xpos[base]) @ d.xmat[base].reshape(3, 3) @ rot.T


def _our_feet(anymal) -> np.ndarray:
    q = anymal.model.qpos0.copy()
    q[anymal.qpos_idx] = anymal.default_joint_pos
    return _feet_in_base_frame(anymal.model, q, anymal.model.body("base").id,
                               [anymal.model.geom(f"foot_{leg}").id for leg in LEGS])


def _script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO_ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


def _edited_menagerie(tmp_path, edit) -> str:
    tree = ET.parse(MENAGERIE_ANYMAL_C)
    edit(tree.getroot())
    path = tmp_path / "edited.xml"
    tree.write(path)
    return str(path)


def _yaw_base_by_180(root) -> None:
    """Rotate everything inside the base body by 180° about its z axis: the same robot, its base frame yawed."""
    base = next(b for b in root.iter("body") if b.get("name") == "base")
    qz = np.array([0.0, 0.0, 0.0, 1.0])
    for child in base:
        if child.tag not in ("inertial", "geom", "body", "site"):
            continue
        x, y, z = (float(v) for v in child.get("pos", "0 0 0").split())
        child.set("pos", f"{-x} {-y} {z}")
        quat, out = np.array([float(v) for v in child.get("quat", "1 0 0 0").split()]), np.zeros(4)
        mujoco.mju_mulQuat(out, qz, quat / np.linalg.norm(quat))
        child.set("quat", " ".join(repr(float(v)) for v in out))


# ---------------------------------------------------------------------------------------------- the other model
@needs_menagerie
def test_menagerie_joints_base_frame_and_actuators(meta, anymal):
    """Joints by name, R = identity (Menagerie's 180° yaw is only its initial orientation), the standing pose's feet
    where ours are, its own physics kept, its position servos replaced by our torque motors, a floor added."""
    fr = load_foreign_robot(MENAGERIE_ANYMAL_C, meta)
    raw = mujoco.MjModel.from_xml_path(str(MENAGERIE_ANYMAL_C))
    names = list(meta["joint_names"])
    assert np.array_equal(fr.qpos_idx, [raw.jnt_qposadr[raw.joint(n).id] for n in names])
    assert np.allclose(fr.rot, np.eye(3), atol=1e-6) and np.abs(fr.offset).max() < 1e-4 and fr.hip_residual_m < 1e-3
    assert raw.qpos0[3:7].tolist() == [0.0, 0.0, 0.0, 1.0]        # the file's initial pose is yawed by 180°
    qpos = fr.standing_qpos(np.zeros(1), fr.default_joint_pos[None], 0.0, np.zeros(1), np.zeros((1, 2)))[0]
    assert np.allclose(qpos[3:7], [1, 0, 0, 0])                   # a spawn facing +x does not inherit it
    feet = _feet_in_base_frame(fr.model, qpos, fr.base_id, fr.foot_geoms, fr.rot)
    assert np.abs(feet - _our_feet(anymal)).max() < 0.01          # Menagerie's feet are where ours are (to ~1e-6)
    m = fr.model
    assert m.opt.timestep == 0.002 and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.impratio == 100
    assert (m.geom_condim[fr.foot_geoms] == 6).all()
    assert np.allclose(m.geom_solimp[fr.foot_geoms, :3], [0.015, 1, 0.031])
    assert np.allclose(m.dof_damping[fr.qvel_idx], 1.0) and np.allclose(m.dof_frictionloss[fr.qvel_idx], 0.1)
    assert m.nu == 12 and [m.actuator(int(i)).name for i in fr.ctrl_idx] == [f"lbc_{n}" for n in names]
    assert np.array_equal(m.actuator_trnid[fr.ctrl_idx, 0], [m.joint(n).id for n in names])
    assert (m.actuator_gainprm[:, 0] == 1).all() and not m.actuator_biasprm.any()      # torque motors
    assert np.allclose(m.actuator_ctrlrange[fr.ctrl_idx], np.stack([-fr.effort_limit, fr.effort_limit], 1))
    assert fr.info["floor_added"] and abs(fr.info["mass_kg"] - 44.97) < 0.01


@needs_menagerie
def test_a_yawed_base_frame_is_found_and_walks_forward(meta, anymal, tmp_path):
    """The same robot with its base frame yawed by 180°: R = Rz(π), the feet still where ours are, and the teacher
    walks forward in our heading as in the original file (nearly the same tracking error)."""
    path = _edited_menagerie(tmp_path, _yaw_base_by_180)
    fr = load_foreign_robot(path, meta)
    assert np.allclose(fr.rot, np.diag([-1.0, -1.0, 1.0]), atol=1e-6)
    qpos = fr.standing_qpos(np.zeros(1), fr.default_joint_pos[None], 0.0, np.zeros(1), np.zeros((1, 2)))[0]
    feet = _feet_in_base_frame(fr.model, qpos, fr.base_id, fr.foot_geoms, fr.rot)
    assert np.abs(feet - _our_feet(anymal)).max() < 0.01
    kw = dict(episodes=2, seconds=2.0, seed=3, command=(0.6, 0.0, 0.0))
    yawed, plain = run_sim2sim(TEACHER_ONNX, path, **kw), run_sim2sim(TEACHER_ONNX, MENAGERIE_ANYMAL_C, **kw)
    assert yawed.fall_rate == 0.0 and yawed.mean_lin_vel_error < 0.3, yawed.as_dict()
    assert abs(yawed.mean_lin_vel_error - plain.mean_lin_vel_error) < 0.05


@needs_menagerie
def test_a_model_lacking_policy_joints_is_refused_naming_them(meta, tmp_path, capsys):
    def edit(root):
        for body in root.iter("body"):
            for joint in list(body.findall("joint")):
                if joint.get("name") == "LF_KFE":
                    joint.set("name", "LF_KNEE")
                elif joint.get("name") == "RH_HAA":
                    body.remove(joint)

    path = _edited_menagerie(tmp_path, edit)
    with pytest.raises(Sim2SimError, match=r"lacks the policy's joints \['LF_KFE', 'RH_HAA'\]"):
        load_foreign_robot(path, meta)
    main = _script("sim2sim")
    with pytest.raises(SystemExit) as exc:
        main(["--policy", str(TEACHER_ONNX), "--mjcf", path, "--episodes", "1", "--seconds", "0.1"])
    assert exc.value.code == 2 and "['LF_KFE', 'RH_HAA']" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- runs
@needs_menagerie
def test_student_onnx_runs_on_flat_in_menagerie(student, tmp_path, capsys):
    """The deploy runner drives 3 Menagerie robots through the student's actuator net (compiled callback, 10
    physics steps of 2 ms per policy step); evaluate.py's metrics come back, also from the CLI as JSON."""
    _, onnx_path = student
    r = run_sim2sim(onnx_path, MENAGERIE_ANYMAL_C, episodes=3, seconds=2.0, seed=1)
    out = r.as_dict()
    for key in ("success_rate", "fall_rate", "mean_lin_vel_error", "mean_yaw_rate_error"):
        assert np.isfinite(out[key]), out
    assert out["episodes"] == 3 and out["nominal"] and len(r.per_episode["success"]) == 3
    model = out["model"]
    assert model["policy_kind"] == "student" and model["substeps"] == 10 and model["actuator"]["type"] == "net"
    main = _script("sim2sim")
    path = tmp_path / "s2s.json"
    assert main(["--policy", str(onnx_path), "--mjcf", str(MENAGERIE_ANYMAL_C), "--mjcf", OURS, "--episodes", "2",
                 "--seconds", "0.5", "--json", str(path)]) == 0
    runs = json.loads(path.read_text())["runs"]
    assert [run["model"]["timestep"] for run in runs] == [0.002, 0.005] and json.loads(capsys.readouterr().out)


@needs_menagerie
def test_teacher_on_stairs_in_menagerie_has_a_tile_per_env(meta):
    """Terrain: one MjModel per env holding its own stairs tile (the robot spawned facing it), the teacher's
    privileged group computed from the model's state, and the terrain metrics."""
    env = Sim2SimEnv(TEACHER_ONNX, MENAGERIE_ANYMAL_C, 2, "stairs:step_height=0.1,step_width=0.3,direction=up", seed=2)
    try:
        models, hid = env.sim.models, env.terrain_stage.hfield_id
        assert models[0] is not models[1] and not env.robot.info["floor_added"]
        for m, tile in zip(models, env.terrain_stage.tiles):
            size, data, _ = hfield_layout(tile)
            assert np.allclose(m.hfield_data, data) and np.allclose(m.hfield_size[hid], size)
        env.sim.models[1].hfield_data[:] = 0.0      # the models are separate: writing one leaves the other
        assert np.allclose(models[0].hfield_data, hfield_layout(env.terrain_stage.tiles[0])[1])
        env.reset_envs(np.array([1]))
        assert env.refresh_observations()["privileged"].shape == (2, 79)
        r = evaluate(env, env.policy(), 1.5)
    finally:
        env.close()
    assert r.terrain.startswith("stairs") and r.fall_rate == 0.0 and r.mean_progress_m > 0.3, r.as_dict()


def _parity(env_cfg, pt, onnx_path, terrain: str, steps: int = 20) -> tuple[float, float]:
    """LeggedEnv (nominal, the checkpoint) vs Sim2SimEnv in our model (the ONNX through the runner) from the same
    initial state: the largest joint-position and privileged-group differences over `steps` steps."""
    n = 2
    cfg = eval_env_config(env_cfg, n, 5.0, 7, terrain=terrain, nominal=True)
    cfg.num_threads = 1
    env, s2s = LeggedEnv(cfg), Sim2SimEnv(onnx_path, OURS, n, terrain, seed=7, num_threads=1)
    try:
        policy = load_policy(pt, env)
        for e in (env, s2s):
            e.commands.fixed = np.array([0.6, 0.0, 0.0])
            e.commands.steer_all(None)   # as evaluate does: no steering left from the constructor's random commands
            e.reset_envs(np.arange(n))
        s2s.sim.set_state(np.arange(n), env.sim.qpos, env.sim.qvel)
        s2s.state = s2s._read_state()
        obs_e, obs_s = env.refresh_observations(), s2s.refresh_observations()
        dq = dpriv = 0.0
        for _ in range(steps):
            obs_e, *_ = env.step(policy(obs_e))
            obs_s, *_ = s2s.step(s2s.policy()(obs_s))
            dq = max(dq, float(np.abs(env.state.q - s2s.state.q).max()))
            if "privileged" in obs_s:
                dpriv = max(dpriv, float(np.abs(obs_e["privileged"].numpy() - obs_s["privileged"]).max()))
    finally:
        env.close()
        s2s.close()
    return dq, dpriv


def test_sim2sim_in_our_model_reproduces_the_env(student):
    """Our own model through the sim-to-sim path = LeggedEnv's nominal rollout, to float32 rounding (ONNX vs
    PyTorch): the frames, the actuator net, the student's window; the teacher's privileged group on hills."""
    pt, onnx_path = student
    dq, _ = _parity(checkpoint_train_config(pt).env, pt, onnx_path, "flat")
    assert dq < 1e-4
    dq, dpriv = _parity(checkpoint_train_config(TEACHER).env, TEACHER, TEACHER_ONNX, HILLS)
    assert dq < 1e-4 and dpriv < 1e-4


@needs_menagerie
def test_play_films_an_onnx_policy_in_menagerie(student, tmp_path, capsys):
    import imageio.v2 as imageio

    main = _script("play")
    _, onnx_path = student
    video = tmp_path / "m.mp4"
    assert main(["--policy", str(onnx_path), "--mjcf", str(MENAGERIE_ANYMAL_C), "--seconds", "0.3", "--fps", "25",
                 "--video", str(video), "--width", "160", "--height", "120", "--command", "0.5,0,0"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"]["mjcf"] == str(MENAGERIE_ANYMAL_C) and out["video_stats"]["frames"] == 8
    assert not out["video_stats"]["robot_meshes"]                   # its own geoms, coloured
    frame = imageio.get_reader(video).get_data(7).astype(int)
    orange = (frame[..., 0] > 150) & (frame[..., 1] > 60) & (frame[..., 1] < 150) & (frame[..., 2] < 80)
    assert orange.sum() > 20
    with pytest.raises(SystemExit):     # --mjcf needs an exported policy
        main(["--policy", str(TEACHER), "--mjcf", str(MENAGERIE_ANYMAL_C), "--video", str(video)])


# ---------------------------------------------------------------------------------------------- randomization
CONTACT_ON = {"randomization.foot_contact.condim": 6, "randomization.foot_contact.timeconst_s": [0.01, 0.02],
              "randomization.foot_contact.solimp_width_m": [0.001, 0.004],
              "randomization.foot_contact.torsional_friction_m": [0.002, 0.01],
              "randomization.foot_contact.rolling_friction_m": [0.0001, 0.001],
              "randomization.joint_damping": [0.0, 0.5], "randomization.joint_frictionloss": [0.0, 0.5]}


def _env(overrides: dict | None = None, yaml: dict | None = None, n: int = 3) -> LeggedEnv:
    ov = [f"num_envs={n}", "num_threads=1", "seed=4"] + [f"{k}={json.dumps(v)}" for k, v in (overrides or {}).items()]
    return LeggedEnv(load_config(EnvConfig, data=yaml, overrides=ov))


@pytest.mark.parametrize("key, array, column, lo_hi", [
    ("randomization.foot_contact.timeconst_s", "geom_solref", 0, (0.01, 0.02)),
    ("randomization.foot_contact.solimp_width_m", "geom_solimp", 2, (0.001, 0.004)),
    ("randomization.foot_contact.torsional_friction_m", "geom_friction", 1, (0.002, 0.01)),
    ("randomization.foot_contact.rolling_friction_m", "geom_friction", 2, (0.0001, 0.001)),
    ("randomization.joint_damping", "dof_damping", None, (0.0, 0.5)),
    ("randomization.joint_frictionloss", "dof_frictionloss", None, (0.0, 0.5)),
], ids=["timeconst", "solimp_width", "torsional", "rolling", "damping", "frictionloss"])
def test_each_contact_and_joint_option_writes_every_env_model(key, array, column, lo_hi, anymal):
    """Each option, on alone, gives every env its own values (per foot / per joint, in range) at each reset and
    leaves the other contact and joint parameters as they were (the feet take priority with max(foot, ground))."""
    ov = {key: list(lo_hi)}
    if "torsional" in key:
        ov["randomization.foot_contact.condim"] = 4
    if "rolling" in key:
        ov["randomization.foot_contact.condim"] = 6
    env = _env(ov)
    try:
        feet = env.randomizer.foot_geoms
        joints = env.randomizer.dof_ids
        assert len(joints) == 12 and env.sim.models[0] is not env.sim.models[1]
        idx = (feet, column) if column is not None else joints

        def values():
            return np.stack([getattr(m, array)[idx] for m in env.sim.models])

        first = values()
        assert (first >= lo_hi[0]).all() and (first <= lo_hi[1]).all()
        assert len({v.tobytes() for v in first}) == 3 and np.ptp(first[0]) > 0      # per env, per foot / joint
        env.reset_envs(np.array([1]))
        second = values()
        assert np.array_equal(second[[0, 2]], first[[0, 2]]) and not np.array_equal(second[1], first[1])
        nominal = anymal.model
        untouched = {"geom_solref": (feet, 0), "geom_solimp": (feet, 2), "geom_friction": (feet, 1),
                     "dof_damping": joints, "dof_frictionloss": joints}
        for name, where in untouched.items():
            if name != array and not (name == "geom_friction" and array == "geom_friction"):
                for m in env.sim.models:
                    assert np.array_equal(getattr(m, name)[where], getattr(nominal, name)[where]), name
        if "foot_contact" in key:
            m = env.sim.models[0]
            assert (m.geom_priority[feet] == 1).all() and np.allclose(m.geom_friction[feet, 0], 1.0)   # max(0.8, 1.0)
    finally:
        env.close()


def test_contact_options_need_their_condim():
    with pytest.raises(ConfigError, match="condim >= 4"):
        load_config(EnvConfig, overrides=["randomization.foot_contact.torsional_friction_m=[0.002,0.01]"])
    with pytest.raises(ConfigError, match="condim 6"):
        load_config(EnvConfig, overrides=["randomization.foot_contact.condim=4",
                                          "randomization.foot_contact.rolling_friction_m=[0.0001,0.001]"])
    with pytest.raises(ConfigError, match="> 0"):
        load_config(EnvConfig, overrides=["randomization.foot_contact.timeconst_s=[0.0,0.02]"])


def _rollout_hash(env: LeggedEnv, steps: int = 20) -> str:
    h = hashlib.sha256()
    gen = torch.Generator().manual_seed(0)
    for _ in range(steps):
        obs, reward, *_ = env.step(0.5 * torch.randn(env.num_envs, env.num_actions, generator=gen))
        for k in sorted(obs.keys()):
            h.update(obs[k].numpy().tobytes())
        h.update(reward.numpy().tobytes())
    env.close()
    return h.hexdigest()


OFF_YAML = {"randomization": {"foot_contact": {"condim": 3, "timeconst_s": None, "solimp_width_m": None,
                                               "torsional_friction_m": None, "rolling_friction_m": None},
                              "joint_damping": None, "joint_frictionloss": None}}


@pytest.mark.parametrize("terrain, base", [("flat", {}), (HILLS, {"randomization": {
    "friction": {"enabled": True}, "added_mass_kg": [-2.0, 5.0], "motor_strength": [0.9, 1.1]}})],
    ids=["flat_defaults", "hills_rough_randomization"])
def test_new_options_off_leave_the_env_bit_identical(terrain, base, monkeypatch, anymal):
    """With the new options off (absent from the config, or written out as off) a 20-step rollout's observations
    and rewards are bit-identical, also with their code paths removed (no extra random draws, no model writes),
    and the contact / joint arrays of every env's model are the compiled robot's."""
    on_off = {"terrain": terrain, **base}
    absent = _env(yaml=on_off)
    feet, joints = absent.randomizer.foot_geoms, absent.randomizer.dof_ids
    for m in absent.sim.models:
        for name in ("geom_solref", "geom_solimp", "geom_condim", "dof_damping", "dof_frictionloss"):
            assert np.array_equal(getattr(m, name)[feet if name.startswith("geom") else joints],
                                  getattr(anymal.model, name)[feet if name.startswith("geom") else joints]), name
        assert np.array_equal(m.geom_friction[feet, 1:], anymal.model.geom_friction[feet, 1:])
    reference = _rollout_hash(absent)
    written_off = {**on_off, "randomization": {**on_off.get("randomization", {}), **OFF_YAML["randomization"]}}
    assert _rollout_hash(_env(yaml=written_off)) == reference
    monkeypatch.setattr(randomization_module.Randomizer, "_draw_contacts_and_joints", lambda self, ids: None)
    monkeypatch.setattr(randomization_module.Randomizer, "_write_contact", lambda self, m, i: None)
    assert _rollout_hash(_env(yaml=on_off)) == reference


def test_all_contact_and_joint_options_on_step_with_condim_6():
    """Everything on at once: the env steps and its foot contacts have 6 dimensions."""
    env = _env(CONTACT_ON, n=2)
    dims = set()
    try:
        feet = set(env.randomizer.foot_geoms.tolist())
        for _ in range(20):
            env.step(torch.zeros(env.num_envs, env.num_actions))
            env.sim.sync([0])
            d = env.sim.datas[0]
            dims |= {int(d.contact.dim[k]) for k in range(d.ncon)
                     if {int(d.contact.geom1[k]), int(d.contact.geom2[k])} & feet}
        assert np.isfinite(env.sim.qpos).all()
    finally:
        env.close()
    assert dims == {6}
