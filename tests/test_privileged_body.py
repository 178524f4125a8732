"""The privileged body terms (`env.privileged_body`) and a trained teacher widened to them
(legged_lbc/learning/widen.py, scripts/widen_teacher.py)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.config import load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.learning.checkpoint import Checkpoint
from legged_lbc.learning.policy import load_policy
from legged_lbc.learning.training import TrainConfig, train
from legged_lbc.mdp.observation_terms import body_terms

RANDOMIZED = ["env.num_envs=8", "num_steps_per_env=8", "save_interval=1", "env.randomization.added_mass_kg=[-2.0,5.0]",
              "env.randomization.com_offset_m=[-0.03,0.03]", "env.randomization.motor_strength=[0.9,1.1]",
              "env.randomization.joint_pos_offset_rad=0.02"]


def _cfg(*extra: str) -> TrainConfig:
    cfg = load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml", RANDOMIZED + list(extra))
    cfg.env.seed = cfg.seed
    return cfg


def test_body_terms_show_the_episodes_draws_and_change_nothing_else():
    plain, body = LeggedEnv(_cfg().env), LeggedEnv(_cfg("env.privileged_body=true").env)
    n_old = plain.obs_layout.size("privileged")
    assert body.obs_layout.size("privileged") == n_old + sum(t.size for t in body_terms(12)) == n_old + 28
    r = body.randomizer
    actions = torch.zeros(8, plain.num_actions)
    for _ in range(5):
        a, b = plain.get_observations(), body.get_observations()
        assert torch.equal(a["policy"], b["policy"]) and torch.equal(a["privileged"], b["privileged"][:, :n_old])
        assert torch.equal(a["critic"], b["critic"][:, :a["critic"].shape[1]])
        got = {t.name: b["privileged"][:, body.obs_layout.slice("privileged", t.name)].numpy() for t in body_terms(12)}
        np.testing.assert_allclose(got["added_mass"][:, 0], r.added_mass * 0.1, rtol=1e-6)
        np.testing.assert_allclose(got["com_offset"], r.com_offset * 10.0, rtol=1e-6)
        np.testing.assert_allclose(got["motor_strength"], r.motor_scale, rtol=1e-6)
        np.testing.assert_allclose(got["encoder_offset"], r.q_offset * 10.0, rtol=1e-5)
        plain.step(actions)
        body.step(actions)
    assert np.ptp(r.added_mass) > 1.0 and np.ptp(r.motor_scale) > 0.05   # the draws vary across envs


def test_a_widened_teacher_acts_and_values_as_before_and_resumes(tmp_path):
    from scripts.widen_teacher import main as widen

    train(_cfg("max_iterations=2"), tmp_path / "a")
    src, out = tmp_path / "a" / "model_1.pt", tmp_path / "b" / "model_1.pt"
    assert widen([str(src), "--out", str(out)]) == 0
    old, new = Checkpoint.load(src), Checkpoint.load(out)
    assert new.config["env"]["privileged_body"] and new.obs_dims["privileged"] == old.obs_dims["privileged"] + 28
    for idx, s in new.data["optimizer_state_dict"]["state"].items():   # moments of the new inputs start at zero
        o = old.data["optimizer_state_dict"]["state"][idx]["exp_avg"]
        if s["exp_avg"].shape != o.shape:
            assert torch.equal(s["exp_avg"][:, :o.shape[1]], o) and not s["exp_avg"][:, o.shape[1]:].any()

    env_old = LeggedEnv(_cfg().env)
    env_new = LeggedEnv(_cfg("env.privileged_body=true").env)
    pol_old, pol_new = load_policy(src, env_old), load_policy(out, env_new)
    o_old, o_new = env_old.get_observations(), env_new.get_observations()
    torch.testing.assert_close(pol_new(o_new), pol_old(o_old), atol=1e-6, rtol=0)
    assert not torch.equal(o_new["privileged"][:, -28:], torch.zeros(8, 28))

    from legged_lbc.learning.training import TeacherRunner
    values = []
    for path, env in ((src, env_old), (out, env_new)):
        runner = TeacherRunner(env, _cfg(*(["env.privileged_body=true"] if env is env_new else [])), None)
        runner.load(str(path), load_cfg={"actor": True, "critic": True, "optimizer": True, "iteration": True})
        with torch.inference_mode():
            values.append(runner.alg.critic(env.get_observations()))
    torch.testing.assert_close(values[1], values[0], atol=1e-5, rtol=0)

    train(_cfg("max_iterations=3", "env.privileged_body=true"), tmp_path / "b", resume=True)
    assert Checkpoint.load(tmp_path / "b" / "model_2.pt").obs_dims["privileged"] == new.obs_dims["privileged"]


def test_widening_a_teacher_that_has_the_terms_is_refused(tmp_path, capsys):
    from scripts.widen_teacher import main as widen

    train(_cfg("max_iterations=1", "env.privileged_body=true"), tmp_path / "a")
    shutil.copy(tmp_path / "a" / "model_0.pt", tmp_path / "t.pt")
    with pytest.raises(SystemExit):
        widen([str(tmp_path / "t.pt"), "--out", str(tmp_path / "w.pt")])
    assert "already" in capsys.readouterr().err
