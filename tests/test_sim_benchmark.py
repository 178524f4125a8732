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


def test_more_processes_than_envs_is_refused(capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("script_benchmark", REPO_ROOT / "scripts" / "benchmark.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with pytest.raises(SystemExit) as exc:
        module.main(["sim", "--num-envs", "4", "--processes", "5"])
    assert exc.value.code == 2 and "--processes must be in 1..--num-envs (4), got 5" in capsys.readouterr().err
