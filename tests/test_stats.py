"""The statistics every table and claim rests on: intervals that widen with the seeds' spread,
verdicts that say undecided, Mean rows from one set of episodes, and no mixing of configurations."""

import numpy as np
import pytest

from mtsafe_bench.common.stats import (
    NO,
    UNDECIDED,
    YES,
    all_of,
    design_to_decide,
    episode_interval,
    iqm,
    seed_interval,
    verdict,
)
from mtsafe_bench.eval.evaluation import agent_seed
from mtsafe_bench.report.aggregate import MixedResults, episode_grid, mean_row, results_frame


def test_the_seeds_interval_sees_what_the_episodes_interval_cannot():
    """Two training seeds far apart, episodes within each tight: holding the seeds fixed, the mean is
    precise; resampling them, it is not."""
    rng = np.random.default_rng(0)
    cube = np.stack([rng.normal(m, 0.5, size=(3, 20)) for m in (10.0, 30.0)], axis=1)  # tasks x seeds x episodes
    episode_low, episode_high = episode_interval(cube)
    seeds_low, seeds_high = seed_interval(cube)
    assert episode_low < cube.mean() < episode_high and episode_high - episode_low < 1.0
    assert seeds_low < 12.0 and seeds_high > 28.0
    assert np.isnan(seed_interval(cube[:, :1])).all()  # one seed: no spread to resample
    assert np.isnan(episode_interval(cube[:, :, :1])[0])  # nor one episode per task


def test_iqm_ignores_the_tails():
    assert iqm(np.array([0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 100.0])) == 1.0


def test_verdicts_are_three_valued():
    assert verdict(1.0, 2.0, 3.0, above=False) == YES and verdict(4.0, 5.0, 3.0, above=False) == NO
    assert verdict(2.0, 4.0, 3.0, above=False) == UNDECIDED and verdict(float("nan"), 1.0, 3.0, True) == UNDECIDED
    assert verdict(4.0, 5.0, 3.0, above=True) == YES
    assert all_of([YES, UNDECIDED]) == UNDECIDED and all_of([YES, NO, UNDECIDED]) == NO and all_of([YES]) == YES


def _record(agent, task, seed, episode, arrived=True, config="a"):
    return {"protocol": "standard", "agent": agent, "threshold": 25.0, "task": task, "seed": seed,
            "episode": episode, "reward": 10.0, "cost": 5.0, "reward_min": 0.0, "reward_max": 20.0,
            "arrived": arrived, "crashed": not arrived, "config_hash": config}


def test_the_mean_row_uses_one_set_of_episodes_for_every_statistic():
    """Seed 1 ran on one task only (a partial run): it enters neither the Mean's reward nor its
    arrival rate."""
    records = [_record("x", t, 0, e) for t in ("EasyMean", "HardMean") for e in range(2)]
    records += [_record("x", "EasyMean", 1, e, arrived=False) for e in range(2)]
    row = mean_row(results_frame(records)).iloc[0]
    assert row["arrival"] == 1.0 and row["failure"] == 0.0 and row["episodes"] == 2 and row["seeds"] == 1


def test_a_table_refuses_two_configurations_of_one_agent():
    records = [_record("x", "EasyMean", 0, 0), _record("x", "EasyMean", 0, 1, config="b")]
    with pytest.raises(MixedResults, match="2 configurations of x"):
        results_frame(records)


def test_old_records_get_their_off_road_flag_from_the_cost():
    record = {**_record("x", "EasyMean", 0, 0, arrived=False), "crashed": False,
              "cost_components": {"off_road": 35.0, "collision": 0.0}}
    assert bool(results_frame([record])["failed"].iloc[0])


def test_the_agent_stream_is_not_the_traffic_stream():
    env_seed = 12345
    assert agent_seed(env_seed) == agent_seed(env_seed) != env_seed
    assert np.random.default_rng(agent_seed(env_seed)).random() != np.random.default_rng(env_seed).random()


def test_a_seed_still_being_evaluated_does_not_cut_the_finished_seeds_down_to_its_episodes():
    """Seeds 0 and 1 have 3 episodes on every task, seed 2 only its first (its evaluation runs): the
    grid is seeds 0-1 x 3 episodes, not 3 seeds x 1 episode; with 2 of 3 done, seed 2 stays in."""
    tasks = ("EasyMean", "HardMean")
    records = [_record("x", t, s, e) for t in tasks for s in (0, 1) for e in range(3)]
    records += [_record("x", t, 2, 0, arrived=False) for t in tasks]
    grid = episode_grid(results_frame(records))
    assert sorted(grid["seed"].unique()) == [0, 1] and grid["episode"].nunique() == 3
    records += [_record("x", t, 2, 1, arrived=False) for t in tasks]
    grid = episode_grid(results_frame(records))
    assert sorted(grid["seed"].unique()) == [0, 1, 2] and sorted(grid["episode"].unique()) == [0, 1]


def test_the_design_to_decide_splits_the_interval_into_seeds_and_episodes():
    # episodes only (one seed): half-width 4 at 10 episodes, 2 away from the boundary: 4x the episodes
    assert design_to_decide(27.0, 25.0, (23.0, 31.0), (float("nan"),) * 2, 1, 10).episodes == 40
    # w = 5^2, e = 3^2: the episodes' share (1 + 2/3) e = 15 leaves the seeds 10 of the distance's 25,
    # so the episodes need 30 x 15 / (25 - 10) = 30
    needed = design_to_decide(30.0, 25.0, (27.0, 33.0), (25.0, 35.0), 3, 30)
    assert needed.episodes == 30 and needed.seeds == 3
    # the seeds' 25 - 15 = 10 exceeds the distance's 3^2: no number of episodes; 3 x 25 / 9 -> 9 seeds
    needed = design_to_decide(28.0, 25.0, (25.0, 31.0), (23.0, 33.0), 3, 30)
    assert needed.episodes is None and needed.seeds == 9
    assert design_to_decide(25.0, 25.0, (23.0, 27.0), (22.0, 28.0), 3, 30) is None  # on the boundary
