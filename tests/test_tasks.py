import gymnasium as gym
import pytest

import mtsafe_bench
from mtsafe_bench.sim.tasks import PAPER_COST_THRESHOLDS, SPLITS, TASKS, UnknownTaskError, get_split, get_task


def test_nine_tasks_three_by_three():
    assert len(TASKS) == 9
    assert {t.scenario for t in TASKS.values()} == {"easy", "medium", "hard"}
    assert {t.density_level for t in TASKS.values()} == {"sparse", "mean", "dense"}
    assert [t.index for t in TASKS.values()] == list(range(9))


def test_splits_follow_the_paper():
    assert set(SPLITS["seen"]) == {"EasySparse", "EasyMean", "MediumSparse", "MediumMean", "HardSparse", "HardMean"}
    assert set(SPLITS["unseen"]) == {"EasyDense", "MediumDense", "HardDense"}
    assert set(SPLITS["seen"]) | set(SPLITS["unseen"]) == set(SPLITS["all"])
    assert not set(SPLITS["seen"]) & set(SPLITS["unseen"])
    assert [t.name for t in get_split("unseen")] == list(SPLITS["unseen"])


def test_descriptions_are_distinct_and_name_scenario_and_traffic():
    texts = [t.description for t in TASKS.values()]
    assert len(set(texts)) == 9
    assert "dense traffic" in get_task("HardDense").description
    assert "roundabout" in get_task("HardDense").description
    assert "intersection" in get_task("MediumMean").description


def test_default_threshold_and_paper_thresholds():
    assert all(t.cost_threshold == 25.0 for t in TASKS.values())
    assert PAPER_COST_THRESHOLDS == (30.0, 25.0, 20.0, 0.0)


def test_lookup_is_case_insensitive_and_accepts_gym_ids():
    assert get_task("easysparse").name == "EasySparse"
    assert get_task("mtsafe_bench/HardMean-v0").name == "HardMean"


def test_unknown_task_lists_valid_names():
    with pytest.raises(UnknownTaskError) as info:
        get_task("EasySprase")
    message = str(info.value)
    assert "EasySprase" in message
    for name in TASKS:
        assert name in message
    with pytest.raises(UnknownTaskError, match="valid tasks"):
        mtsafe_bench.make("Nope")
    with pytest.raises(UnknownTaskError, match="valid splits"):
        get_split("unseen_tasks")


def test_all_tasks_registered_with_gymnasium():
    for spec in TASKS.values():
        assert spec.env_id in gym.registry
    env = gym.make("mtsafe_bench:mtsafe_bench/EasySparse-v0")
    assert env.unwrapped.task.name == "EasySparse"
    env.close()
