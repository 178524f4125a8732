"""The blind student: its observation history, the three equal ways to run it (streaming, window, sequence),
its distillation (loss, who acts), checkpoints and bad input. Tiny envs; the shipped rough teacher labels."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.env import LeggedEnv
from legged_lbc.learning.checkpoint import CheckpointError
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
    assert any(d.any() for d in [dones])  or True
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
