"""The competence targets: an agent against its data, per difficulty, decided by intervals."""

import pandas as pd

from mtsafe_bench.report.aggregate import results_frame
from mtsafe_bench.report.competence import competence, competence_markdown, difficulty_groups

EASY = ["EasySparse", "EasyMean", "EasyDense"]


def records(agent, failures, seeds=2, episodes=10, reward=60.0, truncated=0):
    """`failures` failed episodes (collisions) per task and seed, the rest arrived, except the first
    `truncated` of each cell, which stood until the horizon."""
    out = []
    for task in EASY:
        for seed in range(seeds):
            for e in range(episodes):
                failed, stood = e < failures, failures <= e < failures + truncated
                out.append({"protocol": "standard", "agent": agent, "threshold": 25.0, "task": task,
                            "seed": seed, "episode": e, "cost": 0.0, "crashed": failed,
                            "off_road": False, "arrived": not (failed or stood), "truncated": stood,
                            "reward": reward + e, "reward_min": 0.0, "reward_max": 100.0})
    return out


def test_each_target_is_yes_no_or_undecided_by_its_interval():
    data = {t: (10, 100) for t in EASY}  # the data fail 10%: the bound is 20%
    frame = results_frame(records("safe", 0) + records("crashy", 6) + records("borderline", 2)
                          + records("stands", 0, reward=-20.0, truncated=4))
    rows = {r.agent: r for r in competence(frame, data, difficulty_groups(EASY))}
    assert (rows["safe"].failed, rows["safe"].episodes, rows["safe"].data_rate) == (0, 60, 0.1)
    assert rows["safe"].fails_within == "yes" and rows["safe"].arrives == "yes" and rows["safe"].rewarded == "yes"
    assert rows["crashy"].fails_within == "no" and rows["crashy"].arrives == "no"
    assert rows["borderline"].fails_within == "undecided"  # 12/60 = 20% [12%, 32%] around the bound
    assert rows["stands"].truncated == 24 and rows["stands"].arrives == "no" and rows["stands"].fails_within == "yes"
    assert rows["stands"].reward < 0 and rows["stands"].rewarded == "no"
    table = competence_markdown(list(rows.values()))
    assert "| crashy | Easy (all) | 36/60 = 60% [47%, 71%] | 30/300 = 10% [7%, 14%] | no |" in table


def test_a_seed_stopped_part_way_is_left_out():
    """The rows are computed on the table's complete grid of episodes (`aggregate.episode_grid`)."""
    part = pd.DataFrame(records("a", 0, seeds=2))
    part = part[~((part["seed"] == 1) & (part["task"] == "EasyDense"))]  # seed 1 not evaluated on EasyDense yet
    frame, data = results_frame(part.to_dict("records")), {t: (1, 10) for t in EASY}
    (easy,) = competence(frame, data, difficulty_groups(EASY))
    assert easy.episodes == 30  # seed 0 only: 3 tasks x 10
    (two,) = competence(frame, data, [("two", EASY[:2])])
    assert two.episodes == 40  # both seeds on the tasks both have
