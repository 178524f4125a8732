"""The deployment contract, written once as data: what an exported policy's ONNX file carries besides its
graph, read by the exporter (`deploy/export.py`, which writes it) and the runner (`deploy/runner.py`, which runs
the robot from it alone).

The file's `metadata_props` hold one key, `METADATA_KEY`, whose value is a JSON object with exactly the keys of
`METADATA_SCHEMA` (key → meaning). Floats are written with Python's shortest round-trip repr, so every number
reads back bit-identical. Arrays are nested lists; every joint array is in the canonical joint order
(`joint_names`); every leg array in the leg order LF, RF, LH, RH. A reader refuses a file whose
`format_version` it does not know, or whose key set differs from the schema of that version.

Numpy only: the runner imports this module on the robot (no torch, MuJoCo, Pinocchio or rsl_rl).
"""

from __future__ import annotations

import json
import types
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from legged_lbc.mdp.ftg import FTGConfig
from legged_lbc.mdp.observation_terms import ObservationLayout, ObsTerm
from legged_lbc.sim.kinematics import LegKinematics

METADATA_KEY = "legged_lbc"
"""The one `metadata_props` key of an exported policy."""
FORMAT_VERSION = 2
"""Version of `METADATA_SCHEMA`; bump it when a key is added, removed or changes meaning."""
STUDENT, TEACHER = "student", "teacher"

STUDENT_INPUTS = ("history",)
TEACHER_INPUTS = ("policy", "privileged")
OUTPUTS = ("actions", "latent")
"""ONNX tensor names. Student: `history` (B, W, D) raw frames, oldest first → `actions` (B, A), `latent` (B, L).
Teacher: `policy` (B, D_o) and `privileged` (B, D_x) raw group vectors → the same outputs. B is dynamic."""

METADATA_SCHEMA: dict[str, str] = {
    "format_version": "int: version of this schema (FORMAT_VERSION)",
    "model_kind": "'student' (history window → actions, latent) or 'teacher' (policy, privileged → actions, latent)",
    "inputs": "[{name, group, shape}]: the graph's inputs in order; `group` is the observation group (a key of "
              "`observation`), shape uses 'batch' for the dynamic batch axis",
    "outputs": "[{name, shape}]: `actions` (batch, num_actions) unclipped policy output, `latent` (batch, latent_dim)",
    "robot": "robot name (robots/<name>.yaml)",
    "joint_names": "the 12 joints in canonical order (legs LF, RF, LH, RH × HAA, HFE, KFE): the order of every "
                   "joint array here, of the joint sensor inputs and of the joint targets",
    "default_joint_pos": "(12,) default standing pose [rad]; observations show joint positions relative to it",
    "joint_range": "(12, 2) lower, upper joint limits [rad]; joint targets are clipped to them",
    "kp": "(12,) position-loop stiffness of the drives [N·m/rad] (the robot's ideal-PD gains)",
    "kd": "(12,) position-loop damping of the drives [N·m·s/rad]",
    "effort_limit": "(12,) torque limits [N·m]",
    "actuator": "{type, path, native}: the actuator model the policy was trained through (pd: ideal PD at kp, kd; "
                "net: the learned actuator net at `path`; sea: the analytic series-elastic drive)",
    "policy_dt": "policy period [s] (one network call and one set of joint targets per period)",
    "decimation": "physics substeps per policy step",
    "sim_timestep": "physics timestep [s] (policy_dt = decimation × sim_timestep)",
    "observation": "{group: [{name, size, scale, noise, clip}]}: the network's input groups, each an ordered list "
                   "of terms; value = clip(raw × scale), noise = the default uniform ± amplitude before scale "
                   "(legged_lbc/mdp/observation_terms.py)",
    "observation_noise": "{enabled, scales}: the observation noise the policy was trained with (the policy group "
                         "only; the runner adds none)",
    "history": "past frames in the student's window (its input holds history + 1 frames, oldest first, the last "
               "the current one); 0 for a teacher",
    "padding_rule": "how a window starts an episode ('repeat_first_frame': all frames are the episode's first, "
                    "legged_lbc/mdp/history.py)",
    "num_actions": "action size",
    "latent_dim": "latent size",
    "actions": "the action space (ActionConfig): {type ('ftg' | 'ftg_joint_residual' | 'joint_target'), ftg "
               "{base_frequency, swing_height, stand_delay_s, frequency_scale, residual_scale_xy, residual_scale_z, "
               "initial_phase ('trot' | 'random': the FTG phases at an episode start), stride_from_command, "
               "max_stride}, joint_scale, clip (actions are clipped to ±clip before FTG + IK and in the "
               "observation)}",
    "leg_kinematics": "the fields of legged_lbc.sim.kinematics.LegKinematics (hip_pos (4, 3), leg_rot (4, 3, 3), "
                      "c_x, c_z, w, l1, l2, a1, a2, kfe_sign, vz_sign, knee_sign (4,), default_joint_pos (12,)): "
                      "the leg geometry the analytic IK needs, in the base frame",
    "commands": "{lin_vel_x, lin_vel_y, ang_vel_z}: the [low, high] ranges the policy was trained on "
                "[m/s, m/s, rad/s], base heading frame",
    "latency": "{action_steps, observation_steps, physics_timestep_s, action_ms, observation_ms}: the delays the "
               "policy was trained with ([low, high] physics steps drawn per episode, and the same in ms; "
               "legged_lbc/mdp/latency.py): joint targets reaching the drives late, measurements that are old",
    "checkpoint": "file name of the exported checkpoint",
    "checkpoint_sha256": "sha256 of the exported checkpoint file",
    "training_commit": "git commit the checkpoint was trained on",
    "training_commit_source": "where training_commit was read: the checkpoint's PROVENANCE.md section, else "
                              "'git HEAD at export'",
    "exported_with": "{export_commit, torch, onnx, opset}: the exporting software",
}
"""Every key of the metadata JSON and what it means (version FORMAT_VERSION)."""

KNOWN_VERSIONS = {1: frozenset(METADATA_SCHEMA) - {"latency"}, 2: frozenset(METADATA_SCHEMA)}
"""The key set of each format version this code reads (version 1: before `latency`, trained without delay)."""


class ContractError(ValueError):
    """An ONNX file's metadata is missing, of an unknown version, incomplete or not what the reader expects."""


def jsonable(value: Any) -> Any:
    """numpy arrays / scalars and tuples → plain lists and Python numbers (float64 kept exactly)."""
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return value


def make_metadata(**values: Any) -> dict:
    """The metadata dict of a new export: exactly the keys of `METADATA_SCHEMA` (`format_version` is added)."""
    values = {"format_version": FORMAT_VERSION, **values}
    missing = sorted(set(METADATA_SCHEMA) - set(values))
    unknown = sorted(set(values) - set(METADATA_SCHEMA))
    if missing or unknown:
        raise ContractError(f"export metadata does not follow the schema (version {FORMAT_VERSION}): missing "
                            f"{missing}, unknown {unknown}")
    return {k: jsonable(values[k]) for k in METADATA_SCHEMA}


def dumps(meta: dict) -> str:
    """The JSON text stored under METADATA_KEY (floats at full precision; NaN/inf are refused)."""
    return json.dumps(meta, allow_nan=False, sort_keys=False)


def parse_metadata(text: str | None, source: str = "the ONNX file") -> "PolicyMetadata":
    """Parse and check the JSON stored under METADATA_KEY; a clear ContractError when it is not ours."""
    if text is None:
        raise ContractError(f"{source} has no '{METADATA_KEY}' metadata: it was not exported by "
                            f"legged_lbc (scripts/export_onnx.py), so its observation and action contract is unknown")
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ContractError(f"{source}: the '{METADATA_KEY}' metadata is not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ContractError(f"{source}: the '{METADATA_KEY}' metadata must be a JSON object")
    version = meta.get("format_version")
    if version not in KNOWN_VERSIONS:
        raise ContractError(f"{source}: metadata format_version {version!r} is not supported by this runner "
                            f"(supported: {sorted(KNOWN_VERSIONS)}); re-export the policy with this legged_lbc")
    keys = KNOWN_VERSIONS[version]
    missing, unknown = sorted(keys - set(meta)), sorted(set(meta) - keys)
    if missing or unknown:
        raise ContractError(f"{source}: metadata (format_version {version}) is missing keys {missing} or has "
                            f"unknown keys {unknown}")
    return PolicyMetadata(meta, source)


def _term_str(t: ObsTerm) -> str:
    return f"{t.name}(size={t.size}, scale={t.scale}, noise={t.noise}, clip={t.clip})"


@dataclass(frozen=True)
class PolicyMetadata:
    """Typed access to a parsed metadata dict (`data`, the JSON object)."""

    data: dict
    source: str = "the ONNX file"

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    @property
    def kind(self) -> str:
        return self.data["model_kind"]

    @property
    def latency(self) -> dict:
        """The delays the policy was trained for (a version-1 file: none)."""
        return self.data.get("latency") or {"action_steps": [0, 0], "observation_steps": [0, 0],
                                              "physics_timestep_s": float(self.data["sim_timestep"]),
                                              "action_ms": [0.0, 0.0], "observation_ms": [0.0, 0.0]}

    @property
    def input_names(self) -> list[str]:
        return [i["name"] for i in self.data["inputs"]]

    @property
    def history(self) -> int:
        return int(self.data["history"])

    @property
    def window(self) -> int:
        """Frames in the student's input window (history + 1); 1 for a teacher."""
        return self.history + 1

    @property
    def num_joints(self) -> int:
        return len(self.data["joint_names"])

    def terms(self, group: str) -> tuple[ObsTerm, ...]:
        """The ordered terms of an input group."""
        return tuple(ObsTerm(**t) for t in self.data["observation"][group])

    def group_size(self, group: str) -> int:
        return sum(t.size for t in self.terms(group))

    @property
    def frame_group(self) -> str:
        """The group of the measured frame o_t: the student's `history` input's group, the teacher's `policy`."""
        return self.data["inputs"][0]["group"]

    def layout(self) -> ObservationLayout:
        """The input groups as an ObservationLayout."""
        return ObservationLayout({g: self.terms(g) for g in self.data["observation"]})

    def leg_kinematics(self) -> LegKinematics:
        """The IK's geometry, exactly as exported."""
        kin = self.data["leg_kinematics"]
        names = [f.name for f in fields(LegKinematics)]
        if sorted(kin) != sorted(names):
            raise ContractError(f"{self.source}: leg_kinematics has fields {sorted(kin)}, this legged_lbc's "
                                f"LegKinematics has {sorted(names)}")
        return LegKinematics(**{k: np.asarray(kin[k], dtype=np.float64) for k in names})

    def action_config(self) -> types.SimpleNamespace:
        """The ActionConfig as a light namespace (its FTG part an FTGConfig): what ActionStage reads."""
        a = dict(self.data["actions"])
        a["ftg"] = FTGConfig(**a["ftg"])
        return types.SimpleNamespace(**a)

    def check_layout(self, expected, group: str | None = None) -> None:
        """Raise ContractError naming the first difference between the input groups and `expected`: an
        ObservationLayout or a {group: terms} dict (the `as_dict` form): every input group it has (a layout
        without a 'student' group is compared through its 'policy' group, the same terms); or a sequence of
        ObsTerm / term dicts for `group` (default: the frame group, o_t)."""
        if isinstance(expected, ObservationLayout):
            expected = dict(expected.groups)
        if isinstance(expected, dict):
            if "student" not in expected and "policy" in expected:
                expected = {**expected, "student": expected["policy"]}
            groups = [group] if group else [i["group"] for i in self.data["inputs"]]
            missing = [g for g in groups if g not in expected]
            if missing:
                raise ContractError(f"{self.source}: the expected layout has no group {missing} "
                                    f"(it has {sorted(expected)})")
            for g in groups:
                self._check_terms(g, expected[g])
        else:
            self._check_terms(group or self.frame_group, expected)

    def _check_terms(self, group: str, expected) -> None:
        want = tuple(t if isinstance(t, ObsTerm) else ObsTerm(**t) for t in expected)
        have = self.terms(group)
        for i in range(max(len(have), len(want))):
            h = have[i] if i < len(have) else None
            w = want[i] if i < len(want) else None
            if h != w:
                raise ContractError(
                    f"{self.source}: observation layout of group '{group}' differs from the expected one at term {i}: "
                    f"file has {_term_str(h) if h else 'nothing'}, expected {_term_str(w) if w else 'nothing'} "
                    f"(file: {[t.name for t in have]}, expected: {[t.name for t in want]})")

    def check_history(self, expected: int) -> None:
        if self.history != int(expected):
            raise ContractError(f"{self.source}: history length {self.history} (window {self.window} frames) differs "
                                f"from the expected {int(expected)} (window {int(expected) + 1})")

