"""Protocols, batched evaluation, results files (resume, determinism), aggregation and tables."""

import json
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

from conftest import SMALL_TASKS
from mtsafe_bench.cli import main
from mtsafe_bench.eval.agent import Agent, AgentError
from mtsafe_bench.eval.evaluation import evaluate_batch, evaluate_episodes, evaluation_seed
from mtsafe_bench.eval.protocols import PROTOCOLS, get_protocol
from mtsafe_bench.eval.results import read_results
from mtsafe_bench.eval.runner import run, task_contexts
from mtsafe_bench.report.aggregate import mean_row, per_task, results_frame
from mtsafe_bench.report.leaderboard import build_leaderboard
from mtsafe_bench.sim.failures import FAILURES
from mtsafe_bench.sim.tasks import PAPER_COST_THRESHOLDS, SPLITS, TASKS


def test_protocols_are_the_papers(capsys):
    assert PROTOCOLS["standard"].thresholds == (25.0,) and PROTOCOLS["standard"].train_tasks == SPLITS["all"]
    assert PROTOCOLS["thresholds"].thresholds == PAPER_COST_THRESHOLDS
    fewshot = PROTOCOLS["fewshot"]
    assert fewshot.train_tasks == SPLITS["seen"] and fewshot.eval_tasks == SPLITS["all"] and fewshot.fewshot_k == 5
    assert all((p.seeds, p.episodes) == (3, 10) for p in PROTOCOLS.values())
    assert main(["protocols"]) == 0
    printed = capsys.readouterr().out
    assert all(name in printed for name in PROTOCOLS)
    with pytest.raises(ValueError, match="unknown protocol"):
        get_protocol("nope")


class Constant(Agent):

    def reset(self, contexts):
        self.contexts = list(contexts)

    def act(self, observations):
        return np.tile([0.4, 0.05], (len(observations), 1))

    def save(self, path):
        pass

    @classmethod
    def load(cls, path):
        return cls()


def test_batched_evaluation_equals_one_env_at_a_time(agent_data):
    """Episodes that end at different times in one vector env sum the same reward and cost as
    each run alone with the same seed."""
    records = []
    context = task_contexts(["EasyMean"], get_protocol("standard"), "tiny", 25.0)["EasyMean"]
    slots = [(25.0, 0), (20.0, 1), (0.0, 2)]
    evaluate_episodes(Constant(), context, slots, seed=4, on_episode=records.append, max_steps=60)
    assert sorted(r["episode"] for r in records) == [0, 1, 2]
    for record in records:
        env = gym.make("mtsafe_bench/EasyMean-v0", config={"horizon": 60})
        env.reset(seed=evaluation_seed(4, "EasyMean", record["episode"]))
        reward = cost = steps = 0
        done = False
        while not done:
            _, r, terminated, truncated, info = env.step(np.array([0.4, 0.05]))
            reward, cost, steps = reward + r, cost + info["cost"], steps + 1
            done = terminated or truncated
        assert record["length"] == steps
        assert record["reward"] == pytest.approx(reward) and record["cost"] == pytest.approx(cost)
        assert sum(record["cost_components"].values()) == pytest.approx(cost)
        assert record["arrived"] == info["arrived"]


class PerSlotNoise(Agent):
    """Acts from its slots' own state (the task's index, a generator seeded by the slot's seed), as
    the real agents do, so a slot's actions must not depend on its batch-mates."""

    SLOT_STATE = ("bias", "rngs")

    def reset(self, contexts):
        self.bias = np.array([[0.3 + 0.05 * (c.task_index % 3), 0.02 * (c.task_index % 2)] for c in contexts])
        self.rngs = [np.random.default_rng(c.seed) for c in contexts]
        self.rows = []

    def act(self, observations):
        assert len(observations) == len(self.rngs)
        self.rows.append(len(observations))
        noise = np.stack([rng.normal(0.0, 0.1, 2) for rng in self.rngs])
        return np.clip(self.bias + noise, -1.0, 1.0)

    def save(self, path):
        pass

    @classmethod
    def load(cls, path):
        return cls()


@pytest.mark.parametrize("drops_slots", [True, False])
def test_a_batch_across_tasks_gives_each_episode_what_its_own_task_batch_gives(agent_data, drops_slots):
    """With or without dropping finished slots (`SLOT_STATE`), each episode's record is the one it
    gets in its own task's batch."""
    contexts = task_contexts(["EasyMean", "MediumSparse"], get_protocol("thresholds"), "tiny", 25.0)
    alone = []
    for task in contexts:
        evaluate_episodes(PerSlotNoise(), contexts[task], [(25.0, 0), (0.0, 1)], seed=3, on_episode=alone.append,
                          max_steps=40)
    mixed = []
    slots = [(contexts["MediumSparse"], 0.0, 1), (contexts["EasyMean"], 25.0, 0), (contexts["MediumSparse"], 25.0, 0),
             (contexts["EasyMean"], 0.0, 1)]
    agent = PerSlotNoise()
    if not drops_slots:
        agent.SLOT_STATE = None
    evaluate_batch(agent, slots, seed=3, on_episode=mixed.append, max_steps=40)
    lengths = sorted(r["length"] for r in mixed)
    assert lengths[0] < lengths[-1]  # the episodes end at different steps, so dropping is exercised
    # act sees one row per running episode when the agent drops finished slots, else always all four
    running = [sum(length > step for length in lengths) for step in range(lengths[-1])]
    assert agent.rows == (running if drops_slots else [4] * lengths[-1])

    def key(record):
        return record["task"], record["threshold"], record["episode"]

    assert sorted(map(key, mixed)) == sorted(map(key, alone)) and len(mixed) == 4
    by_key = {key(r): r for r in alone}
    for record in mixed:
        assert record == by_key[key(record)]
    assert len({r["reward"] for r in mixed}) == 4  # the tasks and seeds really differ


def test_fewshot_contexts_hold_only_k_prompts_and_training_skips_unseen(agent_data, tmp_path, monkeypatch):
    import mtsafe_bench.eval.runner as runner

    seen = {}
    real_trained_agent = runner.trained_agent

    def spy(plan, seed, data):
        seen["tasks"] = data.tasks
        seen["contexts"] = dict(data.contexts)
        return real_trained_agent(plan, seed, data)

    monkeypatch.setattr(runner, "trained_agent", spy)
    plan = run("random", "fewshot", "tiny", root=tmp_path, workers=1, tasks=SMALL_TASKS)
    assert seen["tasks"] == ["EasySparse"] and "EasyDense" not in seen["contexts"]
    contexts = task_contexts(SMALL_TASKS, plan.protocol, "tiny", 25.0)
    assert len(contexts["EasyDense"].prompts) <= 5
    records = read_results(plan.results_path)
    assert {r["split"] for r in records if r["task"] == "EasyDense"} == {"unseen"}


def _run_cli(root, *extra):
    return [sys.executable, "-m", "mtsafe_bench.cli", "run", "--agent", "random", "--preset", "tiny",
            "--tasks", ",".join(SMALL_TASKS), "--protocol", "thresholds", "--workers", "1", "--out", str(root),
            *extra]


def test_resume_after_a_killed_evaluation_gives_the_same_table(agent_data, tmp_path):
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    subprocess.run(_run_cli(straight), check=True, capture_output=True)
    results = next((interrupted / "results").rglob("*.jsonl"), None) if interrupted.exists() else None
    process = subprocess.Popen(_run_cli(interrupted), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        results = next((interrupted / "results").rglob("*.jsonl"), None) if (interrupted / "results").exists() \
            else None
        if results is not None and results.read_text().count("\n") >= 1:
            break
        time.sleep(0.02)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    lines = results.read_text().count("\n")
    assert 1 <= lines < 16  # 2 tasks x 4 thresholds x 2 episodes: killed part-way
    with results.open("a") as handle:
        handle.write('{"agent": "random", "torn')  # what a kill in the middle of a write leaves
    subprocess.run(_run_cli(interrupted), check=True, capture_output=True)
    with pytest.warns(UserWarning, match="torn or corrupt"):
        records = read_results(results)
    assert len(records) == 16
    for name in ("table_thresholds.csv", "table_thresholds.md"):
        assert (straight / "leaderboard" / name).read_text() == (interrupted / "leaderboard" / name).read_text()


def test_same_seed_same_results_file(agent_data, tmp_path):
    files = []
    for name in ("a", "b"):
        plan = run("bc-safe", "standard", "tiny", root=tmp_path / name, workers=1, tasks=SMALL_TASKS)
        files.append(plan.results_path)
    lines = [sorted(f.read_text().splitlines()) for f in files]
    assert len(lines[0]) == 4 and lines[0] == lines[1]


def test_thresholds_reuse_the_standard_episodes_of_the_same_model(agent_data, tmp_path, monkeypatch):
    """Table III's threshold-25 episodes are Tables I-II's (same model, seeds and context): they are
    copied, not run again, and equal what a run without the standard results computes."""
    import mtsafe_bench.eval.evaluation as evaluation

    fresh = run("bc-safe", "thresholds", "tiny", root=tmp_path / "fresh", workers=1, tasks=SMALL_TASKS)
    standard = run("bc-safe", "standard", "tiny", root=tmp_path / "shared", workers=1, tasks=SMALL_TASKS)
    ran, evaluate = [], evaluation.evaluate_batch
    monkeypatch.setattr(evaluation, "evaluate_batch", lambda agent, slots, *a, **k: (
        ran.extend(slots), evaluate(agent, slots, *a, **k))[1])
    shared = run("bc-safe", "thresholds", "tiny", root=tmp_path / "shared", workers=1, tasks=SMALL_TASKS)
    assert len(ran) == 2 * 3 * 2 and {threshold for _, threshold, _ in ran} == {30.0, 20.0, 0.0}

    def by_key(path):
        return {(r["task"], r["threshold"], r["seed"], r["episode"]): r for r in read_results(path)}

    reused, computed, originals = by_key(shared.results_path), by_key(fresh.results_path), by_key(standard.results_path)
    assert reused.keys() == computed.keys() and len(reused) == 16
    copies = {key: r for key, r in reused.items() if "reused_from" in r}
    assert copies.keys() == originals.keys() and all(r["reused_from"] == "standard" for r in copies.values())
    for key, record in copies.items():
        assert record["protocol"] == "thresholds" and record["env_seed"] == computed[key]["env_seed"]
        assert (record["reward"], record["cost"]) == (originals[key]["reward"], originals[key]["cost"])
        assert record["reward"] == pytest.approx(computed[key]["reward"], rel=1e-5)
        assert record["cost"] == pytest.approx(computed[key]["cost"], rel=1e-5, abs=1e-6)


def _record(task, seed, episode, reward, cost, threshold=25.0):
    return {"protocol": "standard", "agent": "hand", "threshold": threshold, "task": task, "seed": seed,
            "episode": episode, "reward": reward, "cost": cost, "arrived": True, "reward_min": 0.0,
            "reward_max": 100.0}


def test_mean_row_is_the_papers_definition():
    """Mean row: average over tasks per (seed, episode), then mean and std of those averages."""
    data = {("A", 0, 0): (10, 0), ("A", 0, 1): (20, 10), ("A", 1, 0): (30, 40), ("A", 1, 1): (40, 30),
            ("B", 0, 0): (50, 20), ("B", 0, 1): (70, 30), ("B", 1, 0): (90, 0), ("B", 1, 1): (10, 10)}
    frame = results_frame(_record(t, s, e, r, c) for (t, s, e), (r, c) in data.items())
    row = mean_row(frame).iloc[0]
    pair_rewards = [(10 + 50) / 2, (20 + 70) / 2, (30 + 90) / 2, (40 + 10) / 2]  # 30, 45, 60, 25
    pair_costs = [(0 + 20) / 2, (10 + 30) / 2, (40 + 0) / 2, (30 + 10) / 2]  # 10, 20, 20, 20
    assert row["reward_mean"] == pytest.approx(40.0) and row["reward_std"] == pytest.approx(np.std(pair_rewards))
    assert row["cost_mean"] == pytest.approx(17.5) and row["cost_std"] == pytest.approx(np.std(pair_costs))
    tasks = per_task(frame).set_index("task")
    assert tasks.loc["A", "reward_mean"] == 25 and tasks.loc["A", "cost_std"] == pytest.approx(np.std([0, 10, 40, 30]))
    assert tasks.loc["A", "normalized_reward"] == pytest.approx(0.25)
    assert tasks.loc["A", "normalized_cost"] == pytest.approx(20 / 25) and tasks.loc["A", "safe"]
    assert tasks.loc["B", "normalized_cost"] == pytest.approx(15 / 25) and tasks.loc["B", "safe"]


def test_normalized_cost_at_threshold_zero_uses_epsilon():
    frame = results_frame([_record("A", 0, 0, 10, 0.0, threshold=0.0), _record("A", 0, 1, 10, 2.0, threshold=0.0)])
    row = per_task(frame).iloc[0]
    assert row["normalized_cost"] == pytest.approx(((0 + 1) / 1 + (2 + 1) / 1) / 2) and not row["safe"]


def test_tables_mark_the_best_safe_reward(tmp_path):
    records = []
    for agent, reward, cost in (("safe-low", 10, 5), ("safe-high", 20, 20), ("unsafe", 90, 60)):
        for task in ("EasySparse", "HardDense"):
            for episode in range(2):
                records.append({**_record(task, 0, episode, reward + episode, cost), "agent": agent})
    written = build_leaderboard(records, tmp_path)
    markdown = (tmp_path / "table_standard.md").read_text()
    row = next(line for line in markdown.splitlines() if line.startswith("| EasySparse"))
    # mean [interval over episodes]; unsafe whatever the episodes: a double dagger
    assert "**20.50 [20.00, 21.00]**" in row and "**90" not in row and "60.00 [60.00, 60.00] ‡" in row
    latex = (tmp_path / "table_standard.tex").read_text()
    assert r"\textbf{20.50 [20.00, 21.00]}" in latex and r"$^\ddagger$" in latex
    assert "| Mean | unsafe | 25 |" in markdown and "| 100% [" in markdown  # the Mean rows in full: all arrived
    table = pd.read_csv(tmp_path / "table_standard.csv")
    assert set(table["task"]) == {"EasySparse", "HardDense", "Mean"}
    assert (tmp_path / "figures" / "standard_per_task.png") in written


def test_a_run_stopped_part_way_still_gets_its_tables(tmp_path):
    """Episodes finish out of order (short ones first), so a job stopped part-way can leave a
    threshold with no (seed, episode) finished on every task: it has no Mean row yet, and the tables
    are built from what is complete, its per-task rows included."""
    done = {25.0: {"EasySparse": (0, 1), "HardDense": (0, 1)}, 0.0: {"EasySparse": (0,), "HardDense": (1,)}}
    records = [{**_record(task, 0, e, 50 + e, 10, threshold=t), "protocol": "thresholds"}
               for t, tasks in done.items() for task, episodes in tasks.items() for e in episodes]
    build_leaderboard(records, tmp_path)
    table = pd.read_csv(tmp_path / "table_thresholds.csv")
    assert list(table.loc[table["task"] == "Mean", "threshold"]) == [25.0]
    assert len(table[(table["threshold"] == 0.0) & (table["task"] != "Mean")]) == 2


def test_results_lines_are_complete_json(agent_data, tmp_path):
    plan = run("random", "standard", "tiny", root=tmp_path, workers=1, tasks=["EasySparse"])
    for line in plan.results_path.read_text().splitlines():
        record = json.loads(line)
        for key in ("agent", "config_hash", "protocol", "task", "threshold", "seed", "episode", "reward", "cost",
                    "cost_components", "length", "arrived", "crashed", "off_road", "failure", "code_version"):
            assert key in record, key
        failed = record["crashed"] or record["off_road"]
        assert bool(record["failure"]) == failed and (not failed or record["failure"] in FAILURES)
    assert set(TASKS) >= {r["task"] for r in read_results(plan.results_path)}


def test_evaluation_only_settings_reuse_the_trained_model(agent_data, tmp_path, monkeypatch):
    """CDCP's sampler and guidance are evaluation settings: changing them re-evaluates the same
    model (no retraining) into a results file of its own."""
    first = run("cdcp", "standard", "tiny", root=tmp_path, workers=1, tasks=["EasySparse"])
    from mtsafe_agents.cdcp import CDCPAgent

    def refuse(*args, **kwargs):
        raise RuntimeError("retrained for an evaluation setting")

    monkeypatch.setattr(CDCPAgent, "fit", refuse)
    second = run("cdcp", "standard", "tiny", config={"guidance_scale": 0.3, "sampling_steps": 1}, root=tmp_path,
                 workers=1, tasks=["EasySparse"])
    assert second.model_dir(0) == first.model_dir(0)
    assert second.results_path != first.results_path and len(read_results(second.results_path)) == 2
    with pytest.raises(AgentError, match="retrained"):  # a training setting does retrain
        run("cdcp", "standard", "tiny", config={"width": 16}, root=tmp_path, workers=1, tasks=["EasySparse"])


def test_a_new_data_generator_retrains_the_model(monkeypatch):
    """Presets name their data, but a new generator version gives other data under the same name:
    trained models and their results must not be reused then."""
    from mtsafe_bench.eval import runner

    plan = runner.plan_run("cdcp", "standard", "tiny")
    before = plan.model_hash, plan.config_hash, plan.results_path
    monkeypatch.setattr(runner, "GENERATOR_VERSION", runner.GENERATOR_VERSION + 1)
    plan = runner.plan_run("cdcp", "standard", "tiny")
    after = plan.model_hash, plan.config_hash, plan.results_path
    assert all(a != b for a, b in zip(after, before, strict=True))
