"""A run's greedy soup scored on the acceptance rows (legged_lbc/eval/run_soup.py): its candidates, the greedy
choice and the average it writes, the training's last step (`soup_greedy`) with its resume, and bad config."""

from __future__ import annotations

import json

import pytest
import torch

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError, load_config
from legged_lbc.eval import run_soup
from legged_lbc.learning.checkpoint import Checkpoint
from legged_lbc.learning.soup import SOUP, GreedySoupConfig
from legged_lbc.learning.training import TrainConfig

from conftest import script_main  # noqa: E402

SHIPPED = REPO_ROOT / "export/anymal_c/teacher_rough.pt"


def _key(data: dict) -> str:
    return next(k for k, v in data["actor_state_dict"].items() if v.is_floating_point())


def make_run(folder, values: dict[int, float]):
    """A run folder of model_<iteration>.pt copies of the shipped teacher whose first actor tensor is filled with
    `values[iteration]` (with an optimizer state, as training writes)."""
    folder.mkdir(parents=True, exist_ok=True)
    shipped = Checkpoint.load(SHIPPED).data
    key = _key(shipped)
    for it, value in values.items():
        actor = dict(shipped["actor_state_dict"])
        actor[key] = torch.full_like(actor[key], value)
        torch.save({**shipped, "actor_state_dict": actor, "optimizer_state_dict": {"state": {}, "param_groups": []},
                    "iter": it}, folder / f"model_{it}.pt")
    return key


def fake_rows(calls: list):
    """An `evaluate_rows` whose every success rate is the closeness of the marked weight to 1.0."""
    def fake(policy, env_cfg, rows, episodes, seconds, seed):
        data = Checkpoint.load(policy).data
        value = float(data["actor_state_dict"][_key(data)].mean())
        calls.append((round(value, 4), episodes, seed))
        return [{"row": r.name, "protocol": p, "success_rate": 1.0 - abs(value - 1.0)}
                for r in rows for p in r.thresholds]
    return fake


def test_candidates_are_every_n_iterations_of_the_last_window_and_the_last_checkpoint(tmp_path):
    make_run(tmp_path, {it: 0.0 for it in (*range(0, 1001, 25), 1013)})
    names = [p.name for p in run_soup.soup_candidates(tmp_path, window=500, every=100)]
    assert names == ["model_600.pt", "model_700.pt", "model_800.pt", "model_900.pt", "model_1000.pt", "model_1013.pt"]
    names = [p.name for p in run_soup.soup_candidates(tmp_path, window=300, every=100, upto=900)]
    assert names == ["model_700.pt", "model_800.pt", "model_900.pt"]


def test_greedy_run_soup_scores_each_alone_then_adds_best_first_only_what_raises_the_score(tmp_path, monkeypatch):
    """Alone: 300 (0.5) scores best, 100 (0) and 200 (2) tie, 400 (-5) last. From 300: +100 (mean 0.25) is worse,
    +200 (mean 1.25) better, +400 worse: the soup is the mean of 200 and 300, without optimizer state, infos from
    the latest ingredient, on the scoring seed and episodes of the config."""
    key = make_run(tmp_path, {100: 0.0, 200: 2.0, 300: 0.5, 400: -5.0})
    calls: list = []
    monkeypatch.setattr(run_soup, "evaluate_rows", fake_rows(calls))
    cfg = GreedySoupConfig(enabled=True, window=400, every=100, episodes=5, seed=9)
    report = run_soup.greedy_run_soup(tmp_path, TrainConfig().env, cfg)
    assert [c[0] for c in calls] == [0.0, 2.0, 0.5, -5.0, 0.25, 1.25, -0.8333]
    assert {(e, s) for _, e, s in calls} == {(5, 9)}
    assert report["ingredients"] == ["model_200.pt", "model_300.pt"] and report["score"] == pytest.approx(0.75)
    assert [(s["candidate"], s["kept"]) for s in report["steps"]] == [
        ("model_100.pt", False), ("model_200.pt", True), ("model_400.pt", False)]
    soup = Checkpoint.load(tmp_path / SOUP)
    assert torch.allclose(soup.data["actor_state_dict"][key], torch.tensor(1.25))
    assert "optimizer_state_dict" not in soup.data
    assert soup.ingredients == [str(tmp_path / "model_200.pt"), str(tmp_path / "model_300.pt")]
    assert soup.infos["soup_scoring_s"] > 0


def test_a_soup_that_no_candidate_improves_is_the_best_checkpoint_alone(tmp_path, monkeypatch):
    key = make_run(tmp_path, {100: 0.9, 200: 3.0, 300: -3.0})
    monkeypatch.setattr(run_soup, "evaluate_rows", fake_rows([]))
    report = run_soup.greedy_run_soup(tmp_path, TrainConfig().env, GreedySoupConfig(enabled=True, window=300))
    assert report["ingredients"] == ["model_100.pt"]
    soup = Checkpoint.load(tmp_path / SOUP)
    assert torch.allclose(soup.data["actor_state_dict"][key], torch.tensor(0.9))
    assert "optimizer_state_dict" not in soup.data and soup.infos["soup_scoring_s"] > 0
    assert soup.ingredients == Checkpoint.load(tmp_path / "model_100.pt").ingredients   # its own infos, unchanged


def test_train_teacher_ends_with_the_greedy_soup_and_a_resume_keeps_a_finished_one(tmp_path, monkeypatch):
    """A toy training with soup_greedy on: soup.pt and soup_greedy.json when it ends; `--resume` of the finished
    run scores nothing again; the greedy's candidates are the run's own checkpoints."""
    calls: list = []
    monkeypatch.setattr(run_soup, "evaluate_rows", fake_rows(calls))
    run = tmp_path / "run"
    main = script_main("train_teacher")
    toy = ["env.num_envs=8", "num_steps_per_env=4", "env.num_threads=1", "max_iterations=4", "save_interval=1",
           "soup_greedy.enabled=true", "soup_greedy.window=3", "soup_greedy.every=1"]
    assert main(["--config", str(REPO_ROOT / "configs/teacher_flat.yaml"), "--run-dir", str(run), *toy]) == 0
    report = json.loads((run / run_soup.SOUP_REPORT).read_text())
    assert sorted(report["candidates"]) == ["model_1.pt", "model_2.pt", "model_3.pt"] and report["last"] == "model_3.pt"
    assert (run / SOUP).is_file() and len(calls) >= 3
    scored = len(calls)
    assert main(["--resume", str(run)]) == 0
    assert len(calls) == scored


def test_bad_greedy_soup_configs_are_refused_with_one_line():
    flat = REPO_ROOT / "configs/teacher_flat.yaml"
    for overrides, message in ((["soup_last=2", "soup_greedy.enabled=true"], "set one of them"),
                               (["soup_greedy.every=0"], "1 <= every <= window"),
                               (["soup_greedy.every=200", "soup_greedy.window=100"], "1 <= every <= window"),
                               (["soup_greedy.episodes=0"], "episodes >= 1")):
        with pytest.raises(ConfigError, match=message):
            load_config(TrainConfig, flat, overrides)
