"""`benchmark.py sim` (legged_lbc/eval/sim_benchmark.py): the physics limit replays exactly the physics the env ran,
in one process and split over two lockstep processes; bad input is refused with one line."""

from __future__ import annotations

import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.eval.sim_benchmark import bench_sim

OPTS = {"num_envs": 4, "threads": 1, "terrain": "flat", "steps": 5, "rounds": 2, "warmup": 3, "policy": None,
        "config": str(REPO_ROOT / "configs" / "teacher_flat.yaml"), "overrides": ["env.episode_length_s=20"]}


@pytest.mark.parametrize("processes", [1, 2])
def test_the_limit_replays_the_physics_the_env_ran(processes):
    r = bench_sim({**OPTS, "processes": processes})
    assert r["processes"] == processes and r["num_envs"] == 4 and len(r["ratio_per_round"]) == 2
    assert r["replay_match_share"] == 1.0           # no resets in these rounds: every replay ends where the env did
    assert r["physics_limit_steps_per_s"] > r["env_steps_per_s"] > 0   # MuJoCo alone is faster than the env


def test_a_variant_is_timed_beside_the_base_and_replays_its_own_physics():
    """--variant: a second env with the override, rounds alternating; each replays its own physics exactly, and
    the speed-ups are the variant's figures over the base's."""
    r = bench_sim({**OPTS, "processes": 1, "variant": ["env.sim.body_condim=1", "env.sim.tolerance=1e-6"]})
    v = r["variant"]
    assert v["overrides"] == ["env.sim.body_condim=1", "env.sim.tolerance=1e-6"]
    assert (r["sim"]["body_condim"], r["sim"]["tolerance"]) == (3, 1e-8)
    assert (v["sim"]["body_condim"], v["sim"]["tolerance"]) == (1, 1e-6)
    assert len(r["ratio_per_round"]) == len(v["ratio_per_round"]) == 2
    assert r["replay_match_share"] == v["replay_match_share"] == 1.0
    assert r["variant_speedup"]["env_steps_per_s"] == pytest.approx(v["env_steps_per_s"] / r["env_steps_per_s"])


def test_more_processes_than_envs_is_refused(capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("script_benchmark", REPO_ROOT / "scripts" / "benchmark.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with pytest.raises(SystemExit) as exc:
        module.main(["sim", "--num-envs", "4", "--processes", "5"])
    assert exc.value.code == 2 and "--processes must be in 1..--num-envs (4), got 5" in capsys.readouterr().err
