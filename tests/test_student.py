"""The blind student: its observation history, the three equal ways to run it (streaming, window, sequence),
its distillation (loss, who acts), checkpoints and bad input. Tiny envs; the shipped rough teacher labels."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.env import LeggedEnv
from legged_lbc.learning.checkpoint import Checkpoint, CheckpointError, latest_checkpoint
from legged_lbc.learning.student_training import StudentRunner, load_student_config
from legged_lbc.mdp.history import ObservationHistory

TEACHER = REPO_ROOT / "export/anymal_c/teacher_rough.pt"
CONFIG = REPO_ROOT / "configs/student_rough.yaml"


def _runner(tmp_path=None, n: int = 6, history: int = 8, extra: tuple = ()) -> StudentRunner:
    cfg = load_student_config(CONFIG, [f"env.num_envs={n}", "env.num_threads=1", f"model.history={history}",
                                       "num_steps_per_env=12", "env.episode_length_s=0.3", *extra])
    env = LeggedEnv(cfg.env)
    runner = StudentRunner(env, cfg, None if tmp_path is None else str(tmp_path))
    runner.load_teacher(str(TEACHER))
    return runner


def test_history_ages_and_pads_each_env_with_its_first_frame():
    h = ObservationHistory(num_envs=2, window=3, dim=1)
    h.push(np.array([[1.0], [10.0]], np.float32), fresh=np.array([True, True]))
    np.testing.assert_array_equal(h.window()[..., 0], [[1, 1, 1], [10, 10, 10]])
    h.push(np.array([[2.0], [11.0]], np.float32), fresh=np.array([False, False]))
    h.push(np.array([[3.0], [20.0]], np.float32), fresh=np.array([False, True]))   # env 1 starts an episode
    np.testing.assert_array_equal(h.window()[..., 0], [[1, 2, 3], [20, 20, 20]])
    h.push(np.array([[4.0], [21.0]], np.float32), fresh=np.array([False, False]))
    np.testing.assert_array_equal(h.window()[..., 0], [[2, 3, 4], [20, 20, 21]])


def test_env_history_holds_the_student_frames_and_restarts_at_resets():
    runner = _runner(n=4, history=4)
    env = runner.env
    frames = []
    for _ in range(20):
        obs, _, dones, _ = env.step(torch.zeros(4, env.num_actions))
        frames.append(obs["student"].numpy().copy())
        win = env.observation_history()
        np.testing.assert_array_equal(win[:, -1], frames[-1])
        start = env.episode_length_buf.numpy() == 0
        assert (win[start] == win[start][:, -1:]).all()        # a fresh episode: all copies of its first frame
    np.testing.assert_array_equal(obs["student"].numpy(), obs["policy"].numpy())   # the noisy o_t
    env.close()


def test_streaming_window_and_sequence_agree_over_a_rollout_with_resets():
    """The rollout's streaming actions = the window model on the env history = the training pass over
    [context + rollout] with episode starts."""
    runner = _runner(n=5, history=8)
    env, student = runner.env, runner.alg.student
    torch.manual_seed(0)
    for p in student.encoder.parameters():      # not the teacher's zeros: a non-trivial encoder
        p.data.normal_(0.0, 0.2)
    obs = env.get_observations()
    context = torch.from_numpy(env.observation_history())
    student.prime(context[:, :-1])
    streamed, windowed, frames, dones_seen = [], [], [], []
    with torch.no_grad():
        for _ in range(30):
            streamed.append(student(obs))
            windowed.append(student.act_window(torch.from_numpy(env.observation_history()))[0])
            frames.append(obs["student"])
            obs, _, dones, _ = env.step(streamed[-1])
            student.reset(dones)
            dones_seen.append(dones)
    assert torch.stack(dones_seen).any(), "the episode length should force resets inside the rollout"
    torch.testing.assert_close(torch.stack(streamed), torch.stack(windowed), atol=1e-5, rtol=0)
    seq = torch.cat([context[:, :-1], torch.stack(frames, 1)], dim=1)
    starts = torch.zeros(seq.shape[:2], dtype=torch.bool)
    starts[:, 9:] = torch.stack(dones_seen[:-1], 1)
    with torch.no_grad():
        actions, _ = student.act_sequence(seq, starts)
    torch.testing.assert_close(actions.transpose(0, 1), torch.stack(streamed), atol=1e-5, rtol=0)
    env.close()


def _rollout(runner: StudentRunner, steps: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """`steps` env steps through the algorithm (as rsl_rl's runner does); (acted, teacher) actions per step."""
    alg, env = runner.alg, runner.env
    obs = env.get_observations()
    out = []
    with torch.inference_mode():
        for _ in range(steps):
            actions = alg.act(obs)
            out.append((actions.clone(), alg.transition.privileged_actions.clone()))
            obs, rewards, dones, extras = env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
    return out


def test_dagger_acts_with_the_student_and_bc_with_the_teacher():
    dagger = _runner(n=4, history=4)
    for p in dagger.alg.student.encoder.parameters():
        p.data.normal_(0.0, 0.3)
    student_window = dagger.alg.student.act_window(torch.from_numpy(dagger.env.observation_history()))[0]
    steps = _rollout(dagger, 3)
    torch.testing.assert_close(steps[0][0], student_window.detach(), atol=1e-5, rtol=0)   # β = 0: the student
    assert all((acted - teacher).abs().max() > 1e-3 for acted, teacher in steps)
    dagger.env.close()
    bc = _runner(n=4, history=4, extra=("algorithm.mode=bc",))
    assert all(torch.equal(acted, teacher) for acted, teacher in _rollout(bc, 3))
    bc.env.close()


def test_distillation_loss_falls_on_a_fixed_batch():
    runner = _runner(n=6, history=8)
    for p in runner.alg.student.encoder.parameters():
        p.data.normal_(0.0, 0.3)
    _rollout(runner, runner.cfg["num_steps_per_env"])
    losses = []
    for _ in range(6):   # the storage keeps the rollout: update on the same batch again and again
        runner.alg.storage.step = runner.cfg["num_steps_per_env"]
        losses.append(runner.alg.update())
    assert losses[-1]["action"] < 0.7 * losses[0]["action"]
    assert losses[-1]["latent"] < 0.7 * losses[0]["latent"]
    runner.env.close()


def test_teacher_and_student_checkpoints_are_not_interchangeable(tmp_path):
    runner = _runner(n=2, history=4)
    runner.save(str(tmp_path / "student.pt"))
    with pytest.raises(CheckpointError, match="holds a 'student' model, expected a 'teacher' model"):
        runner.load_teacher(str(tmp_path / "student.pt"))
    with pytest.raises(CheckpointError, match="holds a 'teacher' model, expected a 'student' model"):
        runner.load(str(TEACHER))
    assert Checkpoint.load(tmp_path / "student.pt").kind == "student"
    runner.env.close()


def test_a_teacher_for_other_observations_is_refused_naming_both_sizes():
    cfg = load_student_config(CONFIG, ["env.num_envs=2", "env.num_threads=1", "model.history=4",
                                       "env.actions.type=joint_target"])   # o_t of 120, the teacher's is 124
    env = LeggedEnv(cfg.env)
    with pytest.raises(Exception, match=r"'policy' of size 124.*gives 120"):
        StudentRunner(env, cfg, None).load_teacher(str(TEACHER))
    env.close()


SMALL = ["env.num_envs=8", "env.num_threads=1", "num_steps_per_env=8", "save_interval=1", "model.history=8"]


def test_sigkill_during_student_training_loses_at_most_one_interval_and_resume_continues(tmp_path):
    run = tmp_path / "run"
    script = str(REPO_ROOT / "scripts" / "train_student.py")
    proc = subprocess.Popen([sys.executable, script, "--run-dir", str(run), *SMALL, "max_iterations=1000"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (run / "model_3.pt").exists():
            time.sleep(0.2)
        assert (run / "model_3.pt").exists(), "student training did not write checkpoints"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    last = latest_checkpoint(run)
    killed_at = Checkpoint.load(last).iteration
    (run / "model_99.pt.x1y2.tmp").write_bytes(b"half a checkpoint")
    resume = subprocess.run([sys.executable, script, "--resume", str(run), f"max_iterations={killed_at + 3}"],
                            capture_output=True, text=True, timeout=300)
    assert resume.returncode == 0, resume.stderr[-2000:]
    assert f"resumed from {last}" in resume.stdout
    assert not list(run.glob("*.tmp"))
    final = Checkpoint.load(latest_checkpoint(run))
    assert final.kind == "student" and final.iteration == killed_at + 2
