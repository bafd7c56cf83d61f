"""The benchmarks' diagnostics: the raw points of the scaling curves (benchmarks/imitation_gap.py)
and their figure, the validation curve and the steering probe's fit."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def point(group: str, failed: int) -> dict:
    return {"group": group, "data_failed": 1, "data_episodes": 30, "failed": failed, "episodes": 20,
            "arrived": 20 - failed, "truncated": 0, "reward": 0.5, "reward_interval": [0.4, 0.6]}


def test_points_of_a_call_replace_the_same_calls_and_keep_the_others(tmp_path):
    gap = load("imitation_gap")
    path = tmp_path / "points.jsonl"
    key = {"agent": "mtcdt", "preset": "cpu", "trajectories": 30, "config": {}, "seeds": 1, "select": False,
           "tasks": ["EasyMean"]}
    other = {**key, "trajectories": 100}
    gap.write_points(path, key, [point("Easy (all)", 5)])
    gap.write_points(path, other, [point("Easy (all)", 2)])
    gap.write_points(path, key, [point("Easy (all)", 1)])  # the same point measured again
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    assert sorted((r["trajectories"], r["failed"]) for r in rows) == [(30, 1), (100, 2)]


def test_the_figures_draw_a_series_per_agent_and_setting(tmp_path, capsys):
    gap, figure = load("imitation_gap"), load("scaling_figure")
    path = tmp_path / "points.jsonl"
    base = {"agent": "mtcdt", "preset": "cpu", "config": {}, "seeds": 1, "select": False, "tasks": ["EasyMean"]}
    for n, failed in ((30, 5), (100, 2)):
        gap.write_points(path, {**base, "trajectories": n}, [point("Easy (all)", failed)])
    for steps in (2000, 4000):
        gap.write_points(path, {**base, "trajectories": 100, "config": {"steps": steps}}, [point("Easy (all)", 3)])
    # trained on other tasks: a series of its own, not a second point of the same one
    gap.write_points(path, {**base, "trajectories": 100, "tasks": ["EasyMean", "HardMean"]}, [point("Easy (all)", 4)])
    sys.argv = ["scaling_figure", "--points", str(path), "--out", str(tmp_path)]
    figure.main()
    out = capsys.readouterr().out
    assert (tmp_path / "agent_scaling_data.png").stat().st_size > 0
    assert "agent_scaling_data.png (4 series)" in out  # 8000 steps (the preset's), 2000, 4000; 2 tasks
    assert "agent_scaling_steps.png (1 series)" in out  # mtcdt at 100 trajectories: 2000, 4000, 8000


def test_the_validation_curve_counts_the_episodes_every_file_holds(tmp_path, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    curve = load("validation_curve")
    files = []
    for step, failures in ((3000, 2), (6000, 0)):
        path = tmp_path / f"{step}.jsonl"
        episodes = range(4 if step == 3000 else 3)  # episode 3 only in the first: left out
        records = [{"task": "EasyMean", "threshold": 25.0, "episode": e, "cost": 35.0 * (e < failures), "reward": 100.0,
                    "failure": "off_road_straight" if e < failures else "", "arrived": e >= failures,
                    "truncated": False} for e in episodes]
        path.write_text("".join(json.dumps(r) + "\n" for r in records))
        files.append(f"{step}={path}")
    monkeypatch.setattr(sys, "argv", ["validation_curve.py", *files, "--out", str(tmp_path / "curve.png")])
    curve.main()
    printed = capsys.readouterr().out
    assert "3000 Easy   failed 2/3 = 67%" in printed and "6000 Easy   failed 0/3 = 0%" in printed
    assert (tmp_path / "curve.png").stat().st_size > 0


def test_the_steering_probe_recovers_a_known_control_law():
    probe = load("steering_probe")
    rng = np.random.default_rng(0)
    features = rng.normal(size=(200, 2))
    coef, r2 = probe.fit(features, -0.8 * features[:, 0] - 0.2 * features[:, 1] + 0.05)
    assert np.allclose(coef, [-0.8, -0.2]) and r2 > 0.999


def test_validation_reads_the_setting_of_the_current_configurations_records(tmp_path, monkeypatch):
    """An older selection rule's records stay beside the current ones: validate.py must act as the
    current records report (their snapshot and tuned setting), whichever file sorts first."""
    from mtsafe_bench.eval.results import append_result, model_id
    from mtsafe_bench.eval.runner import plan_run

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    validate = load("validate")
    model = tmp_path / "model"
    model.write_bytes(b"weights")
    current = plan_run("bc-safe", "standard", "tiny", select=True, tune=True).config_hash
    record = {"agent": "bc-safe", "seed": 0, "model_id": model_id(model)}
    append_result(tmp_path / "results" / "standard" / "bc-safe-0000000000000000.jsonl",
                  {**record, "config_hash": "0000000000000000", "snapshot_step": 20, "tuned": {"old": 1}})
    append_result(tmp_path / "results" / "standard" / f"bc-safe-{current}.jsonl",
                  {**record, "config_hash": current, "snapshot_step": 40, "tuned": {"new": 1}})
    assert validate.reported_setting(tmp_path, "bc-safe", 0, model, "tiny") == (40, {"new": 1})
    assert validate.reported_setting(tmp_path, "bc-safe", 1, model, "tiny") == (None, {})


def test_validate_pairs_two_thresholds_on_task_and_episode(tmp_path, capsys):
    """Two evaluations at different thresholds share no (task, threshold, episode) key: they pair on
    task and episode number (the same environment seeds); files with nothing to pair say so."""
    validate = load("validate")

    def write(name, threshold, costs, task="EasyMean"):
        rows = [{"task": task, "threshold": threshold, "episode": 2100 + e, "cost": c, "reward": 100.0,
                 "failure": None, "arrived": True, "truncated": False} for e, c in enumerate(costs)]
        (tmp_path / name).write_text("".join(json.dumps(r) + "\n" for r in rows))
        return tmp_path / name

    low, high = write("a.jsonl", 20.0, [1.0, 2.0, 3.0]), write("b.jsonl", 30.0, [4.0, 6.0, 8.0])
    validate.compare(low, high)
    assert "cost +4.00" in capsys.readouterr().out
    other = write("c.jsonl", 30.0, [1.0], task="HardMean")
    with pytest.raises(SystemExit, match="nothing to pair"):
        validate.compare(low, other)
