"""What users do to a run: kill it, point it at bad paths, pass bad values, install a broken plug-in."""

import importlib.metadata
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import SMALL_TASKS
from mtsafe_bench import datasets
from mtsafe_bench.cli import main
from mtsafe_bench.datasets import Preset, build
from mtsafe_bench.eval import registry
from mtsafe_bench.eval.results import EPISODE_KEY, append_result, model_id, read_results, record_key, set_aside
from mtsafe_bench.sim.core.kernel_cache import STAMP, drop_stale_kernels

SMALL = Preset(episodes=5, expert_episodes=2, max_steps=25)


def _processes_with(marker: str) -> list[int]:
    """Pids of the live processes whose command line contains `marker`."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = next(line for line in (entry / "status").read_text().splitlines() if line.startswith("State:"))
        except (OSError, StopIteration):
            continue
        if marker in cmdline and "zombie" not in state:
            found.append(int(entry.name))
    return found


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc")
def test_a_killed_run_leaves_no_worker_and_its_rerun_no_duplicate(agent_data, tmp_path, monkeypatch):
    out = tmp_path / "killed-run"
    command = [sys.executable, "-m", "mtsafe_bench.cli", "run", "--agent", "slow_agent:SlowAgent", "--preset", "tiny",
               "--tasks", ",".join(SMALL_TASKS), "--seeds", "2", "--episodes", "3", "--workers", "2", "--out", str(out)]
    env = {**os.environ, "MTSAFE_DATA_DIR": str(agent_data), "PYTHONPATH": str(Path(__file__).parent)}
    parent = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    results = out / "results" / "standard"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not any(read_results(results) if results.exists() else []):
        time.sleep(0.05)
    time.sleep(0.5)  # into the second seed's episodes (40 steps of 50 ms)
    assert parent.poll() is None, "the run ended before it could be killed"
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 5
    while _processes_with(str(out)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _processes_with(str(out)) == [], "a worker outlived its killed parent"
    killed = len(read_results(results))
    assert 0 < killed < 12
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    assert main(command[3:]) == 0
    keys = [record_key(r, EPISODE_KEY) for r in read_results(results)]
    assert len(keys) == len(set(keys)) == 12  # 2 seeds x 2 tasks x 3 episodes, each once


def test_a_results_file_never_holds_an_episode_twice(tmp_path):
    path = tmp_path / "r.jsonl"
    record = {"task": "EasySparse", "threshold": 25.0, "seed": 0, "episode": 3, "reward": 1.0}
    assert append_result(path, record, EPISODE_KEY)
    assert not append_result(path, {**record, "threshold": 25, "reward": 2.0}, EPISODE_KEY)
    with open(path, "a") as handle:  # another writer, and a torn line
        handle.write(json.dumps({**record, "episode": 4}) + "\n" + '{"task": "Eas')
    assert not append_result(path, {**record, "episode": 4}, EPISODE_KEY)
    assert append_result(path, {**record, "episode": 5}, EPISODE_KEY)
    with pytest.warns(UserWarning, match="torn"):
        assert [r["episode"] for r in read_results(path)] == [3, 4, 5]


def test_set_aside_moves_only_the_stale_records_and_keeps_every_other_line(tmp_path):
    path, archive = tmp_path / "r.jsonl", tmp_path / "superseded" / "r.jsonl"
    lines = [json.dumps({"seed": s, "episode": e}) for s, e in ((0, 0), (1, 0), (0, 1))]
    path.write_text("\n".join(lines) + "\n" + '{"seed": 0, "epi')  # and a torn last line
    assert set_aside(path, lambda r: r["seed"] == 0, archive) == 2
    assert path.read_text() == lines[1] + "\n" + '{"seed": 0, "epi'
    assert [json.loads(line) for line in archive.read_text().splitlines()] == [json.loads(lines[0]),
                                                                               json.loads(lines[2])]
    assert set_aside(path, lambda r: r["seed"] == 0, archive) == 0


def test_a_writer_that_waited_on_a_set_aside_writes_to_the_new_file(tmp_path):
    """`set_aside` replaces the file under its lock: an append that waited for the lock must not
    go to the replaced (unlinked) file, or a finished episode would be lost."""
    import threading

    from mtsafe_bench.common.files import atomic_write
    from mtsafe_bench.eval import results

    path = tmp_path / "r.jsonl"
    append_result(path, {"episode": 0})
    fd = results._locked(path)  # what set_aside holds while it rewrites
    writer = threading.Thread(target=append_result, args=(path, {"episode": 1}))
    writer.start()
    time.sleep(0.2)
    atomic_write(path, lambda handle: handle.write(b""))
    os.close(fd)
    writer.join(timeout=10)
    assert [r["episode"] for r in read_results(path)] == [1]


def test_records_of_another_model_are_set_aside_and_played_again(agent_data, tmp_path, monkeypatch):
    """A seed's model trained again (a run resumed elsewhere) is another model: its old records go to
    `superseded/`; records without a model's name (older runs) count as the model found on disk."""
    import mtsafe_bench.eval.evaluation as evaluation
    from mtsafe_bench.eval.runner import run

    plan = run("random", "standard", "tiny", root=tmp_path, workers=1, tasks=SMALL_TASKS)
    model = plan.model_dir(0) / "model"
    original = read_results(plan.results_path)
    assert len(original) == 4 and {r["model_id"] for r in original} == {model_id(model)}
    ran, evaluate = [], evaluation.evaluate_batch
    monkeypatch.setattr(evaluation, "evaluate_batch", lambda agent, slots, *a, **k: (
        ran.extend(slots), evaluate(agent, slots, *a, **k))[1])

    def rewrite(change):  # three of the four episodes finished, as a run stopped part-way leaves them
        plan.results_path.write_text("".join(json.dumps(change(dict(r))) + "\n" for r in original[:3]))

    rewrite(lambda r: {**r, "model_id": "0" * 16})  # played by a model no longer there
    run("random", "standard", "tiny", root=tmp_path, workers=1, tasks=SMALL_TASKS)
    archived = read_results(tmp_path / "superseded" / plan.results_path.relative_to(tmp_path))
    assert len(ran) == 4 and len(archived) == 3 and {r["model_id"] for r in archived} == {"0" * 16}
    again = read_results(plan.results_path)
    assert sorted((r["task"], r["episode"], r["reward"], r["model_id"]) for r in again) == \
        sorted((r["task"], r["episode"], r["reward"], r["model_id"]) for r in original)

    ran.clear()
    rewrite(lambda r: {k: v for k, v in r.items() if k != "model_id"})  # an older run's records
    run("random", "standard", "tiny", root=tmp_path, workers=1, tasks=SMALL_TASKS)
    assert len(ran) == 1 and len(read_results(plan.results_path)) == 4  # the model on disk played them
    ran.clear()
    rewrite(lambda r: {k: v for k, v in r.items() if k != "model_id"})
    model.unlink()
    run("random", "standard", "tiny", root=tmp_path, workers=1, tasks=SMALL_TASKS)  # trained anew
    assert len(ran) == 4 and all("model_id" in r for r in read_results(plan.results_path))


def test_a_killed_collection_resumes_to_the_same_bytes(tmp_path, monkeypatch):
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "whole"))
    whole = build(["EasyMean"], SMALL, workers=1)["EasyMean"]

    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "killed"))
    real, calls = datasets.collection.run_job, []

    def dies_at_the_fourth(job):
        if len(calls) == 3:
            raise KeyboardInterrupt  # as a Ctrl-C or a kill between two episodes
        calls.append(job)
        return real(job)

    with monkeypatch.context() as patch:
        patch.setattr(datasets.collection, "run_job", dies_at_the_fourth)
        with pytest.raises(KeyboardInterrupt):
            build(["EasyMean"], SMALL, workers=1)
    stored = list((tmp_path / "killed" / "partial").rglob("*.npz"))
    assert len(stored) == 3 and not (tmp_path / "killed" / "EasyMean-e5x2m25-s0.npz").exists()
    stored[0].write_bytes(stored[0].read_bytes()[:50])  # one torn by the kill: collected again

    with monkeypatch.context() as patch:
        fresh = []
        patch.setattr(datasets.collection, "run_job", lambda job: fresh.append(job) or real(job))
        resumed = build(["EasyMean"], SMALL, workers=1)["EasyMean"]
    assert len(fresh) == SMALL.episodes + SMALL.expert_episodes - 2
    assert resumed.record["checksum"] == whole.record["checksum"]
    assert all(np.array_equal(resumed.data[k], whole.data[k]) for k in whole.data)
    assert not (tmp_path / "killed" / "partial").exists() or not any((tmp_path / "killed" / "partial").iterdir())


def test_a_rebuilt_cache_file_is_named_with_its_reason(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path))
    build(["EasyMean"], SMALL, workers=1)
    assert "EasyMean-e5x2m25-s0.npz: collecting (missing)" in capsys.readouterr().err
    path = tmp_path / "EasyMean-e5x2m25-s0.npz"
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    build(["EasyMean"], SMALL, workers=1)
    out = capsys.readouterr().err
    assert "EasyMean-e5x2m25-s0.npz: rebuilding (" in out and "-experts" not in out


def test_the_kernels_cache_is_emptied_when_any_kernel_source_changes(tmp_path):
    """numba checks a cached kernel against its own file only; the stamp covers every file."""
    (tmp_path / "lanes.py").write_text("A = 1\n")
    (tmp_path / "search.py").write_text("B = 2\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / "search.neighbours-10.py311.nbi").write_bytes(b"index")
    assert drop_stale_kernels(tmp_path)  # no stamp yet
    assert not any(cache.glob("*.nbi"))
    (cache / "search.neighbours-10.py311.nbi").write_bytes(b"index")
    (cache / "search.neighbours-10.py311.1.nbc").write_bytes(b"code")
    assert not drop_stale_kernels(tmp_path)  # the sources as stamped: the cache stays
    assert len(list(cache.iterdir())) == 3
    (tmp_path / "lanes.py").write_text("A = 3\n")  # another file than the cached kernel's
    assert drop_stale_kernels(tmp_path)
    assert [p.name for p in cache.iterdir()] == [STAMP]


@pytest.mark.parametrize("argv, expected", [
    (["run", "--agent", "behavior", "--out", "/proc/no-such-run"], "--out '/proc/no-such-run' cannot be written"),
    (["run", "--agent", "behavior", "--out", "{file}"], "is a file, not a folder"),
    (["run", "--agent", "behavior", "nonsense-agent"], "unknown agent 'nonsense-agent'"),
    (["run", "--agent", "bc-safe", "--config", "batch_size=abc"], "config key 'batch_size' expects int"),
    (["run", "--agent", "bc-safe", "--config", "batch=3"], "unknown config keys ['batch']"),
    (["run", "--agent", "behavior", "--protocol", "nope"], "unknown protocol 'nope'"),
    (["run", "--agent", "behavior", "--preset", "huge"], "unknown run preset 'huge'"),
    (["run", "--agent", "behavior", "--tasks", "EasySparse,Moon"], "Moon"),
    (["run", "--agent", "behavior", "--episodes", "0"], "--episodes must be at least 1"),
    (["datasets", "build", "--preset", "huge"], "unknown dataset preset 'huge'"),
    (["drive", "--out", "/proc/no-such-folder"], "--out '/proc/no-such-folder' cannot be written"),
    (["reproduce", "--agents", "nonsense"], "agents ['nonsense'] are in none of the experiments"),
    (["reproduce", "--out", "{file}"], "is a file, not a folder"),
    (["reproduce", "--hours", "0"], "--hours must be positive"),
    (["leaderboard", "--results", "/no/such/results"], "does not exist"),
])
def test_bad_input_is_one_line_before_any_work(argv, expected, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setattr(datasets.resume, "run_jobs", lambda *a, **k: pytest.fail("collected before the check"))
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    assert main([arg.replace("{file}", str(a_file)) for arg in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_an_unwritable_data_folder_is_found_before_any_episode(monkeypatch, capsys):
    monkeypatch.setenv("MTSAFE_DATA_DIR", "/proc/nonexistent")
    monkeypatch.setattr(datasets.resume, "run_jobs", lambda *a, **k: pytest.fail("collected before the check"))
    assert main(["run", "--agent", "behavior", "--preset", "tiny"]) == 2
    assert "data folder (MTSAFE_DATA_DIR) '/proc/nonexistent' cannot be written" in capsys.readouterr().err


def test_a_broken_plugin_is_a_warning_and_the_others_still_work(monkeypatch):
    broken = importlib.metadata.EntryPoint("broken", "no_such_module_anywhere", registry.ENTRY_POINT_GROUP)
    real = importlib.metadata.entry_points

    def with_broken(**kw):
        return [*real(**kw), broken] if kw.get("group") == registry.ENTRY_POINT_GROUP else real(**kw)

    monkeypatch.setattr(importlib.metadata, "entry_points", with_broken)
    monkeypatch.setattr(registry, "_discovered", False)
    with pytest.warns(UserWarning, match="'broken'.*no_such_module_anywhere.*ModuleNotFoundError"):
        agents = registry.available_agents()
    assert {"cdcp", "bc-safe", "behavior"} <= set(agents)
    assert registry.get_agent("cdcp").name == "cdcp"


def test_help_and_an_unknown_agent_import_no_agent_module():
    """A typo is reported without importing torch or any agent (under a second, docs/performance.md)."""
    probe = ("import sys; from mtsafe_bench.cli import main; code = main(['run', '--agent', 'nope']); "
             "print(code, sorted(m for m in ('torch', 'highway_env', 'mtsafe_agents.cdcp') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[0] == "2 []" and "unknown agent 'nope'" in out.stderr


def test_every_declared_built_in_agent_is_registered_by_its_module():
    import importlib

    from mtsafe_agents import BUILT_IN

    for name, module in BUILT_IN.items():
        importlib.import_module(module)
        assert registry._REGISTRY[name].cls.__module__ == module
    own = {n for n, e in registry._REGISTRY.items() if e.cls.__module__.startswith("mtsafe_agents.")}
    assert own == set(BUILT_IN)
