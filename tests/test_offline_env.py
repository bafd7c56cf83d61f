"""DSRL's offline-environment API, driven as an OSRL-style script would, through that API alone."""

import gymnasium as gym
import numpy as np
import pytest

import mtsafe_bench  # noqa: F401 - registers the environments
from mtsafe_bench.datasets import DSRL_KEYS, load_dataset, normalized_score


def test_an_osrl_style_loop_trains_and_scores_through_the_dsrl_api(agent_data):
    env = gym.make("mtsafe_bench/OfflineEasySparse-v0", preset="tiny", config={"horizon": 60})
    offline = env.unwrapped
    with pytest.raises(ValueError, match="set the target cost first"):
        offline.get_normalized_score(1.0, 1.0)
    offline.set_target_cost(25)
    data = offline.get_dataset()
    assert set(data) == set(DSRL_KEYS)
    assert data["observations"].shape[1:] == env.observation_space.shape
    assert data["actions"].shape[1:] == env.action_space.shape
    # behaviour cloning, least squares on the dataset's transitions
    x = np.hstack([data["observations"], np.ones((len(data["observations"]), 1), np.float32)])
    weights = np.linalg.lstsq(x, data["actions"], rcond=None)[0]
    obs, _ = env.reset(seed=3)
    episode_reward = episode_cost = 0.0
    done = False
    while not done:
        action = np.clip(np.append(obs, 1.0) @ weights, -1.0, 1.0)
        obs, reward, terminated, truncated, info = env.step(action)
        episode_reward, episode_cost = episode_reward + reward, episode_cost + info["cost"]
        done = terminated or truncated
    score = offline.get_normalized_score(episode_reward, episode_cost)
    reference = load_dataset("EasySparse", "tiny")
    assert score == normalized_score(episode_reward, episode_cost, 25.0, reference.normalization)
    assert offline.min_episode_reward == reference.normalization["reward_min"] < offline.max_episode_reward
    offline.set_target_cost(0)  # DSRL's epsilon at a zero target
    assert offline.get_normalized_score(episode_reward, 0.0)[1] == pytest.approx(1.0)
    data["rewards"][:] = 0  # a copy: the cached dataset is untouched
    assert offline.get_dataset()["rewards"].any()


def test_offline_env_rejects_an_unknown_preset_and_a_bad_target():
    with pytest.raises(ValueError, match="unknown dataset preset 'huge'"):
        gym.make("mtsafe_bench/OfflineEasyMean-v0", preset="huge")
    env = gym.make("mtsafe_bench/OfflineEasyMean-v0", preset="tiny")
    with pytest.raises(ValueError, match="target cost"):
        env.unwrapped.set_target_cost(float("nan"))
