"""Data-parallel training under torchrun on 2 CPU ranks (gloo; `learning/distributed.py`): parameters and
optimizer state bitwise equal on both ranks after every update while their data differ, for the teacher and
the student; one curriculum (particle filters that do update, equal on both ranks); one checkpoint writer; a
SIGTERM to one rank stops both with a checkpoint; a split batch's all-reduced gradient is the whole batch's;
bad input is refused with one line before any env is built."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import torch
import yaml

from legged_lbc import REPO_ROOT

TORCHRUN = str(Path(sys.executable).parent / "torchrun")
WORKER = str(REPO_ROOT / "tests" / "distributed_worker.py")
TEACHER_SCRIPT = str(REPO_ROOT / "scripts" / "train_teacher.py")
TIMEOUT = 180   # s: a hang fails the test instead of blocking CI
TINY = ["env.num_envs=4", "num_steps_per_env=8", "save_interval=1000"]
CURRICULUM = ["env.episode_length_s=0.3", "env.curriculum.n_evaluate=1", "env.curriculum.n_traj=1",
              "env.curriculum.max_wait=0", "env.curriculum.velocity_window_s=0.04"]   # filters update every iteration


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def torchrun(*args: str) -> list[str]:
    return [TORCHRUN, "--nnodes", "1", "--nproc-per-node", "2", "--master-addr", "127.0.0.1",
            "--master-port", str(free_port()), *args]


def env() -> dict:
    return {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}


def run_worker(tmp_path: Path, kind: str, *overrides: str) -> list[list[dict]]:
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.run(torchrun(WORKER, "--kind", kind, "--run-dir", str(tmp_path / "run"), "--out", str(out),
                                   *overrides), capture_output=True, text=True, timeout=TIMEOUT, env=env())
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return [[json.loads(line) for line in (out / f"rank{r}.jsonl").read_text().splitlines()[1:]] for r in (0, 1)]


def assert_in_sync(ranks: list[list[dict]], iterations: int) -> None:
    r0, r1 = ranks
    assert [s["iteration"] for s in r0] == [s["iteration"] for s in r1] == list(range(iterations))
    for a, b in zip(r0, r1):
        assert a["params"] == b["params"] and a["optimizer"] == b["optimizer"], f"ranks differ after update {a}"
        assert a["curriculum"] == b["curriculum"] and a["lr"] == b["lr"]
        assert a["data"] != b["data"], "both ranks collected the same data: the test would not see a missing reduce"
    assert len({s["params"] for s in r0}) == iterations, "the parameters did not change at every update"


def test_teacher_on_two_ranks_stays_bitwise_equal_with_one_curriculum_and_one_writer(tmp_path):
    ranks = run_worker(tmp_path, "teacher", *TINY, "max_iterations=5", "env.terrain=curriculum:hills,stairs",
                       *CURRICULUM)
    assert_in_sync(ranks, 5)
    assert min(ranks[0][-1]["generations"]) >= 2, "the particle filters did not update within the test"
    run = tmp_path / "run"
    assert sorted(p.name for p in run.glob("model_*.pt")) == ["model_0.pt", "model_4.pt"]
    assert len(list(run.glob("events.out.tfevents.*"))) == 1      # rank 0 alone logs


def test_student_on_two_ranks_stays_bitwise_equal(tmp_path):
    ranks = run_worker(tmp_path, "student", *TINY, "max_iterations=3", "model.history=8", *CURRICULUM)
    assert_in_sync(ranks, 3)
    assert min(ranks[0][-1]["generations"]) >= 1, "the particle filters did not update within the test"
    assert sorted(p.name for p in (tmp_path / "run").glob("model_*.pt")) == ["model_0.pt", "model_2.pt"]


def test_split_batch_all_reduced_gradient_is_the_whole_batch_gradient(tmp_path):
    sys.path.insert(0, str(REPO_ROOT / "tests"))
    from distributed_worker import gradient_fixture

    (tmp_path / "out").mkdir()
    proc = subprocess.run(torchrun(WORKER, "--kind", "gradient", "--run-dir", str(tmp_path), "--out",
                                   str(tmp_path / "out")), capture_output=True, text=True, timeout=TIMEOUT, env=env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    net, x, y = gradient_fixture()
    torch.nn.functional.mse_loss(net(x), y).backward()
    whole = [p.grad for p in net.parameters()]
    g0, g1 = (torch.load(tmp_path / "out" / f"grad{r}.pt") for r in (0, 1))
    for a, b, w in zip(g0, g1, whole):
        assert torch.equal(a, b)
        torch.testing.assert_close(a, w, rtol=1e-5, atol=1e-7)
    net.zero_grad()
    torch.nn.functional.mse_loss(net(x[:6]), y[:6]).backward()   # a half alone is far from the whole: not vacuous
    assert max(float((p.grad - w).abs().max()) for p, w in zip(net.parameters(), whole)) > 1e-3


def worker_pids(launcher: subprocess.Popen) -> dict[int, int]:
    """{rank: pid} of torchrun's worker processes."""
    out = {}
    for pid in Path(f"/proc/{launcher.pid}/task/{launcher.pid}/children").read_text().split():
        environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        rank = [e for e in environ if e.startswith(b"RANK=")]
        if rank:
            out[int(rank[0][5:])] = int(pid)
    return out


def test_sigterm_to_one_rank_stops_both_with_one_checkpoint_then_resumes_on_one_process(tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen(torchrun(TEACHER_SCRIPT, "--run-dir", str(run), *TINY, "max_iterations=1000",
                                     "env.terrain=curriculum:hills,stairs", *CURRICULUM),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env())
    try:
        deadline = time.time() + TIMEOUT
        while time.time() < deadline and not (run / "model_0.pt").exists():
            time.sleep(0.2)
        assert (run / "model_0.pt").exists(), "no first checkpoint"
        pids = worker_pids(proc)
        assert sorted(pids) == [0, 1]
        os.kill(pids[1], signal.SIGTERM)
        output, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0 and "signal on another rank: saved" in output, output[-3000:]   # rank 0 reports the interruption
    assert "exitcode  : 130" in output and "[rank0]: Traceback" not in output and "[rank1]: Traceback" not in output
    saved = sorted(run.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    assert len(saved) == 2 and saved[-1].name != "model_0.pt", [p.name for p in saved]
    stopped_at = int(saved[-1].stem.split("_")[1])
    # resumable with another world size: one process continues from the agreed checkpoint and its curriculum
    resumed = subprocess.run([sys.executable, TEACHER_SCRIPT, "--resume", str(run), f"max_iterations={stopped_at + 2}"],
                             capture_output=True, text=True, timeout=TIMEOUT)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"resumed from {saved[-1]}" in resumed.stdout and (run / f"model_{stopped_at + 1}.pt").exists()


def run_script(*args: str, extra_env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, TEACHER_SCRIPT, *args], capture_output=True, text=True, timeout=60,
                          env={**os.environ, **(extra_env or {})})


def test_bad_input_is_refused_with_one_line_before_any_env(tmp_path):
    cores = len(os.sched_getaffinity(0))
    too_many = run_script("--threads-per-rank", str(cores + 1), "--run-dir", str(tmp_path / "a"))
    assert too_many.returncode == 2 and f"--threads-per-rank {cores + 1} is outside 1..{cores}" in too_many.stderr
    ranks = {"WORLD_SIZE": str(cores + 1), "LOCAL_WORLD_SIZE": str(cores + 1), "RANK": "0", "LOCAL_RANK": "0"}
    world = run_script("--run-dir", str(tmp_path / "b"), extra_env=ranks)
    assert world.returncode == 2 and f"world size does not fit this machine: {cores + 1} ranks" in world.stderr
    # a resume whose curriculum does not fit: a rough teacher's checkpoint in a flat run's folder
    run = tmp_path / "c"
    run.mkdir()
    shutil.copyfile(REPO_ROOT / "export/anymal_c/teacher_rough.pt", run / "model_5.pt")
    (run / "config.yaml").write_text(yaml.safe_dump({"env": {"terrain": "flat"}}))
    resume = run_script("--resume", str(run))
    assert resume.returncode == 2 and "the checkpoint's curriculum has terrain types" in resume.stderr
    for proc in (too_many, world, resume):
        lines = proc.stderr.strip().splitlines()   # argparse's usage, then the one line
        assert "Traceback" not in proc.stderr and lines[-1].startswith("train_teacher.py: error: ")
        assert sum("error" in line for line in lines) == 1
        assert "run dir" not in proc.stdout                                                   # before any env
