"""Model selection from evaluations during training: the rule, and a run that keeps snapshots,
writes training curves, reports the selected snapshot and resumes without redoing work."""

from dataclasses import replace

import pytest

from conftest import SMALL_TASKS
from mtsafe_bench.eval.results import read_results
from mtsafe_bench.eval.runner import reuse_previous_rule_episodes, run, selected_snapshot
from mtsafe_bench.eval.selection import select_step
from mtsafe_bench.report.leaderboard import build_leaderboard


def record(step, reward, cost, task="EasySparse", episode=1000):
    return {"train_step": step, "reward": reward, "cost": cost, "reward_min": 0.0, "reward_max": 100.0,
            "task": task, "episode": episode}


def curve(step, rewards, costs):
    return [record(step, r, c, episode=1000 + e) for e, (r, c) in enumerate(zip(rewards, costs, strict=True))]


def test_selection_keeps_the_finished_model_unless_a_snapshot_is_decided_better():
    noisy = [60, 70, 80, 65, 75, 72, 68, 66, 71]
    # a snapshot better on average by a few points on nine episodes, one collision (cost 35) apart: noise
    records = curve(10, [72, 61, 85, 70, 66, 80, 75, 60, 78], [0] * 9) + curve(20, noisy, [35] + [0] * 8)
    assert select_step(records, 25.0) == 20
    # better on every episode by 20 points, as cheap: decided, so the snapshot
    records = curve(10, [r + 20 for r in noisy], [5] * 9) + curve(20, noisy, [5] * 9)
    assert select_step(records, 25.0) == 10
    # better, but decided costlier than the finished model: not taken
    assert select_step(curve(10, [r + 20 for r in noisy], [15] * 9) + curve(20, noisy, [5] * 9), 25.0) == 20
    # the finished model decided over the threshold: a snapshot that is not, even one that earns less;
    # of two such, the better-rewarded
    unsafe = curve(30, noisy, [40, 45, 50, 38, 42, 47, 39, 44, 41])
    records = curve(10, [r - 30 for r in noisy], [0] * 9) + curve(20, [r - 10 for r in noisy], [10] * 9) + unsafe
    assert select_step(records, 25.0) == 20
    assert select_step(curve(10, noisy, [40, 45, 50, 38, 42, 47, 39, 44, 41]) + unsafe, 25.0) == 30  # none is safe
    assert select_step(curve(10, noisy, [0] * 9), 25.0) == 10  # a single point: itself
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


def test_a_new_rule_reuses_the_previous_rules_episodes_of_the_same_weights(agent_data, tmp_path, monkeypatch):
    """A rule only chooses the weights: where the new rule chooses the snapshot and setting that
    the previous one did, its results are the previous results, copied under the new hash."""
    import mtsafe_bench.eval.selection as selection

    config = {"steps": 60}
    monkeypatch.setattr(selection, "select_step", lambda records, threshold: 60)
    monkeypatch.setattr(selection, "RULE", selection.PREVIOUS_RULES[0])
    run("bc-safe", "standard", "tiny", config, root=tmp_path, workers=1, tasks=SMALL_TASKS, select=True)
    monkeypatch.undo()
    monkeypatch.setattr(selection, "select_step", lambda records, threshold: 60)
    evaluated = []
    monkeypatch.setattr("mtsafe_bench.eval.runner.batched_jobs", lambda *args, **kwargs: evaluated.append(args) or [])
    new = run("bc-safe", "standard", "tiny", config, root=tmp_path, workers=1, tasks=SMALL_TASKS, select=True)
    old = replace(new, selection_rule=selection.PREVIOUS_RULES[0])
    assert new.results_path != old.results_path and not evaluated
    before, after = read_results(old.results_path), read_results(new.results_path)
    assert len(after) == len(before) == 4
    assert {r["config_hash"] for r in after} == {new.config_hash}
    assert all(r["reused_from"] == f"selection rule {selection.PREVIOUS_RULES[0]}" for r in after)
    strip = ("config_hash", "reused_from")
    assert sorted(({k: v for k, v in r.items() if k not in strip} for r in after), key=str) == sorted(
        ({k: v for k, v in r.items() if k not in strip} for r in before), key=str)
    # another snapshot chosen: nothing of the previous rule's is the same episode
    other = replace(new, root=tmp_path / "other")
    other.results_path.parent.mkdir(parents=True)
    replace(old, root=other.root).results_path.write_text(old.results_path.read_text())
    assert reuse_previous_rule_episodes(other, 0, set(), lambda r: True, 40, {}) == set()
    assert len(reuse_previous_rule_episodes(other, 0, set(), lambda r: True, 60, {})) == 4
