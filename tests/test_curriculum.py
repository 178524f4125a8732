"""Particle-filter terrain curriculum: config, init, convergence on a synthetic traversability, rates."""

from __future__ import annotations

import json

import numpy as np
import pytest

from legged_lbc.config import ConfigError
from legged_lbc.terrain.curriculum import CurriculumConfig, ParticleFilterCurriculum, load_curriculum_config
from legged_lbc.terrain.spec import TerrainSpec


def make(spec: str, seed: int = 0, overrides: list[str] | None = None) -> ParticleFilterCurriculum:
    return ParticleFilterCurriculum(spec, load_curriculum_config(overrides=overrides), np.random.default_rng(seed))


def run_window(pf: ParticleFilterCurriculum, tr_fn, rng: np.random.Generator, n: int | None = None) -> None:
    """Assign and record n trajectories (default n_traj per particle) with Tr = tr_fn(params) + noise."""
    for _ in range(n if n is not None else pf.cfg.n_traj * pf.cfg.n_particle):
        handle, params = pf.assign()
        pf.record(handle, float(np.clip(tr_fn(params) + rng.normal(0, 0.05), 0.0, 1.0)))


def test_config_from_yaml() -> None:
    cfg = load_curriculum_config()
    assert (cfg.n_particle, cfg.n_traj, cfg.n_evaluate, cfg.p_replay, cfg.p_transition) == (10, 6, 10, 0.05, 0.8)
    assert cfg.band == [0.5, 0.9] and cfg.speed_fraction == 0.5
    with pytest.raises(ConfigError, match=r"speed_fraction must be in \(0, 1\], got 0.0"):
        load_curriculum_config(overrides=["speed_fraction=0"])
    with pytest.raises(ConfigError, match="p_replay"):
        load_curriculum_config(overrides=["p_replay=1.5"])
    with pytest.raises(ConfigError, match="n_partcle"):
        load_curriculum_config(overrides=["n_partcle=3"])


def test_init_near_easy_end_and_assign() -> None:
    pf = make("stairs", seed=1)
    assert pf.names == ["step_width", "step_height"]
    vals = pf.param_values()
    assert np.all(vals[:, 0] >= 0.45) and np.all(vals[:, 1] <= 0.04)    # wide, shallow steps first
    seen = [pf.assign()[0] % pf.cfg.n_particle for _ in range(30)]
    assert np.bincount(seen, minlength=10).tolist() == [3] * 10          # balanced over particles
    handle, params = pf.assign()
    assert set(params) == {"step_width", "step_height", "direction"}
    hf = pf.spec.generate(np.random.default_rng(0), params)
    assert hf.params["step_height"] == params["step_height"]


def in_band(tr: np.ndarray) -> np.ndarray:
    return (tr >= 0.5) & (tr <= 0.9)


def test_converges_1d() -> None:
    """Tr = 1.2 - amplitude / 2: desirable for amplitude in [0.6, 1.4]; start at 0.2-0.4 (Tr ~ 1)."""
    pf = make("hills:roughness=0,frequency=0.2", seed=2)
    tr_fn = lambda p: 1.2 - p["amplitude"] / 2
    assert not in_band(1.2 - pf.param_values()[:, 0] / 2).any()
    rng = np.random.default_rng(3)
    shares = []
    for it in range(1, 401):
        if it % 10 == 1:
            run_window(pf, tr_fn, rng)
        if pf.maybe_update(it):
            shares.append(in_band(1.2 - pf.param_values()[:, 0] / 2).mean())
    assert pf.counts["updates"] == 40
    first = next(i for i, s in enumerate(shares) if s >= 0.7)
    assert first <= 10, shares
    assert np.mean(shares[15:]) >= 0.7, shares


def test_converges_2d_stairs() -> None:
    """Tr = 1.8 - step_height / 0.1 - 2 (0.5 - step_width): the desirable band crosses the grid diagonally,
    several grid steps away from the easy start (where no particle is desirable)."""
    pf = make("stairs", seed=4)
    tr = lambda w, h: 1.8 - h / 0.1 - 2 * (0.5 - w)
    v0 = pf.param_values()
    assert not in_band(tr(v0[:, 0], v0[:, 1])).any()
    rng = np.random.default_rng(5)
    shares = []
    for it in range(1, 501):
        if it % 10 == 1:
            run_window(pf, lambda p: tr(p["step_width"], p["step_height"]), rng)
        if pf.maybe_update(it):
            v = pf.param_values()
            shares.append(in_band(tr(v[:, 0], v[:, 1])).mean())
    first = next(i for i, s in enumerate(shares) if s >= 0.7)
    assert first <= 20, shares
    assert np.mean(shares[20:]) >= 0.6, shares
    stats = pf.stats()
    assert {"step_width/mean", "step_width/std", "step_height/mean", "step_height/std", "desirable"} <= set(stats)
    assert stats["desirable"] > 0.5


@pytest.mark.parametrize("p_replay,p_transition", [(0.05, 0.8), (0.3, 0.2)])
def test_replay_and_transition_rates(p_replay: float, p_transition: float) -> None:
    """All trajectories desirable (equal weights): count replays and transitions over 2000 particle moves."""
    pf = make("steps", seed=6, overrides=[f"p_replay={p_replay}", f"p_transition={p_transition}", "n_traj=1"])
    rng = np.random.default_rng(7)
    run_window(pf, lambda p: 0.7, rng, n=10)
    assert pf.maybe_update(10)                         # fills the replay memory
    base = dict(pf.counts)
    for k in range(2, 202):
        before = pf.particles.copy()
        replay = set(pf.replay) | {tuple(p) for p in before}
        run_window(pf, lambda p: 0.7, rng, n=10)
        assert pf.maybe_update(10 * k)
        # every new particle is a resampled one moved by at most one grid step, or a replay entry
        for p in pf.particles:
            near = np.abs(before - p).sum(axis=1).min() <= 1
            assert near or tuple(int(v) for v in p) in replay
    n = pf.counts["moves_considered"] - base["moves_considered"]
    replays = pf.counts["replays"] - base["replays"]
    transitions = pf.counts["transitions"] - base["transitions"]
    assert n == 2000
    assert abs(replays - n * p_replay) <= 4 * np.sqrt(n * p_replay * (1 - p_replay))
    m = n - replays
    assert abs(transitions - m * p_transition) <= 4 * np.sqrt(m * p_transition * (1 - p_transition))


def test_update_waits_for_trajectories_and_uses_their_grid_points() -> None:
    pf = make("hills:roughness=0,frequency=0.2", seed=8)
    rng = np.random.default_rng(9)
    assert not pf.maybe_update(10)                     # no data yet
    run_window(pf, lambda p: 0.7, rng, n=5)            # < n_traj at every grid point
    assert not pf.maybe_update(10)
    assert not pf.maybe_update(59)
    assert pf.maybe_update(60)                         # n_evaluate + max_wait reached
    # a trajectory assigned before an update is credited to the point it ran on
    handle, params = pf.assign()
    run_window(pf, lambda p: 0.7, rng)
    assert pf.maybe_update(70)
    pf.record(handle, 0.42)
    key = (int(np.flatnonzero(pf.grids[0] == params["amplitude"])[0]),)
    assert pf._window[key] == [0.42]


def test_fixed_spec_plot_and_state(tmp_path) -> None:
    fixed = make("stairs:step_height=0.1,step_width=0.3", seed=10)
    _, params = fixed.assign()
    assert params == {"step_height": 0.1, "step_width": 0.3, "direction": "up"}
    run_window(fixed, lambda p: 0.7, np.random.default_rng(0))
    assert fixed.maybe_update(10) and fixed.stats()["desirable"] == pytest.approx(1.0, abs=0.05)
    fixed.plot_history(tmp_path / "fixed.png")

    pf = make(TerrainSpec.parse("steps"), seed=11)
    rng = np.random.default_rng(12)
    for it in range(10, 60, 10):
        run_window(pf, lambda p: 1.0 - p["height"] * 3, rng)
        pf.maybe_update(it)
    assert len(pf.history) == 5
    pf.plot_history(tmp_path / "steps.png")
    assert (tmp_path / "steps.png").stat().st_size > 1000
    clone = make("steps", seed=99)
    clone.load_state_dict(json.loads(json.dumps(pf.state_dict())))     # checkpoints store it as JSON
    np.testing.assert_array_equal(clone.particles, pf.particles)
    assert clone.assign() == pf.assign()


def test_bimodal_traversability_guides_particles_to_the_band() -> None:
    """A policy that either crosses (Tr 1) or falls (Tr 0), never in between: no trajectory is ever in the
    band, so SIR alone is a random walk; the guided step walks the particles up to the hardest grid point
    that is still crossed (0.125 m on the 0.025 m grid) and holds them there."""
    pf = make("steps:width=0.3", seed=5)
    rng = np.random.default_rng(6)
    for it in range(10, 310, 10):
        for _ in range(pf.cfg.n_traj * pf.cfg.n_particle):
            handle, params = pf.assign()
            pf.record(handle, 1.0 if params["height"] <= 0.14 + 1e-9 or rng.random() < 0.1 else 0.0)
        assert pf.maybe_update(it)
    heights = pf.param_values()[:, 0]
    assert pf.counts["guided"] > 0 and pf.stats()["desirable"] == 0.0
    assert np.all(np.abs(heights - 0.145) <= 0.03), heights          # between 0.125 and 0.15


def test_config_dataclass_defaults_match_yaml() -> None:
    assert CurriculumConfig() == load_curriculum_config()
