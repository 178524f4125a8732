"""Particle-filter terrain curriculum (Lee et al. 2020; docs/design.md §4.3), one filter per terrain type.

Particles are points on the discretised grid of the spec's free numeric parameters (index 0 = easy end).
Envs draw a particle at reset (`assign`), the caller reports each finished trajectory's traversability
(`record`), and every `n_evaluate` iterations (`maybe_update`) particles are weighted by the share of
trajectories at their grid point with Tr in the desirable band, resampled (SIR, systematic), appended to a
replay memory, then each is replaced from the replay memory with p_replay, else moved to an adjacent grid
value with p_transition. Measurements are keyed by grid point, so a trajectory that started before an
update still counts for the parameters it actually ran on.

One addition to the paper's filter: when no particle of a type has a trajectory in the band (all weights 0,
e.g. a policy that either crosses a terrain, Tr ~ 1, or falls, Tr = 0), plain SIR degenerates to a random
walk. Then each particle whose mean Tr is above the band steps one grid cell harder and each below it one
cell easier (counted as `guided`); particles whose mean is inside the band move as usual.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from legged_lbc.config import ConfigError, load_config
from legged_lbc.terrain.spec import TERRAINS_DIR, TerrainSpec


@dataclass
class CurriculumConfig:
    """Hyper-parameters (terrains/curriculum.yaml)."""

    n_particle: int = 10
    n_traj: int = 6                       # trajectories per particle wanted before an update
    n_evaluate: int = 10                  # iterations between updates
    p_replay: float = 0.05
    p_transition: float = 0.8
    band: list[float] = field(default_factory=lambda: [0.5, 0.9])
    init: Literal["easy", "uniform"] = "easy"
    init_spread: int = 1                  # init 'easy': indices 0..init_spread per dimension
    replay_size: int = 1000
    max_wait: int = 50                    # extra iterations an update may wait for n_traj per particle
    velocity_threshold: float = 0.2       # m/s, used by the caller's traversability
    directional_velocity_threshold: float | None = None  # m/s, the threshold on directional types (stairs); None: as above
    speed_fraction: float = 0.5           # a threshold is capped at this fraction of the commanded speed
    velocity_window_s: float = 1.0        # s, averaging window of the base velocity for the traversability

    def validate(self) -> None:
        if self.n_particle < 1 or self.n_traj < 1 or self.n_evaluate < 1:
            raise ConfigError("curriculum: n_particle, n_traj and n_evaluate must be >= 1")
        for key in ("p_replay", "p_transition"):
            if not 0.0 <= getattr(self, key) <= 1.0:
                raise ConfigError(f"curriculum: {key} must be in [0, 1], got {getattr(self, key)}")
        if len(self.band) != 2 or not 0.0 <= self.band[0] <= self.band[1] <= 1.0:
            raise ConfigError(f"curriculum: band must be [lo, hi] within [0, 1], got {self.band}")
        if not 0.0 < self.speed_fraction <= 1.0:
            raise ConfigError(f"curriculum: speed_fraction must be in (0, 1], got {self.speed_fraction}")


def load_curriculum_config(path: str | Path | None = None, overrides: list[str] | None = None) -> CurriculumConfig:
    """Load terrains/curriculum.yaml (or `path`) with `key=value` overrides."""
    return load_config(CurriculumConfig, path if path is not None else TERRAINS_DIR / "curriculum.yaml", overrides)


class ParticleFilterCurriculum:
    """SIR particle filter over one terrain spec's free parameters."""

    def __init__(self, type_spec: TerrainSpec | str, cfg: CurriculumConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.spec = TerrainSpec.parse(type_spec) if isinstance(type_spec, str) else type_spec
        self.cfg = cfg if cfg is not None else load_curriculum_config()
        self.rng = rng if rng is not None else np.random.default_rng()
        self.names: list[str] = self.spec.free_params
        self.grids: list[np.ndarray] = [self.spec.type.params[n].grid_values() for n in self.names]
        self.sizes = np.array([len(g) for g in self.grids], dtype=np.int64)
        P, D = self.cfg.n_particle, len(self.names)
        if self.cfg.init == "easy":
            high = np.minimum(self.cfg.init_spread + 1, self.sizes)
        else:
            high = self.sizes
        self.particles = self.rng.integers(0, np.broadcast_to(high, (P, D)), size=(P, D)) if D else np.zeros((P, 0), int)
        self.generation = 0
        self._generations: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict({0: self.particles.copy()})
        self._window: dict[tuple[int, ...], list[float]] = collections.defaultdict(list)
        self._assigned = np.zeros(P, dtype=np.int64)
        self._last_update = 0
        self.replay: collections.deque[tuple[int, ...]] = collections.deque(maxlen=self.cfg.replay_size)
        self.counts = {"updates": 0, "replays": 0, "transitions": 0, "guided": 0, "moves_considered": 0}
        self.history: list[dict[str, Any]] = []
        self._param_stats: dict[str, float] = {}
        self._param_stats_of: np.ndarray | None = None   # the particle array `_param_stats` was computed from
        self._last_stats: dict[str, float] = {"desirable": float("nan"), "traversability": float("nan"),
                                              "records": 0.0}

    # -- env side ---------------------------------------------------------------------------------------
    def values(self, index: np.ndarray | tuple[int, ...]) -> dict[str, float]:
        """Parameter values of a grid point (free parameters only)."""
        return {n: float(g[int(i)]) for n, g, i in zip(self.names, self.grids, index)}

    def assign(self) -> tuple[int, dict[str, Any]]:
        """Pick a particle for an env at reset (least used in this window, ties at random).

        Returns (particle_index, full generator params). particle_index is a handle for `record`:
        `particle_index % n_particle` is the particle slot, `// n_particle` the filter generation."""
        P = self.cfg.n_particle
        least = np.flatnonzero(self._assigned == self._assigned.min())
        slot = int(self.rng.choice(least))
        self._assigned[slot] += 1
        return self.generation * P + slot, self.spec.params(self.values(self.particles[slot]))

    def record(self, particle_index: int, traversability: float) -> None:
        """Record a finished trajectory's traversability for the grid point it ran on."""
        gen, slot = divmod(int(particle_index), self.cfg.n_particle)
        particles = self._generations.get(gen)
        if particles is None:        # older than the kept generations: drop
            return
        self._window[tuple(int(i) for i in particles[slot])].append(float(traversability))

    def take_window(self) -> dict[tuple[int, ...], list[float]]:
        """Hand over the trajectories recorded since the last call (a rank's share, merged on rank 0 by
        `add_window`; learning/distributed.py)."""
        window, self._window = dict(self._window), collections.defaultdict(list)
        return window

    def add_window(self, window: dict[tuple[int, ...], list[float]]) -> None:
        """Add trajectories recorded elsewhere (another rank's `take_window`)."""
        for point, values in window.items():
            self._window[tuple(int(i) for i in point)].extend(float(v) for v in values)

    # -- trainer side -----------------------------------------------------------------------------------
    def _weights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per particle: share of its trajectories with Tr in the band, trajectory count, mean Tr (nan: none)."""
        lo, hi = self.cfg.band
        counts = np.zeros(self.cfg.n_particle, dtype=np.int64)
        weights = np.full(self.cfg.n_particle, np.nan)
        mean_tr = np.full(self.cfg.n_particle, np.nan)
        for i, p in enumerate(self.particles):
            tr = np.asarray(self._window.get(tuple(int(v) for v in p), []))
            counts[i] = tr.size
            if tr.size:
                weights[i] = np.mean((tr >= lo) & (tr <= hi))
                mean_tr[i] = tr.mean()
        known = ~np.isnan(weights)
        weights[~known] = weights[known].mean() if known.any() else 0.0   # unmeasured particles: neutral
        return weights, counts, mean_tr

    def _neighbour(self, p: np.ndarray, direction: int = 0) -> np.ndarray | None:
        """A random adjacent grid point; `direction` +1 / -1 restricts the step to harder / easier."""
        steps = (-1, 1) if direction == 0 else (direction,)
        moves = [(d, s) for d in range(len(p)) for s in steps if 0 <= p[d] + s < self.sizes[d]]
        if not moves:
            return None
        d, s = moves[int(self.rng.integers(len(moves)))]
        q = p.copy()
        q[d] += s
        return q

    def maybe_update(self, iteration: int) -> bool:
        """Run the filter update if n_evaluate iterations have passed since the last one and every particle
        has n_traj trajectories (or max_wait more iterations have passed). Returns True if it updated."""
        waited = iteration - self._last_update
        if waited < self.cfg.n_evaluate or not self._window:
            return False
        weights, counts, mean_tr = self._weights()
        if counts.min() < self.cfg.n_traj and waited < self.cfg.n_evaluate + self.cfg.max_wait:
            return False
        all_tr = np.concatenate([np.asarray(v) for v in self._window.values()])
        lo, hi = self.cfg.band
        self._last_stats = {"desirable": float(np.mean((all_tr >= lo) & (all_tr <= hi))),
                            "traversability": float(all_tr.mean()), "records": float(all_tr.size),
                            "weight_mean": float(weights.mean())}
        self.history.append({"iteration": int(iteration), "values": self.param_values(), "weights": weights.copy(),
                             "counts": counts.copy()})
        P = self.cfg.n_particle
        guide = np.zeros(P, dtype=np.int64)
        if weights.sum() > 0:        # systematic resampling in proportion to the weights
            cum = np.cumsum(weights / weights.sum())
            idx = np.minimum(np.searchsorted(cum, (self.rng.random() + np.arange(P)) / P), P - 1)
            self.replay.extend(tuple(int(v) for v in self.particles[i]) for i in idx if weights[i] > 0)
        else:                        # nothing desirable: step towards the band (see module docstring)
            idx = np.arange(P)
            guide = np.where(mean_tr > hi, 1, np.where(mean_tr < lo, -1, 0))
        new = self.particles[idx].copy()
        for i in range(P):
            self.counts["moves_considered"] += 1
            if guide[i] != 0:
                q = self._neighbour(new[i], int(guide[i]))
                if q is not None:
                    new[i] = q
                    self.counts["guided"] += 1
            elif self.replay and self.rng.random() < self.cfg.p_replay:
                new[i] = self.replay[int(self.rng.integers(len(self.replay)))]
                self.counts["replays"] += 1
            elif self.rng.random() < self.cfg.p_transition:
                q = self._neighbour(new[i])
                if q is not None:
                    new[i] = q
                    self.counts["transitions"] += 1
        self.particles = new
        self.generation += 1
        self._generations[self.generation] = new.copy()
        while len(self._generations) > 1000:
            self._generations.popitem(last=False)
        self._window = collections.defaultdict(list)
        self._assigned[:] = 0
        self._last_update = iteration
        self.counts["updates"] += 1
        return True

    # -- logging ----------------------------------------------------------------------------------------
    def param_values(self) -> np.ndarray:
        """(n_particle, D) current particle parameter values."""
        return np.array([[g[int(i)] for g, i in zip(self.grids, p)] for p in self.particles], dtype=np.float64
                        ).reshape(self.cfg.n_particle, len(self.names))

    def stats(self) -> dict[str, float]:
        """Per-parameter particle mean/std, last update's desirable share, mean Tr, counters. The particle part
        is computed once per particle set (the env logs these on every step that ends an episode; the particles
        change only when an update or a restored state replaces `particles`)."""
        if self._param_stats_of is not self.particles:
            vals = self.param_values()
            self._param_stats = {}
            for j, n in enumerate(self.names):
                self._param_stats[f"{n}/mean"] = float(vals[:, j].mean())
                self._param_stats[f"{n}/std"] = float(vals[:, j].std())
            self._param_stats_of = self.particles
        out: dict[str, float] = dict(self._param_stats)
        out.update(self._last_stats)
        out.update({k: float(v) for k, v in self.counts.items()})
        out["replay_size"] = float(len(self.replay))
        return out

    def plot_history(self, path: str | Path) -> None:
        """PNG of particle parameter values over iterations (one panel per parameter)."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        n = max(1, len(self.names))
        fig, axes = plt.subplots(n, 1, figsize=(7, 2.4 * n), sharex=True, squeeze=False)
        its = np.array([h["iteration"] for h in self.history])
        for j, name in enumerate(self.names):
            ax = axes[j, 0]
            if len(its):
                vals = np.stack([h["values"][:, j] for h in self.history])          # (T, P)
                ax.scatter(np.repeat(its, vals.shape[1]), vals.ravel(), s=6, alpha=0.35, color="tab:blue")
                ax.plot(its, vals.mean(axis=1), color="tab:red", lw=1.5, label="mean")
            lo, hi = self.spec.type.params[name].range
            ax.set_ylim(lo - 0.05 * (hi - lo + 1e-9), hi + 0.05 * (hi - lo + 1e-9))
            ax.set_ylabel(name)
        if not self.names:
            axes[0, 0].text(0.5, 0.5, f"{self.spec}: no free parameters", ha="center", transform=axes[0, 0].transAxes)
        axes[0, 0].set_title(f"particle filter curriculum: {self.spec}")
        axes[-1, 0].set_xlabel("iteration")
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)

    def state_dict(self) -> dict[str, Any]:
        """Plain-Python state (lists, ints, floats; JSON-serialisable) for checkpoints."""
        return {"params": list(self.names), "particles": self.particles.tolist(), "generation": self.generation,
                "generations": [[g, p.tolist()] for g, p in self._generations.items()],
                "replay": [list(r) for r in self.replay], "last_update": int(self._last_update),
                "counts": dict(self.counts),
                "history": [{"iteration": h["iteration"], "values": h["values"].tolist(),
                             "weights": h["weights"].tolist(), "counts": h["counts"].tolist()} for h in self.history],
                "rng": self.rng.bit_generator.state}

    def fits(self, state: dict[str, Any]) -> bool:
        """Whether `state_dict()` output has this filter's free parameters (states saved before the parameter
        names were recorded are compared by their number of parameters)."""
        params = state.get("params")
        if params is not None:
            return list(params) == self.names
        return np.asarray(state["particles"]).reshape(self.cfg.n_particle, -1).shape[1] == len(self.names)

    def load_state_dict(self, state: dict[str, Any], keep_rng: bool = False) -> None:
        """Restore `state_dict()` output (e.g. on resume); the current window of measurements restarts.
        `keep_rng`: keep this filter's own random stream (another rank taking over rank 0's filter)."""
        if not self.fits(state):
            raise ValueError(f"curriculum state for '{self.spec}' has parameters {state.get('params')}, this filter "
                             f"{self.names}")
        particles = np.asarray(state["particles"], dtype=np.int64).reshape(self.cfg.n_particle, len(self.names))
        if (particles < 0).any() or (particles >= self.sizes).any():
            raise ValueError(f"curriculum state for '{self.spec}' does not fit its parameter grid {self.sizes.tolist()}")
        self.particles = particles
        self.generation = int(state["generation"])
        self._generations = collections.OrderedDict(
            (int(g), np.asarray(p, dtype=np.int64).reshape(particles.shape)) for g, p in state["generations"])
        self.replay = collections.deque((tuple(int(v) for v in r) for r in state["replay"]), maxlen=self.cfg.replay_size)
        self._last_update = int(state["last_update"])
        self.counts.update({k: int(v) for k, v in state["counts"].items()})
        self.history = [{"iteration": int(h["iteration"]), "values": np.asarray(h["values"], dtype=np.float64),
                         "weights": np.asarray(h["weights"], dtype=np.float64),
                         "counts": np.asarray(h["counts"], dtype=np.int64)} for h in state["history"]]
        if not keep_rng:
            self.rng.bit_generator.state = state["rng"]
        self._window = collections.defaultdict(list)
        self._assigned = np.zeros(self.cfg.n_particle, dtype=np.int64)

    def restart_at(self, iteration: int) -> None:
        """Continue in a run whose iteration count starts anew (fine-tuning from another run's checkpoint): the
        last update counts as done at `iteration`, and the history's iterations shift with it (earlier ones go
        negative). Without this the filter would wait until the new run reached the old run's iteration."""
        shift = iteration - self._last_update
        self._last_update = iteration
        for h in self.history:
            h["iteration"] += shift
