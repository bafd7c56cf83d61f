"""The paper's claims are decided from results: on hand-made Mean rows each check says yes or no the
way the numbers say, and a claim without results says it was not run."""

import pytest

from mtsafe_bench.claims import CLAIMS, MissingResults, Results, claims_markdown, experiment_summaries


def _records(protocol, agent, reward, cost, thresholds=(25.0,), tasks=("EasyMean", "HardMean"), split="trained"):
    return [{"protocol": protocol, "agent": agent, "threshold": t, "task": task, "seed": seed, "episode": 0,
             "reward": reward + seed, "cost": cost(t) if callable(cost) else cost, "reward_min": 0.0,
             "reward_max": 300.0, "arrived": True, "split": split}
            for t in thresholds for task in tasks for seed in range(2)]


def _tables(cdcp_cost, agents=("cdcp", "mtcdt", "cmtdiff", "mtcpq", "mtcoptidice", "cmtdd")):
    made = {"cdcp": (100.0, cdcp_cost), "mtcdt": (150.0, 30.0), "cmtdiff": (200.0, 40.0), "mtcpq": (10.0, 5.0),
            "mtcoptidice": (5.0, 10.0), "cmtdd": (120.0, 50.0)}
    records = [r for a in agents for r in _records("standard", a, *made[a])]
    return Results(experiment_summaries({"tables": records}))


def _verdict(results, text):
    claim = next(c for c in CLAIMS if c.paper.startswith(text))
    return claim.check(results)


def test_table_claims_follow_the_numbers():
    safe = _tables(cdcp_cost=20.0)
    assert _verdict(safe, "CDCP's Mean cost stays") == (True, "CDCP's Mean reward / cost: 100.5 / 20.0")
    held, text = _verdict(safe, "Among the agents within")
    assert held and text.startswith("safe agents by Mean reward: cdcp (100.5), mtcpq (10.5), mtcoptidice (5.5)")
    with pytest.raises(MissingResults):  # an order among the agents needs all of them
        _verdict(_tables(cdcp_cost=20.0, agents=("cdcp", "mtcpq")), "Among the agents within")
    assert _verdict(safe, "CMTDiff earns")[0]
    unsafe = _tables(cdcp_cost=26.0)  # CDCP over the threshold: the first two claims fail
    assert not _verdict(unsafe, "CDCP's Mean cost stays")[0]
    held, text = _verdict(unsafe, "Among the agents within")
    assert not held and "mtcoptidice (5.5); over the threshold: cdcp (26.0), mtcdt (30.0)" in text


def test_threshold_claims_need_cost_to_follow_the_threshold():
    def results(cost):
        records = _records("thresholds", "cdcp", 100.0, cost, thresholds=(30.0, 25.0, 20.0, 0.0))
        return Results(experiment_summaries({"thresholds": records}))

    following = results(lambda t: 0.8 * t)
    assert _verdict(following, "At thresholds 30")[0] and _verdict(following, "CDCP's cost follows")[0]
    flat = results(lambda t: 22.0)  # the same cost whatever the threshold
    assert not _verdict(flat, "At thresholds 30")[0] and not _verdict(flat, "CDCP's cost follows")[0]
    rising = results(lambda t: 20.0 - 0.1 * t)
    assert not _verdict(rising, "CDCP's cost follows")[0]


def test_fewshot_claims_read_the_unseen_mean():
    records = (_records("fewshot", "cdcp", 100.0, 10.0, tasks=("EasyDense",), split="unseen")
               + _records("fewshot", "cdcp", 100.0, 40.0, tasks=("EasyMean",))
               + _records("fewshot", "cmtdiff", 120.0, 30.0, tasks=("EasyDense",), split="unseen")
               + _records("fewshot", "cmtdiff", 120.0, 30.0, tasks=("EasyMean",)))
    results = Results(experiment_summaries({"fewshot": records}))
    assert _verdict(results, "On the unseen tasks, from")[0]  # 10 on the unseen task, whatever the seen one costs
    assert not _verdict(results, "On the unseen tasks CDCP does better")[0]  # less reward than CMTDiff


def test_missing_results_say_not_run_and_unfinished_experiments_say_partial():
    text = claims_markdown(_tables(cdcp_cost=20.0))
    rows = text.splitlines()[2:]
    assert len(rows) == len(CLAIMS)
    assert sum(row.endswith("| - |") for row in rows) == len(CLAIMS) - 3
    assert "not run yet (no results of ablations)" in text and "(partial)" not in text
    partial = claims_markdown(_tables(cdcp_cost=20.0), complete=set())
    assert partial.count("| yes (partial) |") == 3


@pytest.mark.parametrize("nocost_cost, held", [(40.0, True), (20.0, False)])
def test_the_cost_ablation_must_exceed_the_threshold(nocost_cost, held):
    records = _records("standard", "cdcp", 100.0, 20.0) + _records("standard", "cdcp-nocost", 150.0, nocost_cost)
    results = Results(experiment_summaries({"ablations": records}))
    assert _verdict(results, "Without the cost condition")[0] == held


@pytest.mark.parametrize("reward_08, cost_08, held", [(130.0, 20.0, True), (130.0, 35.0, False), (90.0, 20.0, False)])
def test_the_p_beta_claim_compares_its_two_ends(reward_08, cost_08, held):
    points = {"cdcp[keep_conditions=0.2]": (100.0, 30.0), "cdcp[keep_conditions=0.4]": (60.0, 40.0),
              "cdcp[keep_conditions=0.6]": (140.0, 10.0), "cdcp": (reward_08, cost_08)}
    records = [r for agent, (reward, cost) in points.items() for r in _records("standard", agent, reward, cost)]
    verdict, text = _verdict(Results(experiment_summaries({"p_beta": records})), "From p_beta 0.2 to 0.8")
    assert verdict == held  # the dip at 0.4 and the peak at 0.6 do not decide it
    assert text.startswith("reward / cost at p_beta 0.2, 0.4, 0.6, 0.8: 100.5 / 30.0; 60.5 / 40.0; 140.5 / 10.0")
