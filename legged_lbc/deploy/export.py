"""Export a trained student or teacher checkpoint to one self-contained ONNX file with its deployment contract
(`deploy/contract.py`) in the file's metadata, and prove the file computes what PyTorch computes.

Graphs (opset 18, TorchScript-based exporter, batch axis dynamic, weights inside the file):
    student  history (B, W, D) raw frames, oldest first → actions (B, A), latent (B, L): `StudentModel.act_window`,
             the normalizer (the teacher's o_t statistics) inside, applied once
    teacher  policy (B, D_o), privileged (B, D_x) raw → actions (B, A), latent (B, L): `TeacherModel.as_onnx`,
             normalizer over [policy, privileged] + encoder + head
The exporter checks the model (`onnx.checker`, full check) and compares onnxruntime with PyTorch on inputs
recorded in a short rollout of the policy in its own training env and on random inputs; a difference above
`TOLERANCE` fails the export and leaves no file behind.

Torch-side module: the deploy runner never imports it.
"""

from __future__ import annotations

import copy
import hashlib
import os
import re
import warnings
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import onnx
import torch
import torch.nn as nn
from tensordict import TensorDict

from legged_lbc import REPO_ROOT
from legged_lbc.config import load_config
from legged_lbc.provenance import git_commit
from legged_lbc.deploy import contract
from legged_lbc.learning.checkpoint import STUDENT, Checkpoint, CheckpointError
from legged_lbc.mdp.history import PADDING_RULE
from legged_lbc.sim.kinematics import LegKinematics

if TYPE_CHECKING:
    import onnxruntime

    from legged_lbc.env import LeggedEnv

OPSET = 18
TOLERANCE = 1e-5
"""Largest |onnxruntime − PyTorch| accepted on any action or latent value."""


class ExportError(RuntimeError):
    """The export failed (bad output path, or the ONNX graph does not compute what PyTorch does)."""


class StudentOnnx(nn.Module):
    """Export wrapper of a StudentModel: exactly `act_window` (normalization inside)."""

    input_names = list(contract.STUDENT_INPUTS)
    output_names = list(contract.OUTPUTS)

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, history: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.act_window(history)


@dataclass
class TorchPolicy:
    """A checkpoint's deterministic policy as the export graph: `module(*inputs) -> (actions, latent)`."""

    checkpoint: Checkpoint
    config: object
    """The checkpoint's training config (TrainConfig or StudentTrainConfig)."""
    model: nn.Module
    """The TeacherModel or StudentModel."""
    module: nn.Module
    """The export graph (StudentOnnx or the teacher's `as_onnx`)."""
    input_groups: list[str]
    """The observation group of each graph input."""
    input_shapes: list[tuple[int, ...]]
    """Each input's shape without the batch axis."""

    @property
    def kind(self) -> str:
        return self.checkpoint.kind

    @property
    def input_names(self) -> list[str]:
        return list(self.module.input_names)

    def __call__(self, *inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.inference_mode():
            a, l = self.module(*(torch.as_tensor(np.asarray(x, dtype=np.float32)) for x in inputs))
        return a.numpy(), l.numpy()


def load_torch_policy(path: str | Path) -> TorchPolicy:
    """A student or teacher checkpoint as its export graph, built from the checkpoint alone (no env)."""
    from rsl_rl.utils import resolve_class

    from legged_lbc.learning.policy import checkpoint_train_config

    ckpt = Checkpoint.load(path)
    cfg = checkpoint_train_config(path)
    dims = ckpt.obs_dims
    num_actions = int(ckpt.infos.get("num_actions", 0))
    if ckpt.kind == STUDENT:
        from legged_lbc.learning.models.student import StudentModel
        from legged_lbc.learning.student_training import rsl_rl_student_config

        rl = rsl_rl_student_config(cfg, with_teacher=False)
        groups = rl["obs_groups"]["student"]
        _, student_cfg = resolve_class(rl["student"])
        model = StudentModel(_zeros(dims, groups, path), rl["obs_groups"], "student", num_actions, **student_cfg)
        module = StudentOnnx(model)
        shapes = [(model.history + 1, model.input_dim)]
    else:
        from legged_lbc.learning.training import TrainConfig, rsl_rl_config

        rl = rsl_rl_config(load_config(TrainConfig, data=ckpt.config))
        groups = rl["obs_groups"]["actor"]
        actor_class, actor_cfg = resolve_class(rl["actor"])
        model = actor_class(_zeros(dims, groups, path), rl["obs_groups"], "actor", num_actions, **actor_cfg)
        module = None
        shapes = [(dims[g],) for g in groups]
    try:
        model.load_state_dict(ckpt.weights)
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint '{path}' does not match its {ckpt.kind} model: {exc}") from exc
    model.eval()
    if module is None:
        module = model.as_onnx()
        if list(module.input_names) != list(groups):
            raise CheckpointError(f"checkpoint '{path}': the teacher's groups {groups} are not "
                                  f"{contract.TEACHER_INPUTS}")
    module.eval()
    return TorchPolicy(ckpt, cfg, model, module, list(groups), shapes)


def _zeros(dims: dict[str, int], groups: list[str], path) -> TensorDict:
    missing = [g for g in groups if g not in dims]
    if missing:
        raise CheckpointError(f"checkpoint '{path}' records no size for observation groups {missing} (obs_dims "
                              f"{dims}); it was saved by an older legged_lbc")
    return TensorDict({g: torch.zeros(1, dims[g]) for g in groups}, batch_size=[1])


# ---------------------------------------------------------------------------------------------- provenance
def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def training_commit(path: str | Path) -> tuple[str, str]:
    """(commit, source): the `Commit:` line of the checkpoint's section (`## <file name>`) in a PROVENANCE.md next
    to it, else git HEAD at export time."""
    path = Path(path)
    prov = path.parent / "PROVENANCE.md"
    if prov.is_file():
        section = re.search(rf"^## {re.escape(path.name)}\s*$(.*?)(?=^## |\Z)", prov.read_text(), re.M | re.S)
        if section:
            m = re.search(r"Commit:\s*`([0-9a-fA-F]{7,40})`", section.group(1))
            if m:
                try:
                    shown = prov.resolve().relative_to(REPO_ROOT)
                except ValueError:
                    shown = prov
                return m.group(1), f"{shown} (section {path.name})"
    return git_commit(), "git HEAD at export"


# ---------------------------------------------------------------------------------------------- metadata
def build_metadata(policy: TorchPolicy, env: LeggedEnv) -> dict:
    """The contract's metadata for `policy`, read from the env it was trained in (robot, layout, kinematics)."""
    cfg, ckpt, robot = policy.config, policy.checkpoint, env.robot
    env_cfg = cfg.env
    layout = env.observation_layout().as_dict()
    n = robot.num_joints
    kin = env.actions_stage.kin
    actions, latent = policy(*(np.zeros((1, *s), np.float32) for s in policy.input_shapes))
    if policy.kind == STUDENT:
        history = int(policy.model.history)
        inputs = [{"name": "history", "group": "student", "shape": ["batch", *policy.input_shapes[0]]}]
    else:
        history = 0
        inputs = [{"name": g, "group": g, "shape": ["batch", *s]} for g, s in zip(policy.input_groups,
                                                                                   policy.input_shapes)]
    commit, source = training_commit(ckpt.path)
    return contract.make_metadata(
        model_kind=policy.kind, inputs=inputs,
        outputs=[{"name": "actions", "shape": ["batch", actions.shape[1]]},
                 {"name": "latent", "shape": ["batch", latent.shape[1]]}],
        robot=robot.cfg.name, joint_names=list(robot.cfg.joint_names),
        default_joint_pos=robot.default_joint_pos, joint_range=robot.joint_range,
        kp=np.full(n, float(robot.cfg.kp)), kd=np.full(n, float(robot.cfg.kd)), effort_limit=robot.effort_limit,
        actuator=asdict(env_cfg.actuator), policy_dt=env_cfg.policy_dt, decimation=env_cfg.decimation,
        sim_timestep=env_cfg.sim.timestep, observation={i["group"]: layout[i["group"]] for i in inputs},
        observation_noise=asdict(env_cfg.randomization.observation_noise), history=history,
        padding_rule=PADDING_RULE, num_actions=int(env.num_actions), latent_dim=int(latent.shape[1]),
        actions=asdict(env_cfg.actions),
        leg_kinematics={f.name: getattr(kin, f.name) for f in fields(LegKinematics)},
        commands={k: list(getattr(env_cfg.commands, k)) for k in ("lin_vel_x", "lin_vel_y", "ang_vel_z")},
        latency=env_cfg.latency.as_metadata(env_cfg.sim.timestep),
        checkpoint=Path(ckpt.path).name, checkpoint_sha256=sha256_file(ckpt.path), training_commit=commit,
        training_commit_source=source,
        exported_with={"export_commit": git_commit(), "torch": torch.__version__, "onnx": onnx.__version__,
                       "opset": OPSET})


# ---------------------------------------------------------------------------------------------- inputs
def rollout_inputs(policy: TorchPolicy, env: LeggedEnv, steps: int) -> list[np.ndarray]:
    """The graph inputs (float32, (steps × N, ...) each) seen in a `steps`-step rollout of the policy in `env`."""
    recorded: list[list[np.ndarray]] = [[] for _ in policy.input_names]
    obs = env.get_observations()
    for _ in range(steps):
        if policy.kind == STUDENT:
            inputs = [env.observation_history()]
        else:
            inputs = [obs[g].numpy() for g in policy.input_groups]
        for r, x in zip(recorded, inputs):
            r.append(np.asarray(x, dtype=np.float32).copy())
        actions, _ = policy(*inputs)
        obs, *_ = env.step(torch.from_numpy(actions))
    return [np.concatenate(r) for r in recorded]


def random_inputs(policy: TorchPolicy, batch: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Random raw inputs from the training distribution as the normalizer saw it: each feature
    N(mean, std²), i.e. standard normal after normalization. (Raw standard normal inputs put features with
    std 0.01 at ±100 σ and the outputs near ±40, where one float32 ulp is 4e-6 and summation order alone
    differs by more than 1e-5.)"""
    norm = policy.model.obs_normalizer
    mean = norm._mean.numpy().reshape(-1) if hasattr(norm, "_mean") else None
    std = norm._std.numpy().reshape(-1) if hasattr(norm, "_std") else None
    out, start = [], 0
    for shape in policy.input_shapes:
        d = shape[-1]
        m = np.zeros(d) if mean is None else mean[start:start + d]
        s = np.ones(d) if std is None else std[start:start + d]
        start += d
        out.append((m + s * rng.standard_normal((batch, *shape))).astype(np.float32))
    return out


def compare(session: onnxruntime.InferenceSession, policy: TorchPolicy, inputs: list[np.ndarray],
            chunk: int = 256) -> float:
    """Largest |onnxruntime − PyTorch| over actions and latents (inputs split into batches of `chunk`)."""
    worst = 0.0
    for i in range(0, inputs[0].shape[0], chunk):
        part = [x[i:i + chunk] for x in inputs]
        ort_out = session.run(list(contract.OUTPUTS), dict(zip(policy.input_names, part)))
        for a, b in zip(ort_out, policy(*part)):
            worst = max(worst, float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64)))))
    return worst


# ---------------------------------------------------------------------------------------------- export
def export_onnx(checkpoint: str | Path, out: str | Path, rollout_steps: int = 50, rollout_envs: int = 4,
                random_batch: int = 64, seed: int = 0, tolerance: float = TOLERANCE) -> dict:
    """Export `checkpoint` to `out` (.onnx) with its metadata; returns a report (path, size, the largest
    differences on recorded and random inputs, the metadata). Raises ExportError if onnxruntime and PyTorch
    differ by more than `tolerance`; `out` is then not written."""
    import onnxruntime as ort

    from legged_lbc.env import LeggedEnv

    out = Path(out)
    if out.suffix != ".onnx":
        raise ExportError(f"output '{out}' must end in .onnx")
    if not out.parent.is_dir():
        raise ExportError(f"output folder '{out.parent}' does not exist")
    policy = load_torch_policy(checkpoint)
    env_cfg = copy.deepcopy(policy.config.env)
    env_cfg.num_envs, env_cfg.num_threads, env_cfg.seed = rollout_envs, 1, seed
    env = LeggedEnv(env_cfg)
    try:
        policy.checkpoint.check_obs_dims({k: int(v.shape[-1]) for k, v in env.get_observations().items()})
        meta = build_metadata(policy, env)
        recorded = rollout_inputs(policy, env, rollout_steps)
    finally:
        env.close()
    names = policy.input_names
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        dummy = tuple(torch.from_numpy(x[:2].copy()) for x in recorded)
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)   # dynamo=False is the TorchScript exporter, on purpose
            torch.onnx.export(policy.module, dummy, str(tmp), dynamo=False, opset_version=OPSET, export_params=True,
                              do_constant_folding=True, input_names=names, output_names=list(contract.OUTPUTS),
                              dynamic_axes={n: {0: "batch"} for n in [*names, *contract.OUTPUTS]})
        model = onnx.load(str(tmp))
        model.doc_string = (f"legged_lbc {policy.kind} policy from {Path(checkpoint).name}; contract in metadata "
                            f"key '{contract.METADATA_KEY}' (legged_lbc/deploy/contract.py)")
        del model.metadata_props[:]
        entry = model.metadata_props.add()
        entry.key, entry.value = contract.METADATA_KEY, contract.dumps(meta)
        onnx.checker.check_model(model, full_check=True)
        onnx.save_model(model, str(tmp), save_as_external_data=False)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        session = ort.InferenceSession(str(tmp), opts, providers=["CPUExecutionProvider"])
        rng = np.random.default_rng(seed)
        diff_recorded = compare(session, policy, recorded)
        diff_random = max(compare(session, policy, random_inputs(policy, random_batch, rng)),
                          compare(session, policy, random_inputs(policy, 1, rng)))
        if not (diff_recorded <= tolerance and diff_random <= tolerance):
            raise ExportError(f"onnxruntime and PyTorch differ by {max(diff_recorded, diff_random):.3g} (recorded "
                              f"inputs {diff_recorded:.3g}, random {diff_random:.3g}; tolerance {tolerance:g}): the "
                              f"ONNX graph of '{checkpoint}' is not the PyTorch policy; nothing written to '{out}'")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return {"path": str(out), "size_bytes": out.stat().st_size, "kind": policy.kind,
            "max_abs_diff_recorded": diff_recorded, "max_abs_diff_random": diff_random,
            "recorded_samples": int(recorded[0].shape[0]), "tolerance": tolerance, "metadata": meta}
