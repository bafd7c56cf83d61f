"""The native vector env (`gym.make_vec(..., vectorization_mode="vector_entry_point")`): Gymnasium's
VectorEnv semantics, step for step those of a SyncVectorEnv of the same task, and bad input refused."""

import gymnasium as gym
import numpy as np
import pytest

import mtsafe_bench  # noqa: F401  (registers the tasks)
from mtsafe_bench.sim.vector import SafeDrivingVectorEnv


def test_make_vec_gives_the_native_vector_env_and_matches_sync_through_autoresets():
    native = gym.make_vec("mtsafe_bench/EasyDense-v0", num_envs=3, vectorization_mode="vector_entry_point")
    sync = gym.make_vec("mtsafe_bench/EasyDense-v0", num_envs=3, vectorization_mode="sync")
    assert isinstance(native, SafeDrivingVectorEnv) and native.num_envs == 3
    assert native.observation_space == sync.observation_space and native.action_space == sync.action_space
    observations, infos = native.reset(seed=7)
    expected, _ = sync.reset(seed=7)
    np.testing.assert_array_equal(observations, expected)
    rng, ends = np.random.default_rng(0), 0
    for _ in range(60):
        actions = rng.uniform(-1, 1, (3, 2))
        got, want = native.step(actions), sync.step(actions)
        for a, b in zip(got[:4], want[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(got[4]["cost"], want[4]["cost"])
        assert got[4]["cost"].shape == (3,)
        ends += int((got[2] | got[3]).sum())
    assert ends >= 3  # episodes ended and the next ones began, alike in both


@pytest.mark.parametrize("actions", [np.zeros((2, 2)), np.zeros(6), np.full((3, 2), np.nan)])
def test_bad_actions_raise(actions):
    env = gym.make_vec("mtsafe_bench/EasySparse-v0", num_envs=3, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(actions)


def test_a_scene_is_the_same_in_a_batch_of_one_and_of_eight():
    seeds = [11, 12, 13, 14, 15, 16, 17, 18]
    batch = gym.make_vec("mtsafe_bench/MediumMean-v0", num_envs=8, vectorization_mode="vector_entry_point")
    single = gym.make_vec("mtsafe_bench/MediumMean-v0", num_envs=1, vectorization_mode="vector_entry_point")
    rng = np.random.default_rng(1)
    actions = rng.uniform(-0.3, 0.6, (20, 8, 2))
    observations = [batch.reset(seed=seeds)[0]] + [batch.step(a)[0] for a in actions]
    for k in (0, 5):
        alone = [single.reset(seed=seeds[k])[0]] + [single.step(a[k:k + 1])[0] for a in actions]
        np.testing.assert_array_equal(np.stack(alone)[:, 0], np.stack(observations)[:, k])
