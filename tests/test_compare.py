"""`run --compare`: a new agent beside published results, only where both are one experiment."""

import pytest

from conftest import SMALL_TASKS
from mtsafe_bench.cli import main
from mtsafe_bench.datasets import GENERATOR_VERSION
from mtsafe_bench.eval.results import read_results
from mtsafe_bench.report.compare import beside, check_design

TASKS = ",".join(SMALL_TASKS)


def test_a_new_agent_is_tabled_beside_published_ones_on_the_same_episodes(agent_data, tmp_path, capsys):
    published = tmp_path / "published"
    assert main(["run", "--agent", "random", "--preset", "tiny", "--tasks", TASKS, "--episodes", "2",
                 "--workers", "1", "--out", str(published)]) == 0
    capsys.readouterr()
    mine = tmp_path / "mine"
    assert main(["run", "--agent", "behavior", "--preset", "tiny", "--tasks", "EasySparse", "--episodes", "2",
                 "--workers", "1", "--out", str(mine), "--compare", str(published / "results")]) == 0
    out = capsys.readouterr().out
    assert "| random" in out and "| behavior" in out
    table = (mine / "compared" / "table_standard.csv").read_text()
    assert "random" in table and "behavior" in table and "EasyDense" not in table  # the new run's tasks only
    # the comparison is on the same episodes: the same environment seeds
    seeds = {(r["agent"], r["task"], r["episode"]): r["env_seed"] for r in read_results(published / "results")}
    for r in read_results(mine / "results"):
        assert seeds[("random", r["task"], r["episode"])] == r["env_seed"]

    # more episodes than the published run holds: refused after the run, nothing mixed
    assert main(["run", "--agent", "behavior", "--preset", "tiny", "--tasks", "EasySparse", "--episodes", "3",
                 "--workers", "1", "--out", str(mine), "--compare", str(published / "results")]) == 2
    assert "random has no result for 1 of this run's 3 episodes" in capsys.readouterr().err


def record(**changes):
    base = {"agent": "cdcp", "protocol": "standard", "preset": "cpu", "task": "EasyMean", "threshold": 25.0,
            "seed": 0, "episode": 0, "generator_version": GENERATOR_VERSION}
    return {**base, **changes}


@pytest.mark.parametrize("published, message", [
    ([record(preset="quick")], "are of preset quick, this run's of 'cpu'"),
    ([record(generator_version=GENERATOR_VERSION - 1)], f"version {GENERATOR_VERSION - 1}, this run's"),
    ([{k: v for k, v in record().items() if k != "generator_version"}], "version unknown"),
    ([record(protocol="fewshot")], "no 'standard' results there"),
])
def test_other_designs_or_data_are_refused_before_any_work(published, message):
    with pytest.raises(ValueError, match=message):
        check_design(published, "standard", "cpu", GENERATOR_VERSION, "raw")


def test_published_rows_are_cut_to_the_new_episodes_and_never_replace_the_new_agent():
    new = [record(agent="mine", episode=0)]
    published = [record(episode=0), record(episode=1), record(agent="mine", episode=0, reward=1.0)]
    assert beside(new, published, "standard", "raw") == [record(episode=0)]
