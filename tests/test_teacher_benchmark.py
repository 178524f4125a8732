"""`benchmark.py teacher` (legged_lbc/eval/teacher_benchmark.py) at toy scale: its JSON, evaluation kept off the
training clock, the confirmation that stops it, the plot, and the refusal of bad input."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from legged_lbc import REPO_ROOT
from legged_lbc.eval import teacher_benchmark as tb
from legged_lbc.eval.acceptance import ACCEPTANCE_ROWS

from conftest import script_main  # noqa: E402

TOY = ["env.num_envs=8", "num_steps_per_env=4", "env.num_threads=1"]


def stub_results(rows, success: float, holds: bool) -> list[dict]:
    """What `evaluate_rows` returns, every (row, protocol) check at one success rate, holding or not."""
    return [{"row": r.name, "protocol": p, "terrain": r.terrain, "threshold": t, "success_rate": success,
             "holds": holds, "metrics": {}} for r in rows for p, t in r.thresholds.items()]


def test_toy_rough_run_writes_json_and_plot(tmp_path):
    """The rough config, tiny: the time limit ends it at the first iteration, after one real evaluation of
    every acceptance check."""
    out_json, png = tmp_path / "t.json", tmp_path / "t.png"
    main = script_main("benchmark")
    assert main(["teacher", "--time-limit-h", "1e-6", "--eval-every", "1", "--episodes", "2", "--confirm-episodes",
                 "2", "--seconds", "0.5", "--json", str(out_json), "--plot", str(png), *TOY]) == 0
    r = json.loads(out_json.read_text())
    checks = [(row.name, p) for row in ACCEPTANCE_ROWS for p in row.thresholds]
    assert len(checks) == 9
    assert r["held"] is False and r["wall_s_to_accept"] is None and r["confirmations"] == []
    assert r["iterations"] == 1 and r["env_steps"] == 1 * 4 * 8
    (ev,) = r["evaluations"]
    assert [(x["row"], x["protocol"]) for x in ev["results"]] == checks
    assert all(0.0 <= x["success_rate"] <= 1.0 and x["metrics"]["episodes"] == 2 for x in ev["results"])
    assert ev["eval_s"] > 0 and r["eval_s_total"] == pytest.approx(ev["eval_s"])
    assert r["train_wall_s"] == pytest.approx(r["wall_s"] - r["eval_s_total"])
    assert r["cpu"] and r["env_steps_per_s"] > 0 and r["init_from"].endswith("teacher_flat.pt")
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_confirmed_rows_stop_the_run_with_evaluation_off_the_clock(tmp_path, monkeypatch):
    """With the checks stubbed (0.4 s each, failing at the first evaluation, holding after): it stops at the
    second evaluation once the confirmation holds, reports that iteration's training time and env steps, and
    the evaluations' time is not on the training clock."""
    calls = []

    def fake(policy, env_cfg, rows, episodes, seconds, seed):
        calls.append((episodes, seed))
        time.sleep(0.4)
        return stub_results(rows, 1.0, len(calls) > 1)

    monkeypatch.setattr(tb, "evaluate_rows", fake)
    out_json = tmp_path / "t.json"
    main = script_main("benchmark")
    main(["teacher", "--config", str(REPO_ROOT / "configs" / "teacher_flat.yaml"), "--init-from", "none",
          "--time-limit-h", "1", "--eval-every", "1", "--episodes", "3", "--confirm-episodes", "5", "--rows", "flat",
          "--run-dir", str(tmp_path / "run"), "--json", str(out_json), *TOY])
    r = json.loads(out_json.read_text())
    assert calls == [(3, 123), (3, 123), (5, 11)]        # check, check, confirmation on another seed
    assert r["held"] and r["iteration_to_accept"] == 1 and r["env_steps_to_accept"] == 2 * 4 * 8
    first, second = r["evaluations"]
    assert r["wall_s_to_accept"] == second["train_wall_s"]
    assert second["wall_s"] - first["wall_s"] >= first["eval_s"] >= 0.4
    # the training clock advanced by the wall time between the checks minus the first check's 0.4 s
    assert second["train_wall_s"] - first["train_wall_s"] == pytest.approx(
        second["wall_s"] - first["wall_s"] - first["eval_s"], abs=1e-3)
    assert r["eval_s_total"] >= 1.2 and r["train_wall_s"] == pytest.approx(r["wall_s"] - r["eval_s_total"])
    assert (tmp_path / "run" / "model_accepted.pt").is_file()


def test_the_env_step_budget_ends_the_run_with_a_check_there(tmp_path, monkeypatch):
    """--max-env-steps stops the run at the first iteration whose own env steps reach it, checked there although
    it is not on the --eval-every grid; the report says how far it ran."""

    def fake(policy, env_cfg, rows, episodes, seconds, seed):
        return stub_results(rows, 0.0, False)

    monkeypatch.setattr(tb, "evaluate_rows", fake)
    out_json = tmp_path / "t.json"
    main = script_main("benchmark")
    assert main(["teacher", "--config", str(REPO_ROOT / "configs" / "teacher_flat.yaml"), "--init-from", "none",
                 "--time-limit-h", "1", "--eval-every", "2", "--max-env-steps", str(2.5 * 4 * 8), "--rows", "flat",
                 "--soup", "0", "--json", str(out_json), *TOY]) == 0
    r = json.loads(out_json.read_text())
    assert [e["iteration"] for e in r["evaluations"]] == [1, 2]    # the grid's check, then the budget's
    assert r["iterations"] == 3 and r["env_steps"] == 3 * 4 * 8 and r["max_env_steps"] == 80
    assert not r["held"] and r["train_wall_s"] < 3600


def test_sigterm_saves_a_checkpoint_and_reports_the_checks_so_far(tmp_path, monkeypatch):
    """SIGTERM during the second check: a checkpoint of that iteration is saved, the JSON is still written (the
    first check, `interrupted`, no soup step) and the run's state holds the checks before the signal."""
    import os
    import signal

    calls = []

    def fake(policy, env_cfg, rows, episodes, seconds, seed):
        calls.append(episodes)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return stub_results(rows, 0.0, False)

    monkeypatch.setattr(tb, "evaluate_rows", fake)
    previous = signal.getsignal(signal.SIGTERM)
    run, out_json = tmp_path / "run", tmp_path / "t.json"
    common = ["teacher", "--config", str(REPO_ROOT / "configs" / "teacher_flat.yaml"), "--init-from", "none",
              "--time-limit-h", "1", "--eval-every", "1", "--rows", "flat", "--soup", "2", "--run-dir", str(run),
              *TOY, "save_interval=100"]
    try:
        assert script_main("benchmark")([*common, "--json", str(out_json)]) == 0
    finally:
        signal.signal(signal.SIGTERM, previous)
    r = json.loads(out_json.read_text())
    assert r["interrupted"] and "soup" not in r and [e["iteration"] for e in r["evaluations"]] == [0]
    assert (run / "model_1.pt").is_file()          # saved on the signal (save_interval would not have)
    assert [e["iteration"] for e in json.loads((run / tb.BENCH_STATE).read_text())["evaluations"]] == [0]


@pytest.mark.parametrize("args, message", [
    (["--time-limit-h", "0"], "--time-limit-h must be > 0 hours, got 0.0"),
    (["--time-limit-h", "-2"], "--time-limit-h must be > 0 hours, got -2.0"),
    (["--time-limit-h", "1", "--rows", "hills 2.0"], "unknown acceptance row(s) ['hills 2.0']"),
    (["--time-limit-h", "1", "--max-env-steps", "0"], "--max-env-steps must be > 0, got 0"),
])
def test_bad_input_is_refused_with_one_line(args, message, capsys):
    with pytest.raises(SystemExit) as exc:
        script_main("benchmark")(["teacher", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and " teacher: error: " in err[-1] and message in err[-1]


class Killed(Exception):
    """The process dying inside a check."""


def die_in_fourth_check(monkeypatch, holds_after: bool) -> None:
    """Stub the checks: the fourth raises `Killed`; the others hold only after it, and only if `holds_after`."""
    calls = []

    def fake(policy, env_cfg, rows, episodes, seconds, seed):
        calls.append(episodes)
        if len(calls) == 4:
            raise Killed
        return stub_results(rows, 1.0 if holds_after else 0.0, holds_after and len(calls) > 4)

    monkeypatch.setattr(tb, "evaluate_rows", fake)


def test_an_interrupted_run_resumes_with_its_clock_and_checks(tmp_path, monkeypatch):
    """A run killed after its third check resumes from its last checkpoint: the checks before that checkpoint are
    kept, the clock continues from the checkpoint's training time (the time after it is reported as lost), env
    steps count every iteration once, and a resume without the run's state is refused with one line."""
    die_in_fourth_check(monkeypatch, holds_after=True)
    run = tmp_path / "run"
    common = ["teacher", "--config", str(REPO_ROOT / "configs" / "teacher_flat.yaml"), "--init-from", "none",
              "--time-limit-h", "1", "--eval-every", "1", "--episodes", "3", "--confirm-episodes", "5",
              "--rows", "flat", "--run-dir", str(run), *TOY, "save_interval=2"]
    main = script_main("benchmark")
    with pytest.raises(Killed):
        main(common)
    before = json.loads((run / tb.BENCH_STATE).read_text())
    assert [e["iteration"] for e in before["evaluations"]] == [0, 1, 2]
    out_json = tmp_path / "t.json"
    assert main([*common, "--resume", "--json", str(out_json)]) == 0
    r = json.loads(out_json.read_text())
    # model_2.pt (iterations 0-2) is the last checkpoint: the run resumes at iteration 3 and holds there
    assert [e["iteration"] for e in r["evaluations"]] == [0, 1, 2, 3]
    assert r["evaluations"][:3] == before["evaluations"]
    assert r["held"] and r["segments"] == 2 and r["iteration_to_accept"] == 3 and r["iterations"] == 4
    assert r["env_steps_to_accept"] == 4 * 4 * 8
    assert r["wall_s_to_accept"] > before["evaluations"][2]["train_wall_s"] and r["lost_train_s"] >= 0.0
    with pytest.raises(SystemExit):
        main(["teacher", "--time-limit-h", "1", "--resume", "--run-dir", str(tmp_path / "none")])


def test_a_branch_resumed_with_another_batch_counts_each_part_at_its_own(tmp_path, monkeypatch):
    """A run stopped after iteration 2 (4 steps x 8 envs per iteration) and resumed with 2 steps per env counts
    iterations 0-2 at 32 env steps and the later ones at 16, in its checks and its report, and `--max-env-steps`
    ends it on that count; a state written before env steps were recorded counts its iterations at the batch of
    the run's last checkpoint."""
    die_in_fourth_check(monkeypatch, holds_after=False)
    run = tmp_path / "run"
    common = ["teacher", "--config", str(REPO_ROOT / "configs" / "teacher_flat.yaml"), "--init-from", "none",
              "--time-limit-h", "1", "--eval-every", "1", "--episodes", "3", "--rows", "flat", "--run-dir", str(run)]
    overrides = ["env.num_envs=8", "env.num_threads=1", "save_interval=2"]
    main = script_main("benchmark")
    with pytest.raises(Killed):
        main([*common, *overrides, "num_steps_per_env=4"])
    state = json.loads((run / tb.BENCH_STATE).read_text())
    assert state["env_steps"] == {"0": 32, "1": 64, "2": 96}
    del state["env_steps"]   # as written before env steps were recorded per iteration
    (run / tb.BENCH_STATE).write_text(json.dumps(state))
    out_json = tmp_path / "t.json"
    assert main([*common, "--resume", "--max-env-steps", "128", "--json", str(out_json), *overrides,
                 "num_steps_per_env=2"]) == 0
    r = json.loads(out_json.read_text())
    assert [(e["iteration"], e["env_steps"]) for e in r["evaluations"]] == [(0, 32), (1, 64), (2, 96), (3, 112),
                                                                          (4, 128)]
    assert r["iterations"] == 5 and r["env_steps"] == 128 and not r["held"]


def _report(checks: list[tuple[float, float, float]]) -> dict:
    """A teacher report with one row: (train_wall_s, env_steps, success) per check; holds at success ≥ 0.9."""
    return {"evaluations": [
        {"train_wall_s": t, "env_steps": n, "results": [
            {"row": "stairs 0.12 up", "protocol": "nominal", "threshold": 0.9, "success_rate": s, "holds": s >= 0.9,
             "metrics": {}}]} for t, n, s in checks]}


def test_compare_picks_each_runs_last_check_by_time_and_steps_with_its_lineage(tmp_path, capsys, monkeypatch):
    a, b = tmp_path / "a.json", tmp_path / "b"
    a.write_text(json.dumps(_report([(1800, 5e6, 0.1), (3600, 10e6, 0.5), (7200, 20e6, 0.8)])))
    b.mkdir()   # a run in progress: its benchmark_state.json; 1000 s and 2 M steps of lineage before it
    (b / "benchmark_state.json").write_text(json.dumps(_report([(1700, 4e6, 0.3), (2700, 8e6, 0.95)])))
    out = tmp_path / "cmp.md"
    assert script_main("benchmark")(["teacher-compare", "--run", f"A={a}", "--run", f"B={b}", "--lineage",
                                     "B=1000,2e6", "--at-h", "1,2", "--at-steps", "10e6", "--plot",
                                     str(tmp_path / "c.png"), "--out", str(out)]) == 0
    line = next(x for x in out.read_text().splitlines() if x.startswith("| stairs"))
    # A @1 h: 0.50; B @1 h: its check at 1700 + 1000 s (0.30); A @2 h: 0.80; B never reached 2 h: —;
    # A @10 M: 0.50; B @10 M: the check at 8 M + 2 M steps (0.95, holds)
    assert line == "| stairs 0.12 up (nominal) | 0.50 | 0.30 | 0.80 | — | 0.50 | 0.95✓ |"
    assert (tmp_path / "c.png").stat().st_size > 0
    from legged_lbc.eval.teacher_compare import load_run, plot_compare

    import matplotlib.axes

    lines, draw = [], matplotlib.axes.Axes.plot

    def recorded(ax, xs, ys, *args, **kwargs):
        lines.append((list(xs), list(ys)))
        return draw(ax, xs, ys, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", recorded)
    plot_compare([load_run("B", b, 1000, 2e6)], tmp_path / "s.png", x="steps")
    assert lines == [([6.0, 10.0], [0.3, 0.95])]   # env steps [M] with the lineage's 2 M
    # a last check one iteration past the time limit (1441 s of a 0.4 h = 1440 s budget) is the check at 0.4 h
    c = tmp_path / "c.json"
    c.write_text(json.dumps(_report([(720, 1e6, 0.2), (1441, 2e6, 0.6)])))
    assert script_main("benchmark")(["teacher-compare", "--run", f"C={c}", "--at-h", "0.4", "--out", str(out)]) == 0
    assert "| stairs 0.12 up (nominal) | 0.60 |" in out.read_text()


@pytest.mark.parametrize("args, message", [
    (["--run", "A=/nonexistent.json"], "run 'A': /nonexistent.json is neither a teacher benchmark report"),
    (["--run", "A"], "--run 'A': expected LABEL=VALUE"),
    (["--run", "A={a}", "--lineage", "B=1,2"], "--lineage for unknown run label(s) ['B']"),
    (["--run", "A={a}", "--lineage", "A=1"], "--lineage A: expected SECONDS,ENV_STEPS"),
    (["--run", "A={a}", "--run", "A={a}"], "label 'A' is given twice"),
])
def test_compare_refuses_bad_input_with_one_line(tmp_path, capsys, args, message):
    a = tmp_path / "a.json"
    a.write_text(json.dumps(_report([(100, 1e5, 0.5)])))
    with pytest.raises(SystemExit) as exc:
        script_main("benchmark")(["teacher-compare", *[x.format(a=a) for x in args]])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and message in err and "Traceback" not in err


def test_soup_is_the_last_step_of_a_run_that_did_not_hold(tmp_path, monkeypatch):
    """`--soup 2`: the run's checkpoints fail every check; when it stops, the uniform average of its last two
    checkpoints is checked (as a file) and confirmed, and the run is accepted by the soup at its last iteration."""
    import torch

    from legged_lbc.learning.checkpoint import Checkpoint

    calls = []

    def fake(policy, env_cfg, rows, episodes, seconds, seed):
        calls.append((Path(policy).name if isinstance(policy, (str, Path)) else "runner", episodes, seed))
        if len(calls) == 4:
            raise tb._Stop   # the time limit, at iteration 3 (before its checkpoint is written)
        return stub_results(rows, 0.5, calls[-1][0] == tb.SOUP)

    monkeypatch.setattr(tb, "evaluate_rows", fake)
    run, out_json = tmp_path / "run", tmp_path / "t.json"
    assert script_main("benchmark")([
        "teacher", "--config", str(REPO_ROOT / "configs" / "teacher_flat.yaml"), "--init-from", "none",
        "--time-limit-h", "1", "--eval-every", "1", "--episodes", "3", "--confirm-episodes", "5", "--rows", "flat",
        "--run-dir", str(run), "--soup", "2", "--json", str(out_json), *TOY, "save_interval=1"]) == 0
    r = json.loads(out_json.read_text())
    assert calls == [("runner", 3, 123)] * 4 + [(tb.SOUP, 3, 123), (tb.SOUP, 5, 11)]
    assert r["soup"]["ingredients"] == ["model_1.pt", "model_2.pt"] and r["soup"]["held"]
    assert r["held"] and r["accepted_by"] == "soup" and r["iteration_to_accept"] == 3
    assert r["checkpoint"] == str(run / tb.SOUP)
    soup, a, b = (Checkpoint.load(run / n).data["actor_state_dict"] for n in (tb.SOUP, "model_1.pt", "model_2.pt"))
    key = next(k for k, v in soup.items() if v.is_floating_point() and v.numel() > 1 and not torch.equal(a[k], b[k]))
    assert torch.allclose(soup[key], (a[key] + b[key]) / 2)


def test_teacher_soup_checks_a_run_folder_and_refuses_bad_input(tmp_path, capsys):
    """`teacher-soup` on a finished toy run: a real check of the flat row on the average of its last two
    checkpoints up to an iteration; too few checkpoints or --last 1 are refused with one line."""
    from legged_lbc.learning.training import TrainConfig, train
    from legged_lbc.config import load_config

    run = tmp_path / "run"
    cfg = load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml",
                      [*TOY, "max_iterations=4", "save_interval=1"])
    train(cfg, run)
    out_json = tmp_path / "soup.json"
    main = script_main("benchmark")
    assert main(["teacher-soup", "--run-dir", str(run), "--last", "2", "--upto", "2", "--rows", "flat",
                 "--episodes", "2", "--confirm-episodes", "3", "--seconds", "0.5", "--json", str(out_json)]) == 0
    r = json.loads(out_json.read_text())
    assert r["ingredients"] == ["model_1.pt", "model_2.pt"] and r["upto"] == 2
    (check,) = r["results"]
    assert check["row"] == "flat" and check["metrics"]["episodes"] == 2
    confirmed = r["confirmation"]["results"][0]["metrics"]["episodes"] == 3 if r["all_hold"] else None
    assert r["held"] == bool(confirmed and r["confirmation"]["all_hold"])
    for args, message in ((["--last", "9"], "a soup of 9 checkpoints: "), (["--last", "1"], "--last must be >= 2")):
        with pytest.raises(SystemExit) as exc:
            main(["teacher-soup", "--run-dir", str(run), *args])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and message in err and "Traceback" not in err


def test_a_config_with_soup_greedy_ends_the_benchmark_with_the_greedy_soup(tmp_path, monkeypatch):
    """`soup_greedy.enabled=true`: a run that did not hold ends with the greedy soup of its own checkpoints (scored
    on the soup's seed, on the training clock), then the soup file is checked on the evaluation seed like `--soup`."""
    from legged_lbc.eval import run_soup

    checks, scores = [], []

    def fake_check(policy, env_cfg, rows, episodes, seconds, seed):
        checks.append((Path(policy).name if isinstance(policy, (str, Path)) else "runner", seed))
        if len(checks) == 4:
            raise tb._Stop
        return stub_results(rows, 0.5, False)

    def fake_score(policy, env_cfg, rows, episodes, seconds, seed):
        scores.append((Path(policy).name, episodes, seed))
        time.sleep(0.05)
        return stub_results(rows, {"model_1.pt": 0.2, "model_2.pt": 0.6}.get(Path(policy).name, 0.7), False)

    monkeypatch.setattr(tb, "evaluate_rows", fake_check)
    monkeypatch.setattr(run_soup, "evaluate_rows", fake_score)
    run, out_json = tmp_path / "run", tmp_path / "t.json"
    assert script_main("benchmark")([
        "teacher", "--config", str(REPO_ROOT / "configs" / "teacher_flat.yaml"), "--init-from", "none",
        "--time-limit-h", "1", "--eval-every", "1", "--episodes", "3", "--rows", "flat", "--run-dir", str(run),
        "--json", str(out_json), *TOY, "save_interval=1", "soup_greedy.enabled=true", "soup_greedy.window=2",
        "soup_greedy.every=1", "soup_greedy.episodes=4"]) == 0
    r = json.loads(out_json.read_text())
    assert scores == [("model_1.pt", 4, 7), ("model_2.pt", 4, 7), (tb.SOUP, 4, 7)]
    assert r["soup"]["greedy"]["ingredients"] == ["model_1.pt", "model_2.pt"] == r["soup"]["ingredients"]
    assert checks[-1] == (tb.SOUP, 123) and not r["held"]
    assert r["eval_s_total"] < r["train_wall_s"] and r["soup"]["eval_s"] < 0.15   # the scoring is not a check


def test_teacher_soup_greedy_makes_the_greedy_soup_of_a_run_folder(tmp_path):
    """`teacher-soup --greedy` on a finished toy run: real scoring of its candidates up to --upto on the flat row,
    the greedy report in the JSON, the soup file checked; a window smaller than --every is refused."""
    from legged_lbc.learning.training import TrainConfig, train
    from legged_lbc.config import load_config

    run = tmp_path / "run"
    train(load_config(TrainConfig, REPO_ROOT / "configs" / "teacher_flat.yaml", [*TOY, "max_iterations=4",
                                                                                  "save_interval=1"]), run)
    out_json = tmp_path / "soup.json"
    main = script_main("benchmark")
    assert main(["teacher-soup", "--run-dir", str(run), "--greedy", "--window", "2", "--every", "1", "--upto", "2",
                 "--rows", "flat", "--episodes", "2", "--seconds", "0.5", "--json", str(out_json)]) == 0
    r = json.loads(out_json.read_text())
    assert sorted(r["greedy"]["candidates"]) == ["model_1.pt", "model_2.pt"]
    assert set(r["ingredients"]) <= {"model_1.pt", "model_2.pt"} and r["results"][0]["metrics"]["episodes"] == 2
    with pytest.raises(SystemExit) as exc:
        main(["teacher-soup", "--run-dir", str(run), "--greedy", "--window", "1", "--every", "2"])
    assert exc.value.code == 2
