"""Config loading: unknown keys name the nearest valid key, wrong types name the expected type."""

from __future__ import annotations

import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError, load_config
from legged_lbc.learning.training import TrainConfig

FLAT = REPO_ROOT / "configs" / "teacher_flat.yaml"


def test_default_config_loads_and_overrides_apply():
    cfg = load_config(TrainConfig, FLAT, ["env.num_envs=8", "env.commands.lin_vel_x=[-0.5,0.5]", "seed=3"])
    assert cfg.env.num_envs == 8 and cfg.env.commands.lin_vel_x == [-0.5, 0.5] and cfg.seed == 3


def test_mistyped_key_suggests_nearest():
    with pytest.raises(ConfigError, match=r"unknown config key 'env.num_env'.*did you mean 'num_envs'"):
        load_config(TrainConfig, FLAT, ["env.num_env=8"])
    with pytest.raises(ConfigError, match=r"unknown config key 'env.sim.timestpe'.*'timestep'"):
        load_config(TrainConfig, data={"env": {"sim": {"timestpe": 0.01}}})


def test_wrong_type_names_key_and_type():
    with pytest.raises(ConfigError, match=r"'env.num_envs': expected int"):
        load_config(TrainConfig, FLAT, ["env.num_envs=many"])
    with pytest.raises(ConfigError, match=r"'env.sim.timestep': expected float"):
        load_config(TrainConfig, FLAT, ["env.sim.timestep=fast"])


def test_unknown_reward_term_is_rejected():
    from legged_lbc.env_config import RewardConfig
    from legged_lbc.mdp.rewards import RewardTerms

    with pytest.raises(ConfigError, match=r"unknown reward term 'rewards.weights.lin_vel_trackin'.*lin_vel_tracking"):
        RewardTerms(RewardConfig(weights={"lin_vel_trackin": 1.0}), 0.02)


def test_bad_override_form():
    with pytest.raises(ConfigError, match="key.sub=value"):
        load_config(TrainConfig, FLAT, ["env.num_envs"])


def test_a_config_file_extends_its_base(tmp_path):
    """`base: OTHER.yaml` (relative to the file): the base is read first and the file's keys merged in,
    recursively; a missing base or a cycle is refused naming the file. The shipped robust teacher config is the
    rough config plus its own keys."""
    (tmp_path / "a.yaml").write_text("seed: 3\nenv:\n  num_envs: 8\n  decimation: 2\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\nenv:\n  num_envs: 16\n")
    cfg = load_config(TrainConfig, tmp_path / "b.yaml")
    assert (cfg.seed, cfg.env.num_envs, cfg.env.decimation) == (3, 16, 2)
    (tmp_path / "c.yaml").write_text("base: d.yaml\n")
    (tmp_path / "d.yaml").write_text("base: c.yaml\n")
    with pytest.raises(ConfigError, match="its base .*c.yaml' leads back to itself"):
        load_config(TrainConfig, tmp_path / "c.yaml")
    (tmp_path / "e.yaml").write_text("base: nowhere.yaml\n")
    with pytest.raises(ConfigError, match="its base .*nowhere.yaml' does not exist"):
        load_config(TrainConfig, tmp_path / "e.yaml")
    rough, robust = (load_config(TrainConfig, REPO_ROOT / "configs" / f"teacher_{n}.yaml") for n in ("rough", "robust"))
    assert robust.env.rewards == rough.env.rewards and robust.env.terrain == rough.env.terrain
    assert robust.env.latency.action_steps == [0, 4] and rough.env.latency.action_steps != [0, 4]
