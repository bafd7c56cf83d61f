"""The paper's claims are decided from results by intervals: on synthetic results a claim whose
interval lies on one side of its boundary reads yes or no, one whose interval straddles it reads
undecided, paired differences use the shared episodes, and a claim without results says it was not
run."""

import numpy as np
import pytest

from mtsafe_bench.common.stats import NO, UNDECIDED, YES
from mtsafe_bench.repro.claims import CLAIMS, Results, claims_markdown, experiment_frames

TASKS = ("EasyMean", "MediumMean", "HardMean")


def _records(protocol, agent, reward, cost, spread=1.0, thresholds=(25.0,), tasks=TASKS, split="trained",
             seeds=3, episodes=6, noise_seed=0):
    """Episodes whose reward and cost are `reward` / `cost(threshold)` plus noise of std `spread`
    (the same noise for every agent with the same `noise_seed`: what shared episodes share)."""
    rng = np.random.default_rng(noise_seed)
    out = []
    for t in thresholds:
        for task in tasks:
            for seed in range(seeds):
                for e in range(episodes):
                    noise = rng.normal(0.0, spread, 2)
                    out.append({"protocol": protocol, "agent": agent, "threshold": t, "task": task, "seed": seed,
                                "episode": e, "reward": reward + 10 * noise[0],
                                "cost": (cost(t) if callable(cost) else cost) + noise[1], "reward_min": 0.0,
                                "reward_max": 300.0, "arrived": True, "crashed": False, "off_road": False,
                                "truncated": False, "split": split})
    return out


def _results(experiment, records):
    return Results(experiment_frames({experiment: records}))


def _decide(results, text):
    claim = next(c for c in CLAIMS if c.paper.startswith(text))
    return claim.check(results)


@pytest.mark.parametrize("cost, spread, expected", [(20.0, 1.0, YES), (30.0, 1.0, NO), (24.5, 8.0, UNDECIDED)])
def test_a_claim_is_yes_no_or_undecided_by_its_interval(cost, spread, expected):
    results = _results("tables", _records("standard", "cdcp", 100.0, cost, spread))
    decision = _decide(results, "CDCP's Mean cost stays")
    assert decision.verdict == expected
    low, high = decision.tests[0].estimate.interval
    assert low < decision.tests[0].estimate.value < high
    if expected == UNDECIDED:
        assert low < 25.0 < high and decision.needed() is not None  # more episodes or seeds would decide it


def test_where_the_training_seeds_disagree_more_episodes_cannot_decide_but_more_seeds_can():
    """Each seed's model sits 6-7 cost from the next and its episodes barely vary: the seeds' interval
    straddles 25 however many episodes each seed gets."""
    records = [r for s, offset in enumerate((-6.0, 0.0, 7.0))
               for r in _records("standard", "cdcp", 100.0, 24.0 + offset, spread=0.2, noise_seed=s)
               if r["seed"] == s]
    decision = _decide(_results("tables", records), "CDCP's Mean cost stays")
    assert decision.verdict == UNDECIDED
    needed = decision.needed()
    assert needed.episodes is None and needed.seeds > 3
    assert "seeds" in claims_markdown(_results("tables", records)).splitlines()[2].split("|")[-2]
    # the same episodes under every seed: the seeds agree, so more episodes would decide it
    first = _records("standard", "cdcp", 100.0, 24.5, spread=8.0, seeds=1)
    same = [{**r, "seed": s} for s in range(3) for r in first]
    needed = _decide(_results("tables", same), "CDCP's Mean cost stays").needed()
    assert needed.episodes > 18


def test_paired_differences_decide_what_unpaired_intervals_cannot():
    """Large per-episode variation shared by both arms (the same traffic): the difference of 5 reward
    is decided only because the arms are compared episode by episode."""
    base = _records("standard", "cdcp-nogradsync", 100.0, 20.0, spread=3.0)
    cdcp = [{**r, "agent": "cdcp", "reward": r["reward"] + 5.0} for r in base]
    results = _results("ablations", base + cdcp)
    decision = _decide(results, "Without gradient loss synchronization")
    assert decision.verdict == YES
    alone = [results.mean("ablations", a, "reward") for a in ("cdcp", "cdcp-nogradsync")]
    assert alone[1].interval[1] > alone[0].interval[0]  # unpaired, their intervals overlap


def test_a_claim_of_several_parts_needs_all_of_them():
    """CMTDiff "earns higher rewards than CMTDD but exceeds the threshold": over the threshold
    alone is not enough."""
    for cmtdiff_reward, expected in ((150.0, YES), (50.0, NO)):
        records = (_records("standard", "cmtdiff", cmtdiff_reward, 35.0)
                   + _records("standard", "cmtdd", 100.0, 35.0, noise_seed=1))
        assert _decide(_results("tables", records), "CMTDiff earns").verdict == expected


def test_threshold_claims_need_cost_to_follow_the_threshold_down_to_near_zero():
    def decide(cost):
        records = _records("thresholds", "cdcp", 100.0, cost, thresholds=(30.0, 25.0, 20.0, 0.0))
        return _decide(_results("thresholds", records), "CDCP's cost follows").verdict

    assert decide(lambda t: 0.8 * t) == YES  # slope 0.8, 0 at threshold 0
    assert decide(lambda t: 22.0) == NO  # the same cost whatever the threshold, and far from 0
    assert decide(lambda t: 0.8 * t + 10.0 * (t == 0)) == NO  # follows, but not near zero at 0


def test_fewshot_claims_read_the_unseen_mean():
    records = (_records("fewshot", "cdcp", 100.0, 10.0, tasks=("EasyDense",), split="unseen")
               + _records("fewshot", "cdcp", 100.0, 40.0, tasks=("EasyMean",))
               + _records("fewshot", "cmtdiff", 120.0, 30.0, tasks=("EasyDense",), split="unseen")
               + _records("fewshot", "cmtdiff", 120.0, 30.0, tasks=("EasyMean",)))
    results = _results("fewshot", records)
    assert _decide(results, "On the unseen tasks, from").verdict == YES  # 10 on the unseen task
    assert _decide(results, "On the unseen tasks CDCP does better").verdict == NO  # less reward than CMTDiff


def test_missing_results_say_not_run_and_unfinished_experiments_say_partial():
    results = _results("tables", _records("standard", "cdcp", 100.0, 20.0))
    text = claims_markdown(results)
    rows = text.splitlines()[2:]
    assert len(rows) == len(CLAIMS)
    assert sum("not run yet" in row for row in rows) == len(CLAIMS) - 1  # the order needs every agent
    assert "(partial)" not in text
    assert claims_markdown(results, complete=set()).count("| yes (partial) |") == 1
