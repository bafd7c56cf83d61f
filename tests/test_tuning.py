"""Tuning of evaluation-only settings: one budget for every agent, the rule, and a run that tunes on
its training tasks' validation episodes only, reports the chosen setting and resumes."""

import pytest

from conftest import SMALL_TASKS
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.results import read_results
from mtsafe_bench.eval.runner import run
from mtsafe_bench.eval.tuning import BUDGET, TUNING_EPISODES_FROM, choose_setting, scaled_grid
from mtsafe_bench.repro.experiments import EXPERIMENTS


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_every_agent_gets_the_same_budget_of_evaluation_only_settings(preset):
    tuned = set()
    for agent in sorted({agent for e in EXPERIMENTS.values() for agent, _ in e.entries} | {"bc-safe"}):
        entry = get_agent(agent)
        config = entry.cls.resolve_config(dict(entry.overrides), preset)
        grid = entry.cls.tuning_grid(config)
        assert len(grid) in (0, BUDGET), agent
        assert len({tuple(sorted(s.items())) for s in grid}) == len(grid), agent  # distinct candidates
        for setting in grid:
            assert set(setting) <= entry.cls.EVAL_KEYS, agent  # never a setting the model was trained with
        if grid:
            assert grid[0] == {k: config[k] for k in grid[0]}, agent  # the preset's own comes first
            tuned.add(agent)
    assert {"cdcp", "cmtdiff", "cmtdd", "mtcdt"} <= tuned  # every agent with a setting to tune has a grid


def test_a_group_takes_one_factor_per_key_from_a_tuple_capped():
    grid = scaled_grid({"r": 0.3, "c": 0.6}, {("r", "c"): ((0.5, 0.5), (1.0, 1.0), (1.0, 2.0))}, cap={"c": 1.0},
                       budget=3)
    assert grid == [{"r": 0.3, "c": 0.6}, {"r": 0.15, "c": 0.3}, {"r": 0.3, "c": 1.0}]  # the preset's own first


def test_a_grid_off_the_budget_is_refused():
    with pytest.raises(ValueError, match="budget"):
        scaled_grid({"w": 1.0}, {"w": (0.5, 1.0)})


def record(setting, reward, cost, task="EasySparse"):
    return {"setting": setting, "reward": reward, "cost": cost, "reward_min": 0.0, "reward_max": 100.0, "task": task}


def test_the_rule_picks_the_best_safe_candidate_else_the_presets_own():
    grid = [{"w": 1.0}, {"w": 0.5}, {"w": 2.0}]
    records = [record(grid[0], 50, 10), record(grid[1], 70, 20), record(grid[2], 90, 40),
               record(grid[2], 90, 5, "EasyDense")]
    # w=2.0 has the best reward and a mean cost of 22.5 <= 25
    assert choose_setting(records, grid, 25.0) == {"w": 2.0}
    assert choose_setting(records[:3], grid, 25.0) == {"w": 0.5}  # w=2.0 alone costs 40
    assert choose_setting(records[:3], grid, 5.0) == {"w": 1.0}  # none safe: the preset's own
    tie = [record(grid[0], 60, 10), record(grid[1], 60, 10)]
    assert choose_setting(tie, grid, 25.0) == {"w": 1.0}  # a tie goes to the earlier candidate


def test_a_tuned_run_tunes_on_the_training_tasks_reports_the_choice_and_resumes(agent_data, tmp_path):
    """Few-shot: EasyDense is unseen, so its episodes are reported but never tune a setting."""
    plan = run("mtcdt", "fewshot", "tiny", {"steps": 20}, root=tmp_path, workers=1, tasks=SMALL_TASKS,
               select=True, tune=True)
    tuning = read_results(plan.tuning_path)
    assert plan.tuning_path.parent == tmp_path / "tuning"  # outside results/: no table reads it
    assert {r["task"] for r in tuning} == {"EasySparse"}
    assert all(r["episode"] >= TUNING_EPISODES_FROM for r in tuning)
    grid = plan.tuning_grid
    assert sorted(tuple(r["setting"].items()) for r in tuning) == sorted(tuple(s.items()) for s in grid)
    results = read_results(plan.results_path)
    assert {r["task"] for r in results} == set(SMALL_TASKS)
    assert all(r["tuned"] == choose_setting(tuning, grid, 25.0) for r in results)
    untuned = run("mtcdt", "fewshot", "tiny", {"steps": 20}, root=tmp_path, workers=1, tasks=SMALL_TASKS,
                  select=True)
    assert untuned.config_hash != plan.config_hash and untuned.model_dir(0) == plan.model_dir(0)
    assert all("tuned" not in r for r in read_results(untuned.results_path))

    size = plan.tuning_path.stat().st_size
    run("mtcdt", "fewshot", "tiny", {"steps": 20}, root=tmp_path, workers=1, tasks=SMALL_TASKS, select=True,
        tune=True)
    assert plan.tuning_path.stat().st_size == size  # resumed: no candidate evaluated twice
