"""The native vector env (`gym.make_vec(..., vectorization_mode="vector_entry_point")`): Gymnasium's
VectorEnv semantics, step for step those of a SyncVectorEnv of the same task, and bad input refused."""

import gymnasium as gym
import numpy as np
import pytest

import mtsafe_bench  # noqa: F401  (registers the tasks)
from mtsafe_bench.sim.vector import SafeDrivingVectorEnv


def assert_same_infos(got: dict, want: dict) -> None:
    """The same keys, masks, values and dtypes (nested dicts alike) as Gymnasium's own batching."""
    assert got.keys() == want.keys()
    for key, value in want.items():
        if isinstance(value, dict):
            assert_same_infos(got[key], value)
        else:
            assert got[key].dtype == value.dtype, key
            np.testing.assert_array_equal(got[key], value)


def test_make_vec_gives_the_native_vector_env_and_matches_sync_through_autoresets():
    native = gym.make_vec("mtsafe_bench/EasyDense-v0", num_envs=3, vectorization_mode="vector_entry_point")
    sync = gym.make_vec("mtsafe_bench/EasyDense-v0", num_envs=3, vectorization_mode="sync")
    assert isinstance(native, SafeDrivingVectorEnv) and native.num_envs == 3
    assert native.observation_space == sync.observation_space and native.action_space == sync.action_space
    observations, infos = native.reset(seed=7)
    expected, sync_infos = sync.reset(seed=7)
    np.testing.assert_array_equal(observations, expected)
    assert_same_infos(infos, sync_infos)
    rng, ends = np.random.default_rng(0), 0
    for _ in range(60):
        actions = rng.uniform(-1, 1, (3, 2))
        got, want = native.step(actions), sync.step(actions)
        for a, b in zip(got[:4], want[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        assert_same_infos(got[4], want[4])
        assert got[4]["cost"].shape == (3,)
        ends += int((got[2] | got[3]).sum())
    assert ends >= 3  # episodes ended and the next ones began, alike in both


@pytest.mark.parametrize("actions", [np.zeros((2, 2)), np.zeros(6), np.full((3, 2), np.nan)])
def test_bad_actions_raise(actions):
    env = gym.make_vec("mtsafe_bench/EasySparse-v0", num_envs=3, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(actions)


def test_a_scene_about_to_reset_ignores_its_action_and_others_are_clipped():
    native = gym.make_vec("mtsafe_bench/EasySparse-v0", num_envs=2, vectorization_mode="vector_entry_point")
    sync = gym.make_vec("mtsafe_bench/EasySparse-v0", num_envs=2, vectorization_mode="vector_entry_point")
    native.reset(seed=3)
    sync.reset(seed=3)
    ended = False
    for _ in range(200):  # full throttle, the wheel turned: the first scene leaves the road
        got = native.step(np.array([[3.0, 2.0], [0.2, 0.0]]))
        want = sync.step(np.array([[1.0, 1.0], [0.2, 0.0]]))
        np.testing.assert_array_equal(got[0], want[0])
        if got[2][0] or got[3][0]:
            ended = True
            break
    assert ended
    got = native.step(np.array([[np.nan, np.nan], [0.2, 0.0]]))  # the first scene resets: its row is unused
    np.testing.assert_array_equal(got[0], sync.step(np.array([[0.0, 0.0], [0.2, 0.0]]))[0])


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
