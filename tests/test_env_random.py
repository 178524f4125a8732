"""Random streams keyed by the global env index (`mdp/env_random.py`): K ranks of N envs see what one process
with K × N envs sees — draws, initial states, tiles, randomization, latency, noise, pushes, commands, resets and
terrain types — and the draws have the distributions they claim."""

from __future__ import annotations

import numpy as np
import torch

from legged_lbc.config import load_config
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.mdp.env_random import EnvRandom, global_env_offset
from legged_lbc.mdp.terrain_stage import TerrainStage
from legged_lbc.terrain import CurriculumConfig

N = 3   # envs per "rank"


def test_split_streams_draw_what_the_whole_draws():
    whole, low, high = EnvRandom(7, 1, 2 * N), EnvRandom(7, 1, N, offset=0), EnvRandom(7, 1, N, offset=N)
    for _ in range(3):   # all envs, then subsets (a reset of some envs on each side), then a bool mask
        a = whole.uniform(None, -1.0, 1.0, (4,))
        assert np.array_equal(a, np.concatenate([low.uniform(None, -1.0, 1.0, (4,)), high.uniform(None, -1.0, 1.0, (4,))]))
    ids = np.array([1, N + 2])
    a = whole.normal(ids, 0.5, 2.0, (2, 3))
    assert np.array_equal(a, np.concatenate([low.normal(ids[:1], 0.5, 2.0, (2, 3)), high.normal(ids[1:] - N, 0.5, 2.0, (2, 3))]))
    mask = np.zeros(2 * N, dtype=bool)
    mask[[0, N]] = True
    assert np.array_equal(whole.integers(mask, 0, 5), np.concatenate([low.integers(mask[:N], 0, 5), high.integers(mask[N:], 0, 5)]))
    # other envs' draws did not move env 1's stream: its next number is the same either way
    assert np.array_equal(whole.random(np.array([2])), low.random(np.array([2])))
    assert not np.array_equal(EnvRandom(7, 2, 2 * N).random(None), EnvRandom(7, 1, 2 * N).random(None))   # streams
    assert not np.array_equal(EnvRandom(8, 1, 2 * N).random(None), EnvRandom(7, 1, 2 * N).random(None))   # seeds


def test_draws_have_their_distributions():
    rng = EnvRandom(0, 0, 2000)
    u = rng.uniform(None, 2.0, 5.0, (50,))
    assert u.min() >= 2.0 and u.max() < 5.0 and abs(u.mean() - 3.5) < 0.01 and abs(u.std() - 3 / 12 ** 0.5) < 0.01
    z = rng.normal(None, 1.0, 2.0, (50,))
    assert abs(z.mean() - 1.0) < 0.02 and abs(z.std() - 2.0) < 0.02
    k = rng.integers(None, 3, 8, (50,))
    assert set(np.unique(k)) == set(range(3, 8)) and np.abs(np.bincount(k.ravel() - 3) / k.size - 0.2).max() < 0.005
    a, b = rng.random(None), rng.random(None)                  # successive draws and neighbouring envs: uncorrelated
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.1 and abs(np.corrcoef(a[:-1], a[1:])[0, 1]) < 0.1


def _cfg(num_envs: int) -> EnvConfig:
    return load_config(EnvConfig, None, [
        f"num_envs={num_envs}", "seed=5", "num_threads=1", "terrain=hills", "episode_length_s=0.4",
        "randomization.friction.enabled=true", "randomization.added_mass_kg=[-1.0,2.0]",
        "randomization.motor_strength=[0.9,1.1]", "randomization.joint_pos_offset_rad=0.02",
        "randomization.push.enabled=true", "randomization.push.interval_s=[0.1,0.3]",
        "randomization.push.duration_s=[0.05,0.2]", "randomization.observation_noise.enabled=true",
        "latency.action_steps=[0,6]", "latency.observation_steps=[0,3]", "commands.resample_time_s=[0.1,0.3]",
        "actions.ftg.initial_phase=random"])


def _rollout(envs: list[LeggedEnv], steps: int) -> list[dict[str, np.ndarray]]:
    """Per step: observations, rewards and dones of all envs, concatenated over `envs` in order."""
    out = []
    for t in range(steps):
        rows = []
        for env in envs:
            action = torch.full((env.num_envs, env.num_actions), 0.05 * np.sin(t))
            obs, rew, done, _ = env.step(action)
            rows.append({"policy": obs["policy"].numpy(), "privileged": obs["privileged"].numpy(), "reward": rew.numpy(),
                         "done": done.numpy(), "commands": env.commands.commands.copy(),
                         "delay": env.action_delay.delay.copy(), "force": env.external_force.copy()})
        out.append({k: np.concatenate([r[k] for r in rows]) for k in rows[0]})
    return out


def test_two_ranks_of_envs_see_what_one_process_with_all_of_them_sees():
    whole = LeggedEnv(_cfg(2 * N))
    with global_env_offset(0):
        low = LeggedEnv(_cfg(N))
    with global_env_offset(N):
        high = LeggedEnv(_cfg(N))
    try:
        assert np.array_equal(whole.terrain_stage.query.heights, np.concatenate(
            [low.terrain_stage.query.heights, high.terrain_stage.query.heights]))
        assert np.array_equal(whole.randomizer.friction, np.concatenate([low.randomizer.friction, high.randomizer.friction]))
        split, joined = _rollout([low, high], 40), _rollout([whole], 40)
        assert sum(int(s["done"].sum()) for s in joined) >= 2 * N     # resets happened inside the rollout
        assert any(np.abs(s["force"]).sum() > 0 for s in joined)      # and pushes
        for s, j in zip(split, joined):
            for key in j:
                assert np.array_equal(s[key], j[key]), key
    finally:
        for env in (whole, low, high):
            env.close()


def test_terrain_types_follow_the_global_env_index():
    text = "curriculum:hills,stairs:direction=up,steps"
    whole = TerrainStage(text, 2 * N + 1, 0, CurriculumConfig(), edge_margin=0.5)
    with global_env_offset(N):
        high = TerrainStage(text, N + 1, 0, CurriculumConfig(), edge_margin=0.5)
    assert np.array_equal(whole.type_of_env[N:], high.type_of_env)
    assert np.array_equal(whole.directional[N:], high.directional)
