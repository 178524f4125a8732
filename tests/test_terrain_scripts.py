"""The terrain evaluation (success, progress, per-episode outcomes, nominal dynamics, heading hold) and the
scripts built on it: evaluate.py, play.py, plot_curriculum.py."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.config import load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.eval.evaluation import eval_env_config, evaluate, evaluate_checkpoint
from legged_lbc.learning.policy import checkpoint_train_config
from legged_lbc.terrain import CurriculumConfig
from legged_lbc.mdp.terrain_stage import TerrainStage
from legged_lbc.learning.training import TeacherRunner, TrainConfig


def test_evaluation_on_stairs_reports_success_rate():
    spec = "stairs:step_height=0.1,step_width=0.3"
    cfg = eval_env_config(EnvConfig(num_threads=1), 4, 1.5, 0, terrain=spec)
    env = LeggedEnv(cfg)
    res = evaluate(env, lambda obs: torch.zeros(env.num_envs, env.num_actions), 1.5, push=80.0)
    assert [t.params["direction"] for t in env.terrain_stage.tiles] == ["up", "down", "up", "down"]
    assert np.allclose(env.commands.commands[:, :2], [0.6, 0.0])     # ωz holds the stairs' heading
    assert res.mean_lin_vel_error > 0.1          # measured after the settle time: the steering is no new command
    d = res.as_dict()
    assert 0.0 <= d["success_rate"] <= 1.0 and d["terrain"].startswith("stairs") and "mean_progress_m" in d
    assert d["push_n"] == 80.0
    ep = res.per_episode                          # the outcome of each episode adds up to the rates
    assert all(len(v) == 4 for v in ep.values()) and "per_episode" not in d
    assert np.mean(ep["success"]) == res.success_rate
    assert np.mean([t is not None for t in ep["fall_time_s"]]) == res.fall_rate
    assert all(t is None or 0.0 < t <= 1.5 for t in ep["fall_time_s"])
    assert res.success_rate + res.fall_rate + res.slow_rate == pytest.approx(1.0)
    assert np.allclose(ep["min_foot_friction"], [t.friction for t in env.terrain_stage.tiles])   # no randomization
    env.close()


def test_nominal_evaluation_turns_the_randomization_off():
    """nominal=True: the same tiles as the randomized evaluation, each at its type's mean friction (0.7 on hills,
    0.3 on slippery hills) on every foot, the nominal base mass, no observation noise; the result says so."""
    rough = load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_rough.yaml").env
    rough.num_threads = 1
    for spec, mean in (("hills:amplitude=1.0", 0.7), ("slippery_hills:amplitude=1.0", 0.3)):
        envs = {}
        for nominal in (False, True):
            envs[nominal] = env = LeggedEnv(eval_env_config(rough, 6, 0.2, 3, terrain=spec, nominal=nominal))
            res = evaluate(env, lambda obs, e=env: torch.zeros(e.num_envs, e.num_actions), 0.2)
            assert res.as_dict().get("nominal") is (True if nominal else None)
        randomized, nominal = envs[False], envs[True]
        for a, b in zip(randomized.terrain_stage.tiles, nominal.terrain_stage.tiles):
            assert np.array_equal(a.heights, b.heights)        # friction is drawn after the heights
        assert np.allclose(nominal.friction, mean) and not np.allclose(randomized.friction, mean)
        assert np.std(randomized.friction) > 0.05
        base = nominal.robot.model.body(nominal.robot.cfg.base_body).id
        masses = {k: [m.body_mass[base] for m in e.sim.models] for k, e in envs.items()}
        assert np.allclose(masses[True], nominal.robot.model.body_mass[base])
        assert not np.allclose(masses[False], nominal.robot.model.body_mass[base])
        assert not nominal.cfg.randomization.observation_noise.enabled
        for env in envs.values():
            env.close()


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A untrained teacher checkpoint of the flat config (what the CLI loads)."""
    cfg = load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml", ["env.num_envs=2", "env.num_threads=1"])
    env = LeggedEnv(cfg.env)
    path = tmp_path_factory.mktemp("ckpt") / "model_0.pt"
    TeacherRunner(env, cfg, log_dir=None).save(str(path))
    env.close()
    return path


def _play_cli():
    import importlib.util

    spec = importlib.util.spec_from_file_location("play", REPO_ROOT / "scripts" / "play.py")
    play = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(play)
    return play


def _evaluate_cli():
    sys.path.insert(0, str(REPO_ROOT / "scripts"))
    import evaluate as cli
    return cli


def test_evaluate_cli_on_stairs(tiny_checkpoint, tmp_path, capsys):
    out = tmp_path / "m.json"
    rows = tmp_path / "episodes.csv"
    rc = _evaluate_cli().main(["--policy", str(tiny_checkpoint), "--terrain", "stairs:step_height=0.1,step_width=0.3",
                               "--episodes", "2", "--seconds", "0.5", "--json", str(out), "--per-episode", str(rows),
                               "env.num_threads=1"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert set(d) >= {"success_rate", "fall_rate", "mean_progress_m", "terrain", "slow_rate"}
    lines = rows.read_text().splitlines()
    assert lines[0] == "episode,success,fall_time_s,progress_m,min_foot_friction" and len(lines) == 3
    assert "nominal" not in d
    assert _evaluate_cli().main(["--policy", str(tiny_checkpoint), "--terrain", "stairs:step_height=0.1,step_width=0.3",
                                 "--episodes", "2", "--seconds", "0.5", "--json", str(out), "--per-episode", str(rows),
                                 "--nominal", "env.num_threads=1"]) == 0
    assert json.loads(out.read_text())["nominal"] is True
    assert [float(r.split(",")[-1]) for r in rows.read_text().splitlines()[1:]] == [0.7, 0.7]   # the tiles' mean


@pytest.mark.parametrize("terrain, message", [
    ("stairz", "unknown terrain type 'stairz'; valid types:"),
    ("stairs:step_height=0.5", "outside its range [0.02, 0.2]"),
    ("stairs:step_height", "is not key=value"),
    ("stairs:riser=0.1", "has no parameter 'riser'"),
    ("rough", "must be one terrain spec"),
])
def test_bad_terrain_strings_give_clear_cli_errors(terrain, message, capsys):
    with pytest.raises(SystemExit) as exc:
        _evaluate_cli().main(["--policy", "missing.pt", "--terrain", terrain])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_play_renders_the_terrain_tile(tmp_path):
    """play.py on stairs: the MP4 shows the heightfield (uploaded after the episode's tile was generated)."""
    import imageio.v2 as imageio

    play = _play_cli()
    video = tmp_path / "stairs.mp4"
    assert play.main(["--policy", str(REPO_ROOT / "export/anymal_c/teacher_flat.pt"), "--terrain",
                      "stairs:step_height=0.2,step_width=0.5", "--seconds", "0.3", "--video", str(video),
                      "--width", "160", "--height", "120"]) == 0
    frames = np.stack([f for f in imageio.get_reader(video)])   # list() trips on its len() of inf
    assert frames.shape[0] >= 10 and frames.shape[1:3] == (120, 160)
    assert frames.std() > 10          # not a blank image


def test_play_films_one_episode_of_an_evaluation(tmp_path, capsys):
    """play.py --episodes N --episode K films evaluation episode K: its outcome is that row of evaluate's
    per-episode record with the same seed (the same rollouts); K outside [0, N) is an error naming the range."""
    play = _play_cli()
    policy, terrain = REPO_ROOT / "export/anymal_c/teacher_rough.pt", "hills:amplitude=1.0,roughness=0.03,frequency=0.6"
    cfg = checkpoint_train_config(policy).env
    expected = evaluate_checkpoint(policy, cfg, 3, 0.6, 5, terrain=terrain).per_episode
    assert play.main(["--policy", str(policy), "--terrain", terrain, "--seconds", "0.6", "--seed", "5",
                      "--episodes", "3", "--episode", "1", "--video", str(tmp_path / "ep1.mp4"),
                      "--width", "96", "--height", "64"]) == 0
    filmed = json.loads(capsys.readouterr().out)["filmed_episode"]
    assert filmed == {name: values[1] for name, values in expected.items()}
    assert filmed["progress_m"] != expected["progress_m"][0]     # a different episode than the first
    with pytest.raises(SystemExit):
        play.main(["--policy", str(policy), "--episodes", "3", "--episode", "3", "--video", "unused.mp4"])
    assert "--episode must be in [0, --episodes) = [0, 3), got 3" in capsys.readouterr().err


def test_play_applies_env_overrides(capsys):
    """play.py takes env overrides like evaluate.py: an unknown key is an error that names it."""
    play = _play_cli()
    with pytest.raises(SystemExit):
        play.main(["--policy", str(REPO_ROOT / "export/anymal_c/teacher_flat.pt"), "--video", "unused.mp4",
                   "env.actions.ftg.no_such_key=0.2"])
    assert "unknown config key 'env.actions.ftg.no_such_key'" in capsys.readouterr().err


def test_plot_curriculum_uses_the_runs_specs(tmp_path):
    """A mix with a fixed parameter (`hills:frequency=0.6`): the plot script rebuilds each filter from the run's
    spec, so the saved particles (roughness, amplitude) fit."""
    sys.path.insert(0, str(REPO_ROOT / "scripts"))
    from plot_curriculum import main as plot_main

    terrain = "curriculum:hills:frequency=0.6,hills"
    stage = TerrainStage(terrain, 2, 0, CurriculumConfig(), edge_margin=0.5)
    torch.save({"actor_state_dict": {}, "infos": {"config": {"env": {"terrain": terrain}},
                                                  "curriculum": json.dumps(stage.state_dict())}}, tmp_path / "c.pt")
    assert plot_main(["--checkpoint", str(tmp_path / "c.pt"), "--out-dir", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["curriculum_hills0.png", "curriculum_hills1.png"]


def test_terrain_evaluation_holds_the_start_heading():
    """The terrain evaluation's straight-ahead command steers ωz back to the start heading on every terrain."""
    env = LeggedEnv(EnvConfig(num_envs=2, num_threads=1, terrain="hills:amplitude=0.2"))
    for hold in (True, False):
        seen = []
        result = evaluate(env, lambda o: torch.zeros(2, env.num_actions), 0.1, hold_heading=hold,
                          on_step=lambda e: seen.append(e.commands.steers.copy()))
        assert result.holds_heading == hold and all(s.all() == hold for s in seen)
    env.close()


def test_flat_evaluation_draws_every_yaw_rate_whatever_the_training_config():
    """Random-command evaluation is one protocol for every policy: a rough-config policy trained with heading
    commands (`commands.heading_prob` 0.5) is evaluated with every ωz drawn, as the sim-to-sim episodes are."""
    rough = load_config(TrainConfig, "configs/teacher_rough.yaml", ["env.num_threads=1"]).env
    assert rough.commands.heading_prob > 0
    cfg = eval_env_config(rough, 32, 0.1, 5, terrain="flat", nominal=True)
    assert cfg.commands.heading_prob == 0.0
    env = LeggedEnv(cfg)
    seen = []
    evaluate(env, lambda o: torch.zeros(env.num_envs, env.num_actions), 0.1,
             on_step=lambda e: seen.append((e.commands.steers.copy(), e.commands.commands[:, 2].copy())))
    assert not any(s.any() for s, _ in seen)
    assert np.abs(seen[-1][1]).max() > 0.5      # drawn over |ωz| <= 1, not a heading controller's small rates
    env.close()
