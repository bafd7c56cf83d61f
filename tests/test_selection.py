"""Model selection from evaluations during training: the rule, and a run that keeps snapshots,
writes training curves, reports the selected snapshot and resumes without redoing work."""

import pytest

from conftest import SMALL_TASKS
from mtsafe_bench.eval.results import read_results
from mtsafe_bench.eval.runner import run, selected_snapshot
from mtsafe_bench.eval.selection import select_step
from mtsafe_bench.report.leaderboard import build_leaderboard


def record(step, reward, cost, task="EasySparse"):
    return {"train_step": step, "reward": reward, "cost": cost, "reward_min": 0.0, "reward_max": 100.0,
            "task": task}


def test_selection_prefers_the_best_reward_within_the_threshold():
    records = [record(10, 90, 40), record(20, 60, 20), record(30, 50, 10), record(30, 70, 30, "EasyDense")]
    # step 30's mean cost is 20 <= 25 and mean reward 60 = step 20's: the tie goes to the later step
    assert select_step(records, 25.0) == 30
    assert select_step(records[:3], 25.0) == 20
    # none safe: the finished model (the last step), even where an earlier snapshot cost less
    assert select_step([record(10, 90, 40), record(20, 10, 30), record(30, 80, 35)], 25.0) == 30
    with pytest.raises(ValueError):
        select_step([], 25.0)


def test_run_with_selection_writes_curves_reports_the_chosen_snapshot_and_resumes(agent_data, tmp_path):
    config = {"steps": 60}  # tiny preset: a checkpoint (and snapshot) every 20 steps
    plan = run("bc-safe", "standard", "tiny", config, root=tmp_path, workers=1, tasks=SMALL_TASKS, select=True)
    assert sorted(p.name for p in (plan.model_dir(0) / "snapshots").iterdir()) == ["00000020.pt", "00000040.pt"]
    curves = read_results(plan.curves_path)
    assert {(r["train_step"], r["task"]) for r in curves} == {(s, t) for s in (20, 40, 60) for t in SMALL_TASKS}
    assert all(r["episode"] >= 1000 for r in curves)  # disjoint from the reported episodes' seeds
    results = read_results(plan.results_path)
    assert len(results) == 2 * 2 and all("train_step" not in r for r in results)
    chosen = select_step(curves, 25.0)
    assert {r["snapshot_step"] for r in results} == {chosen}  # each record names the weights it evaluated

    unselected = run("bc-safe", "standard", "tiny", config, root=tmp_path, workers=1, tasks=SMALL_TASKS)
    assert unselected.results_path != plan.results_path and unselected.model_dir(0) == plan.model_dir(0)
    expected = None if chosen == 60 else plan.model_dir(0) / "snapshots" / f"{chosen:08d}.pt"
    # every curve point is on disk, so this evaluates nothing and only applies the rule
    assert selected_snapshot(plan, 0, plan.model_dir(0) / "model", {}, {}, 1) == (chosen, expected)

    size = plan.curves_path.stat().st_size
    run("bc-safe", "standard", "tiny", config, root=tmp_path, workers=1, tasks=SMALL_TASKS, select=True)
    assert plan.curves_path.stat().st_size == size  # resumed: nothing evaluated twice

    written = build_leaderboard(tmp_path / "results", tmp_path / "board")
    assert tmp_path / "board" / "figures" / "standard_training_curves.png" in written
    table = (tmp_path / "board" / "table_standard.csv").read_text()
    assert "train_step" not in table


def test_fewshot_selection_never_reads_an_unseen_task(agent_data, tmp_path):
    """Table IV reports the unseen tasks: the snapshot it reports is chosen on the seen ones only."""
    plan = run("bc-safe", "fewshot", "tiny", {"steps": 40}, root=tmp_path, workers=1, tasks=SMALL_TASKS, select=True)
    curves = read_results(plan.curves_path)
    assert curves and {r["task"] for r in curves} == {"EasySparse"}  # EasyDense is unseen
    results = read_results(plan.results_path)
    assert {r["task"] for r in results} == set(SMALL_TASKS)  # and still evaluated, with the chosen weights
    assert len({r["snapshot_step"] for r in results}) == 1
