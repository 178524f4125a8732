"""Per-step latency of an exported ONNX policy: the network alone, the deploy runner's whole step and PyTorch's
forward pass of the checkpoint it was exported from, one thread each (`scripts/benchmark.py inference`)."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch

from legged_lbc.config import ConfigError
from legged_lbc.deploy.contract import ContractError, STUDENT
from legged_lbc.deploy.export import load_torch_policy, sha256_file
from legged_lbc.deploy.runner import PolicyRunner
from legged_lbc.learning.checkpoint import CheckpointError
from legged_lbc.provenance import cpu_name


def bench_inference(policy_path: str, checkpoint: str | None = None, batch: int = 1, steps: int = 3000,
                    rounds: int = 6, warmup: int = 100) -> dict:
    """Latency per policy step [ms] of the ONNX network, the runner's whole step and PyTorch, one thread each,
    measured in alternating rounds so that background load hits all three alike."""
    try:
        runner = PolicyRunner(policy_path, num_robots=batch)
    except (ContractError, FileNotFoundError) as exc:
        raise ConfigError(str(exc)) from None
    meta = runner.meta
    ckpt = Path(checkpoint) if checkpoint else Path(policy_path).parent / meta["checkpoint"]
    if not ckpt.is_file():
        raise ConfigError(f"the PyTorch checkpoint '{ckpt}' the ONNX file was exported from is not there; pass --checkpoint")
    if sha256_file(ckpt) != meta["checkpoint_sha256"]:
        raise ConfigError(f"checkpoint '{ckpt}' is not the one '{policy_path}' was exported from (sha256 differs)")
    try:
        policy = load_torch_policy(ckpt)
    except CheckpointError as exc:
        raise ConfigError(str(exc)) from None
    torch.set_num_threads(1)
    b, rng = batch, np.random.default_rng(0)
    # Readings of a robot trotting in place: default pose + small joint motion, level base, a forward command.
    q0 = np.tile(runner.default_joint_pos, (b, 1))
    quat, cmd = np.tile([1.0, 0.0, 0.0, 0.0], (b, 1)), np.tile([0.5, 0.0, 0.0], (b, 1))
    priv = {}
    if meta.kind != STUDENT:
        priv = {"privileged": rng.standard_normal((b, runner.privileged_dim)).astype(np.float32) * 0.1}

    def readings(t: int):
        return (q0 + 0.05 * np.sin(0.3 * t), np.full((b, 12), 0.1 * np.cos(0.3 * t)), quat,
                np.zeros((b, 3)), np.zeros((b, 3)), cmd)

    for t in range(max(warmup, meta.window)):
        runner.step(*readings(t), **priv)
    feeds = {"history": runner.window()} if meta.kind == STUDENT else {"policy": runner.observation, **priv}
    torch_inputs = [torch.from_numpy(np.ascontiguousarray(feeds[n])) for n in policy.input_names]
    samples = {"onnx": [], "runner": [], "torch": []}
    clock = time.perf_counter
    rounds = max(1, rounds)
    per_round = max(1, steps // rounds)
    step_t = warmup
    with torch.inference_mode():
        for _ in range(5):
            policy.module(*torch_inputs)
        for _ in range(rounds):
            for _ in range(per_round):
                t0 = clock()
                runner.session.run(["actions", "latent"], feeds)
                samples["onnx"].append(clock() - t0)
            for _ in range(per_round):
                r = readings(step_t)
                step_t += 1
                t0 = clock()
                runner.step(*r, **priv)
                samples["runner"].append(clock() - t0)
            for _ in range(per_round):
                t0 = clock()
                policy.module(*torch_inputs)
                samples["torch"].append(clock() - t0)
    out: dict = {}
    for name, v in samples.items():
        ms = np.asarray(v) * 1e3
        out[f"{name}_ms_per_step"] = float(np.median(ms))
        out[f"{name}_ms_per_step_p99"] = float(np.percentile(ms, 99))
    out.update({
        "policy": str(policy_path), "kind": meta.kind, "batch": b, "window": meta.window,
        "input_shape": list(next(iter(feeds.values())).shape), "steps_per_measure": per_round * rounds,
        "rounds": rounds, "threads": 1, "load_average_1min": os.getloadavg()[0], "cpu": cpu_name(),
        "note": "onnx: InferenceSession.run alone (1 intra-op thread, no spinning); runner: PolicyRunner.step "
                "(checks, observation, history, network, FTG + IK); torch: the checkpoint's export graph "
                "(student: act_window) under inference_mode, torch.set_num_threads(1); alternating rounds",
    })
    return out
