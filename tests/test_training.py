"""Teacher training plumbing: determinism, atomic checkpoints, SIGKILL + resume, bad checkpoints."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.learning.checkpoint import Checkpoint, CheckpointError, latest_checkpoint
from legged_lbc.config import load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.learning.policy import load_policy
from legged_lbc.learning.training import TeacherRunner, TrainConfig, train

SMALL = ["env.num_envs=16", "num_steps_per_env=8", "save_interval=1"]


def _cfg(*extra: str) -> TrainConfig:
    return load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml", SMALL + list(extra))


def test_same_seed_gives_identical_losses(tmp_path):
    runs = []
    for k in range(2):
        losses = []
        train(_cfg("max_iterations=3", "seed=7"), tmp_path / f"r{k}", on_iteration=lambda it, s: losses.append(s["losses"]))
        runs.append(losses)
    assert len(runs[0]) == 3 and runs[0] == runs[1]


def test_checkpoints_carry_their_wall_time_across_resumes_and_lineages(tmp_path):
    """train_wall_s sums a run's resumes; lineage_wall_s adds what a fine-tune started from."""
    train(_cfg("max_iterations=2"), tmp_path / "a")
    first = Checkpoint.load(tmp_path / "a" / "model_1.pt")
    assert first.train_wall_s > 0 and first.lineage_wall_s == pytest.approx(first.train_wall_s)
    train(_cfg("max_iterations=4"), tmp_path / "a", resume=True)
    resumed = Checkpoint.load(tmp_path / "a" / "model_3.pt")
    assert resumed.train_wall_s > first.train_wall_s
    assert resumed.lineage_wall_s == pytest.approx(resumed.train_wall_s)
    train(_cfg("max_iterations=1"), tmp_path / "b", init_from=tmp_path / "a" / "model_3.pt")
    tuned = Checkpoint.load(tmp_path / "b" / "model_0.pt")
    assert 0 < tuned.train_wall_s < resumed.train_wall_s
    assert tuned.lineage_wall_s == pytest.approx(resumed.lineage_wall_s + tuned.train_wall_s)


def test_sigkill_loses_at_most_one_interval_and_resume_continues(tmp_path):
    run = tmp_path / "run"
    cmd = [sys.executable, str(REPO_ROOT / "scripts" / "train_teacher.py"), "--run-dir", str(run), *SMALL,
           "max_iterations=1000"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (run / "model_3.pt").exists():
            time.sleep(0.2)
        assert (run / "model_3.pt").exists(), "training did not write checkpoints"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    last = latest_checkpoint(run)
    killed_at = Checkpoint.load(last).data["iter"]
    for ckpt in run.glob("model_*.pt"):   # a kill mid-write leaves at most a temporary, never half a checkpoint
        Checkpoint.load(ckpt).data
    (run / "model_9.pt.x1y2.tmp").write_bytes(b"half a checkpoint")   # as a kill during torch.save leaves it
    resume = subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "train_teacher.py"), "--resume", str(run),
                             f"max_iterations={killed_at + 3}"], capture_output=True, text=True, timeout=300)
    assert resume.returncode == 0, resume.stderr[-2000:]
    assert f"resumed from {last}" in resume.stdout
    assert not list(run.glob("*.tmp")), "the resume did not clear the interrupted write"
    assert Checkpoint.load(latest_checkpoint(run)).data["iter"] == killed_at + 2  # 0-based: last of killed_at+3 its


def test_bad_checkpoints_are_refused_with_a_reason(tmp_path):
    cfg = _cfg("max_iterations=1")
    train(cfg, tmp_path / "ok")
    good = latest_checkpoint(tmp_path / "ok")
    env = LeggedEnv(cfg.env)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_policy(tmp_path / "missing.pt", env)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:2000])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_policy(truncated, env)
    other = tmp_path / "other.pt"
    torch.save({"model": {"w": torch.zeros(3)}}, other)
    with pytest.raises(CheckpointError, match="not a legged_lbc policy checkpoint"):
        load_policy(other, env)
    data = Checkpoint.load(good).data
    data["infos"]["model_kind"] = "student"
    kind = tmp_path / "kind.pt"
    torch.save(data, kind)
    with pytest.raises(CheckpointError, match="holds a student, but this env has no student group"):
        load_policy(kind, env)
    with pytest.raises(CheckpointError, match="holds a 'student' model, expected a 'teacher'"):
        TeacherRunner(env, cfg, None).load(str(kind))
    env.close()
    joint_env = LeggedEnv(_cfg("env.actions.type=joint_target").env)  # policy obs 120 instead of 124
    with pytest.raises(CheckpointError, match=r"'policy' has size 120 in this config but 124"):
        load_policy(good, joint_env)
    joint_env.close()


def test_fine_tuning_starts_gently_from_a_trained_teacher(tmp_path):
    """init_from: the learning rate starts where a trained teacher's schedule settles (not 1e-3), features
    that were constant in the old run get identity normalization, and the statistics' memory is cut to one
    iteration of samples."""
    from legged_lbc.learning.training import FINETUNE_LEARNING_RATE

    cfg = load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml",
                      ["env.num_envs=2", "env.num_threads=1", "max_iterations=0"])
    runner = train(cfg, tmp_path / "ft", init_from=REPO_ROOT / "export/anymal_c/baselines/teacher_flat_pd.pt")
    assert runner.alg.learning_rate == FINETUNE_LEARNING_RATE
    norm = runner.alg.actor.obs_normalizer
    assert int(norm.count) == cfg.num_steps_per_env * 2
    shipped = torch.load(REPO_ROOT / "export/anymal_c/baselines/teacher_flat_pd.pt", weights_only=True)["actor_state_dict"]
    const = shipped["obs_normalizer._std"][0] < 1e-3
    assert const.sum() >= 10                                  # normals, thigh contacts, friction, push force
    assert torch.all(norm._std[0, const] == 1.0) and torch.all(norm._mean[0, const] == 0.0)
    assert torch.equal(norm._std[0, ~const], shipped["obs_normalizer._std"][0, ~const])


def test_torch_uses_one_thread_while_the_env_steps_and_all_cores_for_the_update(tmp_path, monkeypatch):
    from rsl_rl.algorithms import PPO

    from legged_lbc.sim.batched import default_num_threads
    from legged_lbc.learning.training import TeacherRunner

    seen = []
    ppo_update = PPO.update

    def update_recording(self):
        seen.append(("update", torch.get_num_threads()))
        return ppo_update(self)

    monkeypatch.setattr(PPO, "update", update_recording)
    cfg = _cfg()
    env = LeggedEnv(cfg.env)
    assert torch.get_num_threads() == 1          # policy inference between steps leaves the cores to physics
    runner = TeacherRunner(env, cfg, log_dir=None)
    step = env.step

    def step_recording(actions):
        seen.append(("step", torch.get_num_threads()))
        return step(actions)

    monkeypatch.setattr(env, "step", step_recording)
    runner.learn(2)
    env.close()
    assert [n for kind, n in seen if kind == "step"] == [1] * 16   # 2 iterations x 8 steps
    assert [n for kind, n in seen if kind == "update"] == [default_num_threads()] * 2
    assert torch.get_num_threads() == 1


def test_averaged_checkpoint_is_the_weight_mean_and_refuses_other_models(tmp_path):
    """scripts/average_checkpoints.py: float weights are the mean of the ingredients, counts and infos come from
    the last, the optimizer is dropped; a checkpoint of another model is refused with a reason."""
    sys.path.insert(0, str(REPO_ROOT / "scripts"))
    import average_checkpoints as script

    shipped = Checkpoint.load(REPO_ROOT / "export/anymal_c/teacher_rough.pt").data
    other = {**shipped, "actor_state_dict": {k: v + 1.0 if v.is_floating_point() else v + 7
                                             for k, v in shipped["actor_state_dict"].items()}}
    torch.save(shipped, tmp_path / "a.pt")
    torch.save(other, tmp_path / "b.pt")
    assert script.main([str(tmp_path / "a.pt"), str(tmp_path / "b.pt"), "--out", str(tmp_path / "soup.pt")]) == 0
    soup = Checkpoint.load(tmp_path / "soup.pt").data
    for k, v in shipped["actor_state_dict"].items():
        expected = v + 0.5 if v.is_floating_point() else v + 7
        assert torch.allclose(soup["actor_state_dict"][k], expected), k
    assert soup["infos"]["averaged_from"] == [str(tmp_path / "a.pt"), str(tmp_path / "b.pt")]
    assert "optimizer_state_dict" not in soup
    torch.save({**shipped, "actor_state_dict": {"mlp.0.weight": torch.zeros(3, 3)}}, tmp_path / "c.pt")
    with pytest.raises(SystemExit):
        script.main([str(tmp_path / "a.pt"), str(tmp_path / "c.pt"), "--out", str(tmp_path / "bad.pt")])
    with pytest.raises(CheckpointError, match="holds another model"):
        from legged_lbc.learning.soup import average_checkpoints
        average_checkpoints([tmp_path / "a.pt", tmp_path / "c.pt"])


def test_greedy_soup_keeps_only_checkpoints_that_raise_the_score(tmp_path):
    """The greedy soup takes a candidate only if the average with it scores higher: with the score "closeness of
    the first weight to 1.0", from a start at 0 it keeps +2 (average 1.0) and then skips +1 and -5."""
    from legged_lbc.learning.soup import greedy_soup

    shipped = Checkpoint.load(REPO_ROOT / "export/anymal_c/teacher_rough.pt").data
    key = next(k for k, v in shipped["actor_state_dict"].items() if v.is_floating_point())
    paths = []
    for name, value in (("start", 0.0), ("plus2", 2.0), ("plus1", 1.0), ("minus5", -5.0)):
        actor = dict(shipped["actor_state_dict"])
        actor[key] = torch.full_like(actor[key], value)
        torch.save({**shipped, "actor_state_dict": actor}, tmp_path / f"{name}.pt")
        paths.append(tmp_path / f"{name}.pt")

    def score(path):
        return -abs(float(Checkpoint.load(path).data["actor_state_dict"][key].mean()) - 1.0)
    seen = []
    kept, best = greedy_soup(paths, score, on_step=lambda p, s, k: seen.append((p, k)))
    assert kept == [str(paths[0]), str(paths[1])] and best == pytest.approx(0.0)
    assert [k for _, k in seen] == [True, False, False]


def test_greedy_score_mixes_randomized_and_nominal_evaluations(monkeypatch, capsys):
    """average_checkpoints.py's greedy score: the mean success over --greedy-terrain (training randomization) and
    --greedy-nominal-terrain (nominal dynamics) evaluations, each run with its own setting."""
    import types

    import legged_lbc.eval.evaluation as evaluation
    sys.path.insert(0, str(REPO_ROOT / "scripts"))
    import average_checkpoints as script

    calls = []

    def fake(path, cfg, episodes, seconds, seed, terrain=None, nominal=False):
        calls.append((terrain, nominal, episodes, seed))
        return types.SimpleNamespace(success_rate=0.9 if nominal else 0.5)
    monkeypatch.setattr(evaluation, "evaluate_checkpoint", fake)
    score = script._success_score([("hills", False), ("flat", False), ("hills", True)], 8, 1.0, 7)
    assert score(REPO_ROOT / "export/anymal_c/teacher_rough.pt") == pytest.approx((0.5 + 0.5 + 0.9) / 3)
    assert calls == [("hills", False, 8, 7), ("flat", False, 8, 7), ("hills", True, 8, 7)]
    assert "hills (nominal) 0.900" in capsys.readouterr().out


def test_a_run_with_soup_last_ends_with_the_average_of_its_last_checkpoints(tmp_path):
    """`soup_last: 2`: when the run ends, soup.pt in the run folder is the weight mean of its last two checkpoints
    (and resumable checkpoints are still model_<iteration>.pt only); soup_last 1 is refused with one line."""
    from legged_lbc.config import ConfigError
    from legged_lbc.learning.soup import SOUP

    run = tmp_path / "run"
    train(_cfg("max_iterations=3", "soup_last=2"), run)
    soup, a, b = (Checkpoint.load(run / n).data for n in (SOUP, "model_1.pt", "model_2.pt"))
    assert soup["infos"]["averaged_from"] == [str(run / "model_1.pt"), str(run / "model_2.pt")]
    moved = [k for k, v in a["actor_state_dict"].items() if v.is_floating_point() and not torch.equal(v, b["actor_state_dict"][k])]
    assert moved, "the two checkpoints are identical: the test cannot tell an average from a copy"
    for k in moved:
        assert torch.allclose(soup["actor_state_dict"][k], (a["actor_state_dict"][k] + b["actor_state_dict"][k]) / 2)
    assert latest_checkpoint(run).name == "model_2.pt"
    with pytest.raises(ConfigError, match="soup_last must be 0"):
        _cfg("soup_last=1")
