"""The deploy runner: an exported policy (`scripts/export_onnx.py`) driving B robots from raw sensor readings,
numpy + onnxruntime only (no torch, rsl_rl, MuJoCo or Pinocchio).

Everything it needs comes from the ONNX file's metadata (`deploy/contract.py`); the numerics are the training
env's own code, not copies: `ObservationBuilder` (the policy group and the joint histories), `ObservationHistory`
(the student's window and its padding rule), `ActionStage` (action clip, FTG, stride prior, IK with
`LegKinematics`). One `step` per policy period (metadata `policy_dt`):

    readings → checks (shape, finite) → joint histories → o_t → window → network (onnxruntime, one thread)
    → clip → FTG + IK → joint position targets (B, 12), canonical joint order, for the drives' PD loop

Example (one robot; a student exported with scripts/export_onnx.py):
    runner = PolicyRunner("student.onnx", expected_history=100)
    runner.reset()
    while True:
        q_target = runner.step(joint_pos, joint_vel, imu_quat_wxyz, imu_gyro, base_lin_vel, command)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort

from legged_lbc.deploy.contract import (METADATA_KEY, OUTPUTS, STUDENT, STUDENT_INPUTS, TEACHER, TEACHER_INPUTS,
                                        ContractError, PolicyMetadata, parse_metadata)
from legged_lbc.mdp.actions import ActionStage
from legged_lbc.mdp.env_random import STREAM_ENV, EnvRandom
from legged_lbc.mdp.history import PADDING_RULE, ObservationHistory
from legged_lbc.mdp.observation_terms import ObservationLayout, privileged_terms
from legged_lbc.mdp.observations import ObservationBuilder
from legged_lbc.sim.math3d import quat_to_matrix, rotate_inverse
from legged_lbc.sim.state import RobotState

GRAVITY_W = np.array([0.0, 0.0, -1.0])
"""Unit gravity in the world frame (the observation shows it in the base frame)."""


class SensorError(ValueError):
    """A sensor reading has the wrong shape, or is NaN / infinite: no joint targets are computed from it."""


def session_options(threads: int = 1) -> ort.SessionOptions:
    """onnxruntime on `threads` intra-op threads, no inter-op parallelism, no busy-waiting workers."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
    return opts


def load_session(path: str | Path, threads: int = 1) -> tuple[ort.InferenceSession, PolicyMetadata]:
    """The onnxruntime session of an exported policy and its checked metadata."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy file '{path}' does not exist")
    try:
        session = ort.InferenceSession(str(path), session_options(threads), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types for unreadable models
        raise ContractError(f"'{path}' is not a readable ONNX model ({type(exc).__name__}: {exc})") from None
    meta = parse_metadata(session.get_modelmeta().custom_metadata_map.get(METADATA_KEY), f"'{path}'")
    _check_graph(session, meta)
    return session, meta


def _check_graph(session: ort.InferenceSession, meta: PolicyMetadata) -> None:
    """The graph's inputs and outputs are the ones the metadata declares."""
    want_inputs = STUDENT_INPUTS if meta.kind == STUDENT else TEACHER_INPUTS if meta.kind == TEACHER else None
    if want_inputs is None:
        raise ContractError(f"{meta.source}: model_kind '{meta.kind}' is neither '{STUDENT}' nor '{TEACHER}'")
    have = [i.name for i in session.get_inputs()]
    if have != list(want_inputs) or meta.input_names != list(want_inputs):
        raise ContractError(f"{meta.source}: a {meta.kind} graph must take inputs {list(want_inputs)}; the graph "
                            f"has {have}, the metadata lists {meta.input_names}")
    outs = [o.name for o in session.get_outputs()]
    if outs[:2] != list(OUTPUTS):
        raise ContractError(f"{meta.source}: the graph's outputs are {outs}, expected {list(OUTPUTS)}")
    for node, spec in zip(session.get_inputs(), meta["inputs"]):
        fixed = [d for d in node.shape[1:]]
        declared = list(spec["shape"][1:])
        if fixed != declared:
            raise ContractError(f"{meta.source}: input '{node.name}' has shape {node.shape} in the graph but "
                                f"{spec['shape']} in the metadata")
        if declared[-1] != meta.group_size(spec["group"]):
            raise ContractError(f"{meta.source}: input '{node.name}' has {declared[-1]} features but its "
                                f"observation group '{spec['group']}' sums to {meta.group_size(spec['group'])}")
    if meta.kind == STUDENT and meta["inputs"][0]["shape"][1] != meta.window:
        raise ContractError(f"{meta.source}: the history input holds {meta['inputs'][0]['shape'][1]} frames but "
                            f"the metadata's history is {meta.history} (window {meta.window})")


class PolicyRunner:
    """An exported policy for `num_robots` robots: sensor readings → joint position targets, every policy_dt.

    State per robot: the joint histories of the observation, the student's window, the last action, the FTG
    phases. `reset` starts episodes (e.g. after a fall, or at power-up: the constructor resets all robots).
    """

    def __init__(self, path: str | Path, num_robots: int = 1, expected_layout=None,
                 expected_history: int | None = None, seed: int = 0, threads: int = 1) -> None:
        """`expected_layout` (an ObservationLayout, {group: terms} or a list of terms) and `expected_history`:
        refuse a file whose observation contract differs (ContractError naming the difference). `seed`: the
        FTG's random initial phases (if the metadata's rule is 'random')."""
        if num_robots < 1:
            raise ValueError(f"num_robots must be >= 1, got {num_robots}")
        self.path = Path(path)
        self.session, self.meta = load_session(path, threads)
        meta = self.meta
        if expected_layout is not None:
            meta.check_layout(expected_layout)
        if expected_history is not None:
            meta.check_history(expected_history)
        if meta["padding_rule"] != PADDING_RULE:
            raise ContractError(f"{meta.source}: padding rule '{meta['padding_rule']}' is not this runner's "
                                f"'{PADDING_RULE}'")
        self.num_robots = b = int(num_robots)
        self.kind = meta.kind
        self.joint_names: list[str] = list(meta["joint_names"])
        self.num_joints = j = len(self.joint_names)
        self.policy_dt = float(meta["policy_dt"])
        self.default_joint_pos = np.asarray(meta["default_joint_pos"], dtype=np.float64)
        self.frame_group = meta.frame_group
        self.frame_dim = meta.group_size(self.frame_group)
        self.privileged_dim = meta.group_size("privileged") if self.kind == TEACHER else 0
        num_feet = 4
        # The env's own stages. ObservationBuilder assembles every group; the runner keeps o_t and hands it
        # zeros for the simulator-only (privileged) terms, which a robot cannot measure.
        layout = ObservationLayout({"policy": meta.terms(self.frame_group), "privileged": privileged_terms(num_feet)})
        self.obs_builder = ObservationBuilder(b, self.default_joint_pos, layout)
        self.actions = ActionStage(meta.action_config(), meta.leg_kinematics(), self.default_joint_pos,
                                   np.asarray(meta["joint_range"], dtype=np.float64), b, self.policy_dt)
        self.num_actions = self.actions.num_actions
        if self.num_actions != int(meta["num_actions"]):
            raise ContractError(f"{meta.source}: action type '{meta['actions']['type']}' has {self.num_actions} "
                                f"actions, the metadata says {meta['num_actions']}")
        self.history = ObservationHistory(b, meta.window, self.frame_dim)
        self.rng = EnvRandom(seed, STREAM_ENV, b, offset=0)
        self._unmeasured = {
            "foot_scan": np.zeros((b, sum(t.size for t in layout.groups["privileged"] if t.name == "foot_scan"))),
            "foot_normals": np.zeros((b, 3 * num_feet)), "friction": np.zeros((b, num_feet)),
            "external_force": np.zeros((b, 3)), "foot_force_w": np.zeros((b, num_feet, 3)),
            "contact": np.zeros((b, num_feet), dtype=bool), "vec3": np.zeros((b, 3)), "torque": np.zeros((b, j)),
        }
        self.observation = np.zeros((b, self.frame_dim), np.float32)
        """(B, D) o_t of the last step (float32, what the network saw as its newest frame)."""
        self.last_actions = np.zeros((b, self.num_actions))
        """(B, A) clipped actions of the last step (float64; shown in the next observation)."""
        self.raw_actions = np.zeros((b, self.num_actions), np.float32)
        """(B, A) the network's actions of the last step, before the clip."""
        self.latent = np.zeros((b, int(meta["latent_dim"])), np.float32)
        self.joint_targets = np.broadcast_to(self.default_joint_pos, (b, j)).copy()
        """(B, 12) the joint position targets of the last step."""
        self._fresh = np.ones(b, dtype=bool)
        self._check_observation_terms()
        self.reset()

    # ------------------------------------------------------------------ episodes
    def _ids(self, robots) -> np.ndarray:
        if robots is None:
            return np.arange(self.num_robots)
        r = np.asarray(robots)
        if r.dtype == bool:
            if r.shape != (self.num_robots,):
                raise ValueError(f"reset mask must have shape ({self.num_robots},), got {r.shape}")
            return np.flatnonzero(r)
        r = r.astype(np.int64).reshape(-1)
        if r.size and (r.min() < 0 or r.max() >= self.num_robots):
            raise ValueError(f"robot ids {r.tolist()} out of range for {self.num_robots} robots")
        return r

    def reset(self, robots: np.ndarray | None = None, phases: np.ndarray | None = None) -> None:
        """Start new episodes for `robots` (None: all; a (B,) bool mask or ids): empty joint histories, zero last
        action, the window re-padded from the next frame, FTG phases by the metadata's `initial_phase` rule or
        the given `phases` (n, 4) / (4,) [rad], legs LF, RF, LH, RH."""
        ids = self._ids(robots)
        if ids.size == 0:
            return
        self.actions.reset(ids, self.rng)
        if phases is not None:
            p = np.broadcast_to(np.asarray(phases, dtype=np.float64), (ids.size, 4))
            if not np.isfinite(p).all():
                raise ValueError("reset phases must be finite")
            self.actions.ftg.phase[ids] = np.mod(p, 2.0 * np.pi)
        self.obs_builder.reset(ids)
        self.last_actions[ids] = 0.0
        self.joint_targets[ids] = self.default_joint_pos
        self._fresh[ids] = True

    @property
    def phases(self) -> np.ndarray:
        """(B, 4) FTG phases [rad]."""
        return self.actions.ftg.phase

    # ------------------------------------------------------------------ one policy step
    def _reading(self, name: str, value, width: int, labels: list[str] | None = None) -> np.ndarray:
        a = np.asarray(value, dtype=np.float64)
        if a.ndim == 1 and self.num_robots == 1:
            a = a[None]
        if a.shape != (self.num_robots, width):
            raise SensorError(f"{name}: expected shape ({self.num_robots}, {width}), got {np.shape(value)}")
        bad = ~np.isfinite(a)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            what = labels[c] if labels else f"component {c}"
            raise SensorError(f"{name}: non-finite reading {a[r, c]} at robot {r}, {what} ({int(bad.sum())} bad "
                              f"values); no joint targets computed")
        return a

    def step(self, joint_pos: np.ndarray, joint_vel: np.ndarray, base_quat: np.ndarray, base_ang_vel: np.ndarray,
             base_lin_vel: np.ndarray, command: np.ndarray, privileged: np.ndarray | None = None) -> np.ndarray:
        """One policy step from raw readings, all (B, ...) float arrays ((...,) accepted for one robot):
        joint_pos, joint_vel (B, 12) [rad, rad/s] canonical order (`joint_names`); base_quat (B, 4) IMU
        orientation, wxyz, base → world; base_ang_vel (B, 3) [rad/s] and base_lin_vel (B, 3) [m/s] in the base
        frame; command (B, 3) vx, vy [m/s], wz [rad/s] in the heading frame; privileged (B, D_x): a teacher's
        simulator-only group, raw (teacher files only). Returns (B, 12) joint position targets [rad]."""
        q = self._reading("joint_pos", joint_pos, self.num_joints, self.joint_names)
        qd = self._reading("joint_vel", joint_vel, self.num_joints, self.joint_names)
        quat = self._reading("base_quat", base_quat, 4, ["w", "x", "y", "z"])
        ang = self._reading("base_ang_vel", base_ang_vel, 3, ["x", "y", "z"])
        lin = self._reading("base_lin_vel", base_lin_vel, 3, ["x", "y", "z"])
        cmd = self._reading("command", command, 3, ["vx", "vy", "wz"])
        if self.kind == TEACHER:
            if privileged is None:
                raise SensorError(f"privileged: a teacher policy needs its privileged group ({self.privileged_dim})")
            priv = self._reading("privileged", privileged, self.privileged_dim).astype(np.float32)
        elif privileged is not None:
            raise SensorError("privileged: a student policy takes no privileged input")
        norm = np.sqrt((quat * quat).sum(axis=1, keepdims=True))
        if (norm < 1e-6).any():
            raise SensorError(f"base_quat: zero quaternion at robot {int(np.flatnonzero(norm < 1e-6)[0])}")
        quat = quat / norm
        rot = quat_to_matrix(quat)

        # Joint histories: shifted by the last step's targets and this step's joint state (as the env does after
        # its physics step); robots starting an episode keep empty histories.
        self.obs_builder.update_history(q, qd, self.joint_targets)
        fresh = np.flatnonzero(self._fresh)
        if fresh.size:
            self.obs_builder.reset(fresh)
        self.observation = self._observe(q, qd, quat, rot, ang, lin, cmd)
        self.history.push(self.observation, fresh=self._fresh)
        if self.kind == STUDENT:
            inputs = {"history": self.history.window()}
        else:
            inputs = {"policy": self.observation, "privileged": priv}
        raw, latent = self.session.run(list(OUTPUTS), inputs)
        if not np.isfinite(raw).all():
            bad = np.flatnonzero(~np.isfinite(raw).all(axis=1))
            raise RuntimeError(f"the network returned non-finite actions for robots {bad.tolist()}; no joint "
                               f"targets computed")
        self.raw_actions, self.latent = raw, latent
        actions = self.actions.clip(raw.astype(np.float64))
        targets = self.actions.joint_targets(actions, quat, cmd)
        if not np.isfinite(targets).all():
            bad = np.flatnonzero(~np.isfinite(targets).all(axis=1))
            raise RuntimeError(f"FTG + IK gave non-finite joint targets for robots {bad.tolist()}")
        self.last_actions = actions
        self.joint_targets = targets
        self._fresh[:] = False
        return targets.copy()

    def _observe(self, q, qd, quat, rot, ang, lin, cmd) -> np.ndarray:
        """(B, D) float32 o_t from the readings and the runner's state, by the env's ObservationBuilder."""
        u = self._unmeasured
        state = RobotState(   # what the robot measures; the rest (unread by the policy group) stays zero
            base_pos=u["vec3"], base_quat=quat, base_rot=rot, lin_vel_w=u["vec3"], lin_vel_b=lin, ang_vel_b=ang,
            gravity_b=rotate_inverse(rot, np.broadcast_to(GRAVITY_W, lin.shape)), q=q, qd=qd, torque=u["torque"],
            foot_force_w=u["foot_force_w"], foot_contact=u["contact"], thigh_contact=u["contact"],
            shank_contact=u["contact"], base_contact=u["contact"][:, 0])
        ftg = self.actions.ftg
        obs = self.obs_builder.compute(state, cmd, ftg.phase_features(), ftg.frequencies(), self.last_actions,
                                       u["foot_scan"], u["foot_normals"], u["friction"], u["external_force"])
        return obs["policy"]

    def _check_observation_terms(self) -> None:
        """The file's o_t terms are ones ObservationBuilder builds (a dry run on a standing robot, no state kept)."""
        b = self.num_robots
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (b, 1))
        q, zero3 = np.tile(self.default_joint_pos, (b, 1)), np.zeros((b, 3))
        try:
            o = self._observe(q, np.zeros_like(q), quat, quat_to_matrix(quat), zero3, zero3, zero3)
        except KeyError as exc:
            raise ContractError(f"{self.meta.source}: observation term {exc} of group '{self.frame_group}' is not one "
                                f"this runner can build from sensor readings") from None
        if o.shape != (b, self.frame_dim):
            raise ContractError(f"{self.meta.source}: group '{self.frame_group}' assembles to {o.shape[1]} values, "
                                f"the metadata says {self.frame_dim}")

    def window(self) -> np.ndarray:
        """(B, W, D) the student's current window (oldest first; W = 1 for a teacher)."""
        return self.history.window()

    def act(self, **inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The network alone on given inputs (student: history=(B, W, D); teacher: policy=, privileged=)."""
        return tuple(self.session.run(list(OUTPUTS), {k: np.asarray(v, np.float32) for k, v in inputs.items()}))
