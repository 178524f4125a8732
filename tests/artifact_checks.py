"""Checks of shipped artifacts written as functions of the file under test, so that a test runs them on the shipped
file and another (or a throwaway script) on a deliberately broken copy: an ONNX file is the export of its
checkpoint (`onnx_export_mismatch`), a copy of an ONNX file with one weight tensor scaled (`scaled_onnx_copy`),
the torch-free runner driving the training env through `evaluate` (`RunnerDriver`)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from legged_lbc.deploy import contract
from legged_lbc.deploy.export import TOLERANCE, export_onnx, load_torch_policy, random_inputs, rollout_inputs, \
    sha256_file


def onnx_metadata(path: str | Path) -> dict:
    """The contract JSON stored in an ONNX file's `legged_lbc` metadata entry."""
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    return json.loads(props[contract.METADATA_KEY])


def _session(path: str | Path):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def reference_inputs(checkpoint: str | Path, steps: int = 120, envs: int = 3, batch: int = 64,
                     seed: int = 0) -> list[list[np.ndarray]]:
    """Graph inputs to compare policies on: those recorded in a `steps`-step rollout of the checkpoint's policy in
    its own training env (`envs` robots; 120 steps fill a student's 101-frame window), and a `batch` of random
    inputs from the training distribution; a list of input sets, each a list with one array per graph input."""
    from legged_lbc.env import LeggedEnv

    policy = load_torch_policy(checkpoint)
    cfg = copy.deepcopy(policy.config.env)
    cfg.num_envs, cfg.num_threads, cfg.seed = envs, 1, seed
    env = LeggedEnv(cfg)
    try:
        recorded = rollout_inputs(policy, env, steps)
    finally:
        env.close()
    return [recorded, random_inputs(policy, batch, np.random.default_rng(seed))]


def onnx_export_mismatch(candidate: str | Path, checkpoint: str | Path, reference_onnx: str | Path,
                         inputs: list[list[np.ndarray]], atol: float = TOLERANCE) -> str | None:
    """None if the ONNX file `candidate` is the export of `checkpoint`, else what differs: its metadata names
    another checkpoint (sha256), or its outputs (actions, latent) differ by more than `atol` from those of
    `reference_onnx` (the checkpoint exported now by `legged_lbc.deploy.export`) or of the PyTorch policy on
    `inputs` (see `reference_inputs`). The message names the initializers whose values differ."""
    meta = onnx_metadata(candidate)
    if meta["checkpoint_sha256"] != sha256_file(checkpoint):
        return f"'{candidate}' was exported from another checkpoint than '{checkpoint}' (sha256 in its metadata)"
    policy = load_torch_policy(checkpoint)
    names = policy.input_names
    got_s, ref_s = _session(candidate), _session(reference_onnx)
    worst = {"reference_onnx": 0.0, "pytorch": 0.0}
    for inputs_set in inputs:
        feed = dict(zip(names, inputs_set))
        got = got_s.run(list(contract.OUTPUTS), feed)
        for key, ref in (("reference_onnx", ref_s.run(list(contract.OUTPUTS), feed)), ("pytorch", policy(*inputs_set))):
            for a, b in zip(got, ref):
                worst[key] = max(worst[key], float(np.abs(a.astype(np.float64) - b.astype(np.float64)).max()))
    if max(worst.values()) <= atol:
        return None
    return (f"'{candidate}' is not the export of '{checkpoint}': its outputs differ by {worst['reference_onnx']:.3g} "
            f"from a fresh export's and by {worst['pytorch']:.3g} from PyTorch's (tolerance {atol:g}); initializers "
            f"that differ: {differing_initializers(candidate, reference_onnx)}; re-export: python "
            f"scripts/export_onnx.py --policy {checkpoint} --out {candidate}")


def differing_initializers(a: str | Path, b: str | Path, atol: float = 1e-6) -> list[str]:
    """Names of the initializers of `a` that `b` lacks or holds with another shape or values (beyond `atol`)."""
    theirs = {t.name: numpy_helper.to_array(t) for t in onnx.load(str(b)).graph.initializer}
    out = []
    for t in onnx.load(str(a)).graph.initializer:
        x, y = numpy_helper.to_array(t), theirs.get(t.name)
        if y is None or x.shape != y.shape or np.abs(x.astype(np.float64) - y.astype(np.float64)).max(initial=0) > atol:
            out.append(t.name)
    return out


def scaled_onnx_copy(src: str | Path, dst: str | Path, factor: float = 1.05, name: str | None = None) -> str:
    """Write `src` to `dst` with one initializer multiplied by `factor` (default: the largest); returns its name."""
    model = onnx.load(str(src))
    inits = list(model.graph.initializer)
    target = next(t for t in inits if t.name == name) if name else max(inits, key=lambda t: int(np.prod(t.dims)))
    values = numpy_helper.to_array(target)
    target.CopyFrom(numpy_helper.from_array((values * factor).astype(values.dtype), target.name))
    onnx.save(model, str(dst))
    return target.name


def export_to(checkpoint: str | Path, out: str | Path) -> Path:
    """`checkpoint` exported to `out` by the project's exporter (itself checked against PyTorch to 1e-5)."""
    export_onnx(checkpoint, out, rollout_steps=10, rollout_envs=2)
    return Path(out)


class RunnerDriver:
    """The torch-free deploy runner as the `policy` of `legged_lbc.eval.evaluation.evaluate`: each call reads the
    env's raw readings (joint state, base orientation and velocities, command), steps the runner and hands its
    actions to the env. `check` (optional, PyTorch policy of the same checkpoint) records the largest difference
    between the runner's actions and that policy's on the env's window (`worst_torch`); `worst_targets` is the
    largest difference between the runner's joint targets and the env's, over robots that never fell."""

    def __init__(self, runner, env, check=None) -> None:
        self.runner, self.env, self.check = runner, env, check
        self.started = False
        self.targets: np.ndarray | None = None
        self.ever_reset = np.zeros(env.num_envs, dtype=bool)
        self.worst_torch = self.worst_targets = 0.0

    def __call__(self, obs) -> torch.Tensor:
        env, runner = self.env, self.runner
        if not self.started:      # `evaluate` has just reset every env: start the runner from the same FTG phases
            runner.reset(phases=env.actions_stage.ftg.phase)
            self.started = True
        s = env.state
        self.targets = runner.step(s.q, s.qd, s.base_quat, s.ang_vel_b, s.lin_vel_b, env.commands.commands)
        if self.check is not None:
            ref = self.check(env.observation_history())[0]
            self.worst_torch = max(self.worst_torch, float(np.abs(runner.raw_actions - ref)[~self.ever_reset]
                                                           .max(initial=0.0)))
        return torch.from_numpy(runner.raw_actions)

    def on_step(self, env) -> None:
        """`evaluate`'s on_step: compare the targets (an env that restarted no longer matches the runner's state)."""
        self.ever_reset |= env.episode_length_buf.numpy() == 0
        kept = ~self.ever_reset
        self.worst_targets = max(self.worst_targets, float(np.abs(self.targets - env.joint_targets)[kept]
                                                           .max(initial=0.0)))
