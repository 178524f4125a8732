"""The student as an RL actor (issue #24): who sees what, a DAgger checkpoint as the actor's start, the critic's
warm-up before any actor update, the imitation weight's schedule, the frozen critic, evaluation of its
checkpoints, resume after SIGKILL, and bad input. Tiny envs and a tiny student (history 8)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import torch

from conftest import make_student_checkpoint
from legged_lbc import REPO_ROOT
from legged_lbc.learning.checkpoint import Checkpoint, CheckpointError, latest_checkpoint, save_checkpoint
from legged_lbc.learning.student_rl_training import StudentRLRunner, load_student_rl_config

TEACHER = REPO_ROOT / "export/anymal_c/teacher_rough.pt"
CONFIG = REPO_ROOT / "configs/student_rl.yaml"
SMALL = ["env.num_envs=4", "env.num_threads=1", "num_steps_per_env=8", "env.episode_length_s=0.3"]


@pytest.fixture(scope="module")
def student_ckpt(tmp_path_factory):
    return make_student_checkpoint(tmp_path_factory.mktemp("student"), history=8)


def _runner(student_ckpt, extra=(), log_dir=None, teacher=TEACHER) -> StudentRLRunner:
    from legged_lbc.env import LeggedEnv

    cfg = load_student_rl_config(CONFIG, [*SMALL, *extra], student=str(student_ckpt), teacher=str(teacher))
    runner = StudentRLRunner(LeggedEnv(cfg.env), cfg, log_dir)
    runner.load_teacher(str(teacher))
    runner.init_student(str(student_ckpt))
    return runner


def _close(runner: StudentRLRunner) -> None:
    runner.logger.bar.close()
    runner.env.close()


def _params(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in module.state_dict().items()}


def _changed(before: dict, module: torch.nn.Module) -> bool:
    return any(not torch.equal(before[k], v) for k, v in module.state_dict().items())


def test_the_critic_sees_privileged_observations_and_the_actor_never_does(student_ckpt):
    runner = _runner(student_ckpt)
    alg, env = runner.alg, runner.env
    assert alg.actor.obs_groups == ["student"] and alg.critic.obs_groups == ["critic"]
    obs = env.get_observations()
    other = obs.clone()
    n_pol = obs["policy"].shape[-1]
    assert obs["critic"].shape[-1] == n_pol + obs["privileged"].shape[-1]
    other["privileged"] = obs["privileged"] + 1.0
    other["critic"][:, n_pol:] += 1.0               # the critic group is policy + privileged: its privileged tail
    other["policy"] = obs["policy"] + 1.0          # the teacher's o_t (noise-free) is not the student's input either
    window = torch.from_numpy(env.observation_history())
    with torch.no_grad():
        acts = []
        for o in (obs, other):
            alg.actor.prime(window[:, :-1])
            acts.append(alg.actor(o))
        assert torch.equal(acts[0], acts[1])
        assert not torch.allclose(alg.critic(obs), alg.critic(other))
    _close(runner)


def test_a_dagger_checkpoint_as_rl_actor_keeps_its_mean_and_its_rl_checkpoint_evaluates_and_exports_the_same(
        student_ckpt, tmp_path):
    from legged_lbc.deploy.export import load_torch_policy
    from legged_lbc.learning.policy import load_policy

    runner = _runner(student_ckpt, ["algorithm.init_std=0.3"])
    env, actor = runner.env, runner.alg.actor
    assert torch.allclose(actor.output_std, torch.full((env.num_actions,), 0.3))   # no std in the checkpoint: default
    with torch.no_grad():
        actor.distribution.log_std_param.fill_(-1.0)           # a learned std: must not reach evaluation or export
    runner.save(str(tmp_path / "rl.pt"))
    ckpt = Checkpoint.load(tmp_path / "rl.pt")
    assert ckpt.kind == "student" and "distribution.log_std_param" in ckpt.weights
    window = torch.from_numpy(env.observation_history())
    dagger, rl_eval = load_policy(student_ckpt, env), load_policy(tmp_path / "rl.pt", env)   # what evaluate.py runs
    with torch.inference_mode():
        actor.prime(window[:, :-1])
        mean = actor(env.get_observations())
        exported = load_torch_policy(tmp_path / "rl.pt").module(window)[0]   # export_onnx.py's graph
        ref = dagger.model.act_window(window)[0]
    assert torch.equal(rl_eval(env.get_observations()), dagger(env.get_observations()))
    assert torch.allclose(mean, ref, atol=1e-5) and torch.allclose(exported, ref, atol=1e-5)
    _close(runner)


def test_streaming_mean_matches_dagger_over_a_rollout_with_resets(student_ckpt):
    from legged_lbc.learning.policy import load_policy

    runner = _runner(student_ckpt)
    env, actor = runner.env, runner.alg.actor
    dagger = load_policy(student_ckpt, env)
    actor.reset()
    for _ in range(20):                                        # 0.3 s episodes: resets inside the rollout
        obs = env.get_observations()
        with torch.inference_mode():
            actor.reset(env.episode_length_buf == 0)
            mean = actor(obs)
        assert torch.equal(mean, dagger(obs))
        env.step(mean)
    _close(runner)


def test_critic_warms_up_before_the_actor_learns_and_the_imitation_weight_anneals(student_ckpt):
    runner = _runner(student_ckpt, ["algorithm.warmup_max_iterations=2", "algorithm.warmup_ev=2.0",
                                    "algorithm.imitation_weight=0.5", "algorithm.imitation_anneal_iterations=4"])
    alg = runner.alg
    actor0, critic0 = _params(alg.actor), _params(alg.critic)
    seen = []
    runner.logger.on_iteration = lambda it, s: seen.append(dict(s["losses"]))
    runner.learn(2)                                            # the warm-up: critic only
    assert [s["critic_warmup"] for s in seen] == [1.0, 1.0]
    assert all(s["critic_explained_variance"] == s["critic_explained_variance"] for s in seen)   # measured (not NaN)
    assert not _changed(actor0, alg.actor) and _changed(critic0, alg.critic)
    critic1 = _params(alg.critic)
    runner.learn(6)                                            # actor updates, critic frozen (and its normalizer)
    assert [s["critic_warmup"] for s in seen[2:]] == [0.0] * 6
    assert [s["imitation_weight"] for s in seen[2:]] == pytest.approx([0.5, 0.375, 0.25, 0.125, 0.0, 0.0])
    assert seen[2]["imitation"] > 0.0
    assert _changed(actor0, alg.actor) and not _changed(critic1, alg.critic)
    _close(runner)


def test_a_finetuned_critic_keeps_learning_after_the_warmup(student_ckpt):
    runner = _runner(student_ckpt, ["algorithm.warmup_max_iterations=0", "algorithm.critic_mode=finetune",
                                    "algorithm.lam=0.95"])
    critic0 = _params(runner.alg.critic)
    runner.learn(1)
    assert runner.alg.actor_updates == 1 and _changed(critic0, runner.alg.critic)
    _close(runner)


def test_a_teacher_without_a_critic_or_with_another_critic_size_is_refused(student_ckpt, tmp_path):
    data = Checkpoint.load(TEACHER).data
    save_checkpoint({k: v for k, v in data.items() if k != "critic_state_dict"}, tmp_path / "no_critic.pt")
    with pytest.raises(CheckpointError, match="carries no critic"):
        _runner(student_ckpt, teacher=tmp_path / "no_critic.pt")
    save_checkpoint(Checkpoint.load(TEACHER).with_infos(obs_dims={"policy": 124, "privileged": 79, "critic": 200}),
                    tmp_path / "other_critic.pt")
    with pytest.raises(CheckpointError, match="critic on observation group 'critic' of size 200, this env gives 203"):
        _runner(student_ckpt, teacher=tmp_path / "other_critic.pt")


@pytest.mark.parametrize("args, message", [(["--time-limit-min", "0"], "--time-limit-min (the wall-time budget)"),
                                           (["max_iterations=0"], "max_iterations (the iteration budget)")])
def test_a_budget_of_zero_is_refused_in_one_line(student_ckpt, args, message, capsys):
    sys.path.insert(0, str(REPO_ROOT / "scripts"))
    from train_student_rl import main

    with pytest.raises(SystemExit) as exc:
        main(["--student", str(student_ckpt), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and sum("error:" in line for line in err) == 1


def test_sigkill_during_student_rl_loses_at_most_one_interval_and_resume_continues(student_ckpt, tmp_path):
    run = tmp_path / "run"
    script = str(REPO_ROOT / "scripts" / "train_student_rl.py")
    small = [*SMALL, "save_interval=1", "algorithm.warmup_max_iterations=1", "algorithm.anchor_weight=1.0"]  # resumed too
    proc = subprocess.Popen([sys.executable, script, "--student", str(student_ckpt), "--run-dir", str(run), *small,
                             "max_iterations=1000"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (run / "model_3.pt").exists():
            time.sleep(0.2)
        assert (run / "model_3.pt").exists(), "student RL training did not write checkpoints"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    last = latest_checkpoint(run)
    killed = Checkpoint.load(last)
    (run / "model_99.pt.x1y2.tmp").write_bytes(b"half a checkpoint")
    resume = subprocess.run([sys.executable, script, "--resume", str(run), f"max_iterations={killed.iteration + 3}"],
                            capture_output=True, text=True, timeout=300)
    assert resume.returncode == 0, resume.stderr[-2000:]
    assert f"resumed from {last}" in resume.stdout
    assert not list(run.glob("*.tmp"))
    final = Checkpoint.load(latest_checkpoint(run))
    assert final.kind == "student" and final.iteration == killed.iteration + 2
    assert final.data["rl_state"]["warmed_up"] is True
    assert final.data["rl_state"]["actor_updates"] == killed.data["rl_state"]["actor_updates"] + 2


TARGET = REPO_ROOT / "configs/student_rl_target.yaml"


def test_the_target_world_critic_reads_only_the_students_history_and_there_is_no_teacher(student_ckpt):
    from legged_lbc.learning.target_world import EstimateRewardEnv

    cfg = load_student_rl_config(TARGET, [*SMALL, "env.actuator.type=pd", "algorithm.warmup_max_iterations=1"],
                                 student=str(student_ckpt))
    runner = StudentRLRunner(EstimateRewardEnv(cfg.env), cfg, None)
    runner.init_student(str(student_ckpt))
    alg, env = runner.alg, runner.env
    assert alg.teacher is None and alg.imitation_weight == 0.0 and "teacher" not in runner.checkpoint_infos()
    assert alg.critic.obs_groups == ["student"] and alg.sequence_critic
    assert torch.equal(alg.critic.encoder.input_proj.weight, alg.actor.encoder.input_proj.weight)
    obs = env.get_observations()
    other = obs.clone()
    for group in ("policy", "privileged", "critic"):
        other[group] = obs[group] + 1.0
    window = torch.from_numpy(env.observation_history())
    with torch.no_grad():
        values = []
        for o in (obs, other):
            alg.critic.prime(window[:, :-1])
            values.append(alg.critic(o))
    assert torch.equal(values[0], values[1])
    critic0 = _params(alg.critic)
    runner.learn(2)                                            # warm-up, then PPO with the critic learning
    assert alg.actor_updates == 1 and _changed(critic0, alg.critic)
    _close(runner)


def test_target_world_rewards_read_the_state_estimate(student_ckpt):
    from legged_lbc.env import LeggedEnv
    from legged_lbc.learning.target_world import EstimateRewardEnv

    def rewards(env_class, noise: bool) -> torch.Tensor:
        cfg = load_student_rl_config(TARGET, [*SMALL, "env.actuator.type=pd", "env.latency.observation_steps=[0,0]",
                                              f"env.randomization.observation_noise.enabled={str(noise).lower()}"],
                                     student=str(student_ckpt))
        env = env_class(cfg.env)
        out = torch.stack([env.step(torch.zeros(env.num_envs, env.num_actions))[1] for _ in range(5)])
        env.close()
        return out

    true = rewards(LeggedEnv, noise=False)
    assert torch.equal(rewards(EstimateRewardEnv, noise=False), true)   # no noise, no latency: the estimate is exact
    noisy_true, noisy_estimate = rewards(LeggedEnv, noise=True), rewards(EstimateRewardEnv, noise=True)
    assert not torch.equal(noisy_estimate, noisy_true)


def test_a_target_world_missing_joints_or_rewarding_contacts_is_refused(student_ckpt, tmp_path):
    from legged_lbc.config import ConfigError

    mjcf = tmp_path / "three_legs.xml"
    mjcf.write_text("<mujoco><worldbody><body name='base'><freejoint/><geom size='0.1'/>"
                    "<body name='leg'><joint name='LF_HAA'/><geom size='0.05'/></body></body></worldbody></mujoco>")
    with pytest.raises(ConfigError, match=r"target.mjcf: .* lacks the policy's joints \['LF_HFE'"):
        load_student_rl_config(TARGET, [*SMALL, f"target.mjcf={mjcf}"], student=str(student_ckpt))
    with pytest.raises(ConfigError, match=r"reward terms \['body_collision'\] need the terrain or contact forces"):
        load_student_rl_config(TARGET, [*SMALL, "env.rewards.weights.body_collision=-1.0"], student=str(student_ckpt))
    with pytest.raises(ConfigError, match="target.robot_time_s .* must be > 0"):
        load_student_rl_config(TARGET, [*SMALL, "target.robot_time_s=0"], student=str(student_ckpt))


def test_finetune_curve_evaluates_the_start_and_each_checkpoint_in_the_runs_world_against_robot_time(
        student_ckpt, tmp_path, capsys):
    import json

    from legged_lbc.eval.evaluation import evaluate_checkpoint
    from legged_lbc.eval.finetune_curve import finetune_curve
    from legged_lbc.learning.policy import checkpoint_train_config

    run = tmp_path / "run"
    small = [*SMALL, "env.actuator.type=pd", "save_interval=1", "algorithm.warmup_max_iterations=1",
             "target.robot_time_s=1.28"]   # 4 envs x 8 steps x 0.02 s = 0.64 s of robot time per iteration
    train = subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "train_student_rl.py"), "--config", str(TARGET),
                            "--student", str(student_ckpt), "--run-dir", str(run), *small],
                           capture_output=True, text=True, timeout=300)
    assert train.returncode == 0, train.stderr[-2000:]
    report = finetune_curve(run, seeds=(1, 2), episodes=2, seconds=1.0, progress=False)
    points = report["points"]
    assert [p["iteration"] for p in points] == [-1, 0, 1]
    assert [p["robot_time_s"] for p in points] == pytest.approx([0.0, 0.64, 1.28])
    env_cfg = checkpoint_train_config(run / "model_1.pt").env
    assert env_cfg.actuator.type == "pd"
    for point, path in zip(points, (student_ckpt, run / "model_0.pt", run / "model_1.pt")):
        for seed in (1, 2):   # each point is the policy evaluated in the run's world (flat, random commands, nominal)
            direct = evaluate_checkpoint(path, env_cfg, 2, 1.0, seed, "flat", nominal=True)
            assert point["seeds"][str(seed)]["mean_lin_vel_error"] == pytest.approx(direct.mean_lin_vel_error)
    # the script: a table, the JSON report; a run folder that is not a target-world fine-tune is refused in one line
    out = tmp_path / "curve.json"
    sys.path.insert(0, str(REPO_ROOT / "scripts"))
    from benchmark import main as bench

    assert bench(["finetune-curve", "--run-dir", str(run), "--seeds", "1", "--episodes", "2", "--seconds", "1",
                  "--json", str(out)]) == 0
    assert "| start | 0.00 |" in capsys.readouterr().out and len(json.loads(out.read_text())["points"]) == 3
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "config.yaml").write_text((run / "config.yaml").read_text().replace(
        "enabled: true\n  robot_time_s", "enabled: false\n  robot_time_s"))
    with pytest.raises(SystemExit):
        bench(["finetune-curve", "--run-dir", str(tmp_path / "plain")])
    assert "is not a target-world fine-tune" in capsys.readouterr().err


def test_the_anchor_term_holds_the_actor_near_the_frozen_start_student(student_ckpt):
    from legged_lbc.learning.target_world import EstimateRewardEnv

    def drift(weight: float) -> tuple[float, StudentRLRunner]:
        """Mean |mu - mu_start| over the envs' last windows after four iterations at `weight`."""
        import copy

        torch.manual_seed(0)
        cfg = load_student_rl_config(TARGET, [*SMALL, "env.actuator.type=pd", "algorithm.warmup_max_iterations=1",
                                              f"algorithm.anchor_weight={weight}", "algorithm.learning_rate=3e-3",
                                              "algorithm.schedule=fixed"], student=str(student_ckpt))
        runner = StudentRLRunner(EstimateRewardEnv(cfg.env), cfg, None)
        runner.init_student(str(student_ckpt))
        start = copy.deepcopy(runner.alg.actor)
        runner.learn(4)                                        # one warm-up, three actor updates
        window = torch.from_numpy(runner.env.observation_history())
        first = torch.zeros(window.shape[:2], dtype=torch.bool)
        with torch.no_grad():
            moved = float((runner.alg.actor.act_sequence(window, first)[0]
                           - start.act_sequence(window, first)[0]).abs().mean())
        _close(runner)
        return moved, runner

    free, plain = drift(0.0)
    held, anchored = drift(100.0)
    assert plain.alg.anchor is None and anchored.alg.anchor is not None
    anchor = anchored.alg.anchor
    assert not any(p.requires_grad for p in anchor.parameters())
    weights = Checkpoint.load(student_ckpt).weights   # the anchor is the start student, unchanged by the updates
    assert all(torch.equal(anchor.state_dict()[k], v) for k, v in weights.items())
    assert 0.0 < held < 0.5 * free, (held, free)   # the anchor halves the drift at least
