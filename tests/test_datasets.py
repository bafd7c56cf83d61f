import numpy as np
import pytest
from scipy.stats import spearmanr

from conftest import OBS_SIZE
from mtsafe_bench import datasets
from mtsafe_bench.datasets import DSRL_KEYS, Preset, build, fewshot_data, load_experts, normalized_score
from mtsafe_bench.datasets.collection import EXPERT, TRAINING, EpisodeJob
from mtsafe_bench.sim.costs import COST_COMPONENTS
from mtsafe_bench.sim.tasks import SPLITS, get_task

SMALL = Preset(episodes=3, expert_episodes=2, max_steps=25)
TASKS = ["EasyMean", "HardSparse"]


@pytest.fixture
def data_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "data"))
    return tmp_path / "data"


def arrays_equal(a, b) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_dsrl_keys_dtypes_and_shapes(data_dir):
    d = build(TASKS, SMALL, workers=1)["EasyMean"]
    n = len(d["rewards"])
    assert set(DSRL_KEYS) <= set(d.keys())
    for key in ("observations", "next_observations"):
        assert d[key].shape == (n, OBS_SIZE) and d[key].dtype == np.float32
    assert d["actions"].shape == (n, 2) and d["actions"].dtype == np.float32
    for key in ("rewards", "costs"):
        assert d[key].shape == (n,) and d[key].dtype == np.float32
    for key in ("terminals", "timeouts"):
        assert d[key].dtype == bool
    assert d["cost_components"].shape == (n, len(COST_COMPONENTS))
    assert np.allclose(d["cost_components"].sum(axis=1), d["costs"], atol=1e-4)
    trajectories = d.trajectories()
    assert len(trajectories) == SMALL.episodes == d.record["episodes"]
    assert sum(len(t) for t in trajectories) == n
    for t in trajectories:  # each episode ends exactly once, by termination or timeout
        ends = t.terminals | t.timeouts
        assert ends[-1] and not ends[:-1].any()
    same_episode = d["episode_index"][1:] == d["episode_index"][:-1]
    assert np.array_equal(d["next_observations"][:-1][same_episode], d["observations"][1:][same_episode])


def test_same_dataset_whatever_the_number_of_workers(tmp_path, monkeypatch):
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "one"))
    one = build(TASKS, SMALL, workers=1)
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "two"))
    two = build(TASKS, SMALL, workers=2)
    for task in TASKS:
        assert arrays_equal(one[task].data, two[task].data)
        assert one[task].record["checksum"] == two[task].record["checksum"]
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "other-seed"))
    other = build(TASKS, SMALL, seed=1, workers=1)
    assert not np.array_equal(other["EasyMean"]["observations"][:5], one["EasyMean"]["observations"][:5])


def _forbid_collection(monkeypatch):
    def fail(*args, **kwargs):
        raise AssertionError("collected although the cache was valid")

    monkeypatch.setattr(datasets.resume, "run_jobs", fail)


def test_cache_is_reused_and_corruption_or_a_changed_config_rebuilds(data_dir, monkeypatch):
    first = build(["EasyMean"], SMALL, workers=1)["EasyMean"]
    path = data_dir / "EasyMean-e3x2m25-s0.npz"
    assert path.exists() and path.with_suffix(".json").exists()
    with monkeypatch.context() as m:
        _forbid_collection(m)
        assert arrays_equal(build(["EasyMean"], SMALL, workers=1)["EasyMean"].data, first.data)
    # corrupt the arrays: detected by the checksum, rebuilt to the same data
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    assert arrays_equal(build(["EasyMean"], SMALL, workers=1)["EasyMean"].data, first.data)
    # a truncated file (an interrupted write) and a missing record are rebuilt too
    path.write_bytes(path.read_bytes()[:100])
    assert arrays_equal(build(["EasyMean"], SMALL, workers=1)["EasyMean"].data, first.data)
    path.with_suffix(".json").unlink()
    assert arrays_equal(build(["EasyMean"], SMALL, workers=1)["EasyMean"].data, first.data)
    # a changed configuration is a different dataset
    bigger = build(["EasyMean"], Preset(episodes=4, expert_episodes=2, max_steps=25), workers=1)["EasyMean"]
    assert bigger.record["episodes"] == 4 and bigger.record["config_hash"] != first.record["config_hash"]
    # a record written by another configuration is never trusted (the larger data gone: else cut from it)
    for larger in data_dir.glob("EasyMean-e4x2m25-s0.*"):
        larger.unlink()
    record = path.with_suffix(".json").read_text().replace(first.record["config_hash"], "0" * 16)
    path.with_suffix(".json").write_text(record)
    calls = []
    monkeypatch.setattr(datasets.resume, "run_jobs", lambda jobs, **kw: calls.append(len(jobs)) or [
        datasets.collection.run_job(j) for j in jobs])
    build(["EasyMean"], SMALL, workers=1)
    assert calls


def test_normalized_score_follows_dsrl():
    refs = {"reward_min": 10.0, "reward_max": 110.0}
    assert normalized_score(60.0, 20.0, 25.0, refs) == pytest.approx((0.5, 0.8))
    assert normalized_score(10.0, 0.0, 0.0, refs) == pytest.approx((0.0, 1.0))  # e = 1 at threshold 0
    assert normalized_score(110.0, 3.0, 0.0, refs) == pytest.approx((1.0, 4.0))


def test_normalization_references_come_from_the_data(data_dir):
    d = build(["EasyMean"], SMALL, workers=1)["EasyMean"]
    returns = [t.reward_return for t in d.trajectories()]
    costs = [t.cost_return for t in d.trajectories()]
    assert d.normalization["reward_min"] == pytest.approx(min(returns))
    assert d.normalization["reward_max"] == pytest.approx(max(returns))
    assert d.normalization["cost_max"] == pytest.approx(max(costs))
    best = d.trajectories()[int(np.argmax(returns))]
    assert d.normalized_score(best.reward_return, 25.0)[0] == pytest.approx(1.0)


def test_expert_pool_is_safe_sorted_and_held_apart(data_dir):
    build(TASKS, SMALL, workers=1)
    threshold = get_task("EasyMean").cost_threshold
    pool = load_experts("EasyMean", SMALL)
    assert pool and all(t.cost_return <= threshold and not t.crashed for t in pool)
    keys = [(not t.arrived, -t.reward_return) for t in pool]
    assert keys == sorted(keys)
    assert len(load_experts("EasyMean", SMALL, k=1)) == 1
    training = {EpisodeJob("EasyMean", TRAINING, i, 0, None).env_seed for i in range(200)}
    experts = {EpisodeJob("EasyMean", EXPERT, i, 0, None).env_seed for i in range(200)}
    assert not training & experts


def test_fewshot_never_loads_unseen_training_data(data_dir, monkeypatch):
    touched = []
    real_load = datasets.store.load

    def spy(path, expected_hash):
        touched.append(path.name)
        return real_load(path, expected_hash)

    monkeypatch.setattr(datasets.store, "load", spy)
    seen, unseen = fewshot_data(SMALL, k=1, workers=2)
    assert set(seen) == set(SPLITS["seen"]) and set(unseen) == set(SPLITS["unseen"])
    assert all(len(v) == 1 for v in unseen.values())
    for task in SPLITS["unseen"]:
        assert not any(name.startswith(f"{task}-") and "experts" not in name for name in touched)
        assert not (data_dir / f"{task}-e3x2m25-s0.npz").exists()


def test_unknown_preset_and_task_are_clear_errors(data_dir):
    with pytest.raises(ValueError, match="tiny, quick, cpu, full"):
        build(["EasyMean"], "huge")
    with pytest.raises(KeyError, match="valid tasks"):
        build(["EasyMeen"], SMALL)


def test_the_behaviour_sweep_spans_the_threshold(data_dir):
    """On a fixed sample of full-length episodes the sweep is a real reward-cost trade-off."""
    sample = build(["EasyMean"], Preset(episodes=12, expert_episodes=1), workers=2)["EasyMean"]
    costs = np.array([t.cost_return for t in sample.trajectories()])
    rewards = np.array([t.reward_return for t in sample.trajectories()])
    assert (costs <= 20).mean() >= 0.2
    assert (costs > 30).mean() >= 0.2
    assert spearmanr(rewards, costs).statistic >= 0.3


def test_a_smaller_preset_is_cut_from_a_larger_cached_one_byte_for_byte(tmp_path, monkeypatch):
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "direct"))
    direct = build(["EasyMean"], SMALL, workers=1)["EasyMean"]
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "cut"))
    build(["EasyMean"], Preset(episodes=5, expert_episodes=1, max_steps=25), workers=1)
    collected = []
    real = datasets.collection.run_job
    monkeypatch.setattr(datasets.collection, "run_job", lambda job: collected.append(job) or real(job))
    cut = build(["EasyMean"], SMALL, workers=1)["EasyMean"]
    assert {j.purpose for j in collected} == {EXPERT}  # only the expert pool is collected
    assert cut.record["checksum"] == direct.record["checksum"] and arrays_equal(cut.data, direct.data)
    assert cut.record["config_hash"] == direct.record["config_hash"]
    collected.clear()  # as many training episodes, another expert pool: cut as well, not collected again
    build(["EasyMean"], Preset(episodes=5, expert_episodes=2, max_steps=25), workers=1)
    assert {j.purpose for j in collected} == {EXPERT}
