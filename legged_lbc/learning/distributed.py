"""Data-parallel training under `torchrun` (README "Distributed training", docs/design.md §7).

Every rank (process) runs its own environments and a copy of the learner; rsl_rl averages the gradients
(bucketed all-reduce, every minibatch), broadcasts parameters and normalizer state at `learn()`, syncs the
adaptive learning rate and all-reduces the normalizers' statistics. This module adds what rsl_rl assumes away:

- the process group on CPU (gloo) as well as GPU (NCCL, the learner on `cuda:{local_rank}`, the simulation
  on the CPU): `setup`, used by the runners' `_configure_multi_gpu`;
- per-rank torch seeds (`rank_seed`; env draws are keyed by global env index, `mdp/env_random.py`) and each
  rank's share of the cores (`DistContext.threads`);
- one terrain curriculum: every rank's trajectory records go to rank 0, which updates the particle filters
  and broadcasts them (`end_iteration`);
- an agreed stop: SIGTERM, Ctrl-C or a time limit on any rank stops all ranks at the same iteration
  (`StopRequest.agreed`, an all-reduced flag), then rank 0 saves.

Scaling contract: `env.num_envs` is per rank (the total is world size × it), minibatches per rank and the
learning rate are unchanged, the curriculum counts the episodes of all ranks.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
import torch
import torch.distributed as dist

from legged_lbc.config import ConfigError
from legged_lbc.sim.batched import default_num_threads

if TYPE_CHECKING:
    from legged_lbc.env import LeggedEnv


@dataclass(frozen=True)
class DistContext:
    """This process's place in the run (world size 1: a plain single-process run)."""

    rank: int = 0
    local_rank: int = 0
    world_size: int = 1
    local_world_size: int = 1
    threads: int = 1
    """Physics and torch threads of this rank (the rank's share of the node's cores)."""
    backend: str | None = None
    """gloo (CPU learner) or nccl (learner on cuda:{local_rank}); None in a single process."""
    device: str = "cpu"
    """The learner's device."""

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def multi_gpu_cfg(self) -> dict | None:
        """rsl_rl's `cfg["multi_gpu"]` (None in a single process)."""
        if not self.enabled:
            return None
        return {"global_rank": self.rank, "local_rank": self.local_rank, "world_size": self.world_size}


_CONTEXT: DistContext | None = None


def _env_int(name: str, default: int) -> int:
    raw = os.environ.get(name)
    if raw in (None, ""):
        return default
    try:
        return int(raw)
    except ValueError:
        raise ConfigError(f"environment variable {name}={raw!r} is not an integer (set by torchrun)") from None


def resolve(threads_per_rank: int | None = None, learner: str = "auto") -> DistContext:
    """This process's context from torchrun's variables (WORLD_SIZE, RANK, LOCAL_RANK, LOCAL_WORLD_SIZE),
    checked against the machine; starts nothing. `learner`: auto (CUDA where it exists under torchrun), cpu, cuda."""
    world, rank = _env_int("WORLD_SIZE", 1), _env_int("RANK", 0)
    local_rank = _env_int("LOCAL_RANK", 0)
    local_world = _env_int("LOCAL_WORLD_SIZE", world)
    cores = default_num_threads()
    if world < 1 or not 0 <= rank < world or not 0 <= local_rank < local_world or local_world > world:
        raise ConfigError(f"world size {world}, rank {rank}, local rank {local_rank} of {local_world}: not a layout "
                          f"torchrun makes; launch with torchrun --nproc-per-node K")
    if local_world > cores:
        raise ConfigError(f"world size does not fit this machine: {local_world} ranks on a node with {cores} cores "
                          f"(each rank needs a core); use --nproc-per-node {cores} or fewer")
    if threads_per_rank is not None and not 1 <= threads_per_rank <= cores:
        raise ConfigError(f"--threads-per-rank {threads_per_rank} is outside 1..{cores} (the cores of this machine)")
    threads = threads_per_rank or max(1, cores // local_world)
    if learner not in ("auto", "cpu", "cuda"):
        raise ConfigError(f"learner device '{learner}' is unknown; valid: auto, cpu, cuda")
    cuda = world > 1 and learner != "cpu" and (learner == "cuda" or torch.cuda.is_available())
    if cuda and torch.cuda.device_count() < local_world:
        raise ConfigError(f"world size does not fit this machine: {local_world} ranks on a node with "
                          f"{torch.cuda.device_count()} CUDA devices; use --learner cpu (gloo) or fewer ranks")
    backend = ("nccl" if cuda else "gloo") if world > 1 else None
    return DistContext(rank, local_rank, world, local_world, threads, backend, f"cuda:{local_rank}" if cuda else "cpu")


def setup(threads_per_rank: int | None = None, learner: str = "auto") -> DistContext:
    """Resolve this process's context and, under torchrun, join the process group (once per process)."""
    global _CONTEXT
    ctx = resolve(threads_per_rank, learner)
    if ctx.enabled and not dist.is_initialized():
        dist.init_process_group(ctx.backend, rank=ctx.rank, world_size=ctx.world_size)
        if ctx.backend == "nccl":
            torch.cuda.set_device(ctx.local_rank)
    _CONTEXT = ctx
    return ctx


def context() -> DistContext:
    """The context `setup` made (else made now from the environment, with the default threads)."""
    return _CONTEXT if _CONTEXT is not None else setup()


def main_rank() -> bool:
    """Whether this process is rank 0, from torchrun's RANK (usable before `setup`, e.g. to print an error once)."""
    return os.environ.get("RANK", "0") in ("", "0")


def rank_seed(seed: int, rank: int) -> int:
    """The seed of a rank's torch draws (action sampling, minibatch order): rank 0 keeps `seed`, rank r > 0 gets an
    independent one from numpy's SeedSequence((seed, r)). Env-side draws are keyed by global env index instead
    (`mdp/env_random.py`)."""
    if rank == 0:
        return seed
    return int(np.random.SeedSequence([seed, rank]).generate_state(1, dtype=np.uint32)[0] >> 1)


def broadcast_object(obj: Any, ctx: DistContext | None = None) -> Any:
    """Rank 0's `obj` on every rank (picklable objects; a no-op in a single process)."""
    ctx = ctx or context()
    if not ctx.enabled:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def quiet_unless_main(ctx: DistContext | None = None) -> contextlib.AbstractContextManager:
    """Silence stdout on ranks other than 0 (rsl_rl prints its models while it builds them)."""
    ctx = ctx or context()
    return contextlib.nullcontext() if ctx.is_main else contextlib.redirect_stdout(io.StringIO())


def barrier(ctx: DistContext | None = None) -> None:
    ctx = ctx or context()
    if ctx.enabled:
        dist.barrier()


def close(synchronize: bool = False) -> None:
    """Leave the process group (at the end of a script). `synchronize` (after a run every rank finished): wait
    for all ranks first, so that no rank tears its gloo connections down while a peer still uses them (a
    suspected cause of an intermittent "terminate called without an active exception" at the end of two-rank
    runs)."""
    if dist.is_initialized():
        if synchronize:
            dist.barrier()
        dist.destroy_process_group()


# ---------------------------------------------------------------------------------------------- scripts
def add_arguments(parser) -> None:
    """The training scripts' options for processes and stopping."""
    parser.add_argument("--threads-per-rank", type=int, metavar="N", help="physics and torch threads of each "
                        "process (default: the cores / the processes on this node; without torchrun: all cores)")
    parser.add_argument("--learner", default="auto", choices=["auto", "cpu", "cuda"], help="under torchrun, the "
                        "learner's device: auto = cuda:{local_rank} with NCCL where CUDA exists, else the CPU with gloo")
    parser.add_argument("--time-limit-min", type=float, metavar="MIN", help="stop after MIN minutes of wall time, "
                        "with a checkpoint (exit code 0)")


def fail(parser, message: str) -> NoReturn:
    """Refuse bad input with one line, printed once (by rank 0 under torchrun); exit code 2."""
    if main_rank():
        parser.error(message)
    sys.exit(2)


def shared_run_dir(path: Path | None) -> Path:
    """Rank 0's run folder on every rank (a default name carries rank 0's clock)."""
    return Path(broadcast_object(str(path) if path is not None else None))


# ---------------------------------------------------------------------------------------------- curriculum
def broadcast_curriculum(env: LeggedEnv, seed: int, ctx: DistContext | None = None) -> None:
    """Before training: every rank takes rank 0's particle filters (fresh, resumed or fine-tuned), and draws its
    particle assignments from a random stream of its own."""
    ctx = ctx or context()
    filters = getattr(env.terrain_stage, "filters", [])
    if not ctx.enabled or not filters:
        return
    states = broadcast_object([f.state_dict() for f in filters] if ctx.is_main else None, ctx)
    if not ctx.is_main:
        for i, (f, state) in enumerate(zip(filters, states)):
            f.load_state_dict(state, keep_rng=True)
            f.rng = np.random.default_rng([seed, ctx.rank, i])


def end_iteration(env: LeggedEnv, iteration: int, ctx: DistContext | None = None) -> None:
    """The env's once-per-iteration hook with one curriculum for all ranks: the ranks hand their trajectory
    records since the last iteration to rank 0, rank 0 updates the particle filters when due and broadcasts the
    updated ones, so every rank assigns from the same particles and rank 0's checkpoint holds them all."""
    ctx = ctx or context()
    filters = getattr(env.terrain_stage, "filters", [])
    if not ctx.enabled or not filters:
        env.end_iteration(iteration)
        return
    windows = None if ctx.is_main else [f.take_window() for f in filters]
    gathered = [None] * ctx.world_size if ctx.is_main else None
    dist.gather_object(windows, gathered, dst=0)
    states = None
    if ctx.is_main:
        for rank_windows in gathered[1:]:
            for f, window in zip(filters, rank_windows):
                f.add_window(window)
        states = [f.state_dict() if f.maybe_update(iteration) else None for f in filters]
    states = broadcast_object(states, ctx)
    if not ctx.is_main:
        for f, state in zip(filters, states):
            if state is not None:
                f.load_state_dict(state, keep_rng=True)


# ---------------------------------------------------------------------------------------------- stopping
class TrainingStopped(Exception):
    """All ranks agreed to stop (a signal or the time limit); `interrupted`: by a signal."""

    def __init__(self, reason: str, interrupted: bool) -> None:
        super().__init__(reason)
        self.reason, self.interrupted = reason, interrupted


class StopRequest:
    """A stop asked for by a signal or a time limit. In a single process SIGTERM raises KeyboardInterrupt at
    once (as Ctrl-C does); under torchrun SIGTERM and Ctrl-C only set a flag, and all ranks stop together at
    the end of an iteration once any rank has it (`agreed`), so that no rank waits in a collective for a rank
    that left. A second signal under torchrun raises KeyboardInterrupt at once (no agreed checkpoint)."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.deadline: float | None = None

    def install(self, ctx: DistContext, time_limit_s: float | None = None) -> None:
        """Handle SIGTERM (and under torchrun SIGINT); stop after `time_limit_s` seconds of wall time."""
        self.reason = None
        self.deadline = None if time_limit_s is None else time.monotonic() + time_limit_s

        def on_signal(signum: int, frame) -> None:
            if not ctx.enabled or self.reason is not None:
                raise KeyboardInterrupt
            self.reason = signal.Signals(signum).name

        signal.signal(signal.SIGTERM, on_signal)
        if ctx.enabled:
            signal.signal(signal.SIGINT, on_signal)

    def agreed(self, ctx: DistContext) -> TrainingStopped | None:
        """The stop all ranks agree on at this point (one all-reduce under torchrun), or None to go on."""
        timed_out = self.deadline is not None and time.monotonic() >= self.deadline
        code = 2.0 if self.reason is not None else (1.0 if timed_out else 0.0)
        if ctx.enabled:
            flag = torch.tensor([code], device=ctx.device)
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
            code = float(flag.item())
        if code == 0.0:
            return None
        return TrainingStopped(self.reason or ("signal on another rank" if code == 2.0 else "time limit"),
                               interrupted=code == 2.0)


STOP = StopRequest()
"""This process's stop request (installed by the training scripts)."""


# ---------------------------------------------------------------------------------------------- timing
class CollectiveTimer:
    """Accumulates the wall time an algorithm spends in its gradient all-reduce (`reduce_parameters`)."""

    def __init__(self, alg) -> None:
        self.seconds, self.calls = 0.0, 0
        reduce = alg.reduce_parameters

        def timed_reduce() -> None:
            t0 = time.perf_counter()
            reduce()
            self.seconds += time.perf_counter() - t0
            self.calls += 1

        alg.reduce_parameters = timed_reduce

    def take(self) -> float:
        """Seconds since the last call."""
        seconds, self.seconds = self.seconds, 0.0
        return seconds
