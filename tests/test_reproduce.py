"""`mtsafe-bench reproduce`: the jobs (one per model, shared by the protocols that evaluate it), the
dry run, a smoke run end to end with its leaderboard, resume, and the Ray backend."""

import json
import shutil
import time

import pytest

from mtsafe_bench.cli import main
from mtsafe_bench.eval.results import cpu_model, read_results
from mtsafe_bench.repro.estimates import busy_seconds
from mtsafe_bench.repro.experiments import TABLE_AGENTS
from mtsafe_bench.repro.jobs import plan_jobs, protocol_episodes
from mtsafe_bench.repro.records import experiment_records, finished_jobs
from mtsafe_bench.repro.reproduce import reproduce
from mtsafe_bench.sim.tasks import TASKS


def test_jobs_cover_every_experiment_and_train_each_model_once():
    jobs = plan_jobs("cpu")
    labels = [job.label for job in jobs]
    assert len(labels) == len(set(labels))
    by_label = {job.label: job for job in jobs}
    # standard and thresholds share the model; p_beta 0.8 is plain cdcp; few-shot trains on seen tasks only
    assert [e for e, _ in by_label["cdcp s0"].evaluations] == ["tables", "thresholds", "ablations", "p_beta"]
    assert "cdcp[keep_conditions=0.8] s0" not in by_label and "cdcp[keep_conditions=0.2] s1" in by_label
    assert "cdcp[keep_conditions=0.2] s2" not in by_label and "cdcp s2" in by_label  # p_beta: 2 seeds at cpu
    assert "cdcp-nogradsync s2" in by_label  # the ablations: the paper's 3
    fewshot = [job for job in jobs if ("fewshot", "fewshot") in job.evaluations]
    assert {job.agent for job in fewshot} == {"cdcp", "cmtdiff"} and all(len(j.evaluations) == 1 for j in fewshot)
    # 6 table agents, the 2 few-shot models and 3 ablations x 3 seeds; 3 other p_betas x 2 seeds (at cpu)
    assert len(jobs) == (len(TABLE_AGENTS) + 2 + 3) * 3 + 3 * 2
    assert {job.seed for job in fewshot} == {0, 1, 2}
    # seed by seed, in experiment order within a seed: a stopped run has every experiment's seed 0
    assert [job.seed for job in jobs] == sorted(job.seed for job in jobs)
    assert [job.label for job in jobs[:3]] == ["cdcp s0", "mtcpq s0", "mtcoptidice s0"]
    assert len(plan_jobs("paper")) == (len(TABLE_AGENTS) + 2 + 3 + 3) * 3
    assert len(plan_jobs("cpu", seeds=1)) == len(TABLE_AGENTS) + 2 + 3 + 3
    with pytest.raises(ValueError, match="unknown experiments"):
        plan_jobs("cpu", ["table"])
    with pytest.raises(ValueError, match="unknown reproduce preset"):
        plan_jobs("huge")


def test_wall_time_is_the_union_of_the_jobs_intervals():
    log = [{"finished_unix": 10.0, "seconds": 10.0}, {"finished_unix": 15.0, "seconds": 10.0},  # overlap: 0-15
           {"finished_unix": 100.0, "seconds": 20.0}, {"finished_unix": 90.0, "seconds": 5.0}]  # a gap, one inside
    assert busy_seconds(log) == 15.0 + 20.0
    # a job killed at 130 (last beat) after starting at 95: its 30 s from 100 on count; beats of one
    # job's start are one interval, a restart of the same job is another
    activity = [{"job": "a s0", "start_unix": 95.0, "beat_unix": t} for t in (95.0, 130.0, 110.0)]
    activity += [{"job": "a s0", "start_unix": 200.0, "beat_unix": t} for t in (200.0, 203.0)]
    assert busy_seconds(log, activity) == 15.0 + 50.0 + 3.0
    # a job paused (SIGSTOP) from 400 to 1000 and finished at 1030: its beats say it ran 100 + 30 s,
    # though the job log says it took 730 s
    paused = [{"job": "b s0", "start_unix": 300.0, "beat_unix": t} for t in (300.0, 340.0, 400.0, 1000.0, 1030.0)]
    finished = {"job": "b s0", "finished_unix": 1030.0, "seconds": 730.0}
    assert busy_seconds([finished], paused) == 100.0 + 30.0
    assert busy_seconds([finished]) == 730.0  # without beats, the logged seconds


def test_a_running_job_beats_until_it_ends(tmp_path):
    """The activity log has a beat at the start, beats while the job runs and one at its end."""
    from mtsafe_bench.eval.results import read_results
    from mtsafe_bench.repro.reproduce import _Heartbeat

    log = tmp_path / "activity.jsonl"
    with _Heartbeat(log, "cdcp s0", every=0.05) as heartbeat:
        time.sleep(0.3)
    beats = read_results(log)
    assert {b["job"] for b in beats} == {"cdcp s0"} and {b["start_unix"] for b in beats} == {heartbeat.start}
    assert len(beats) >= 4  # start, several while running, end
    assert busy_seconds([], beats) >= 0.3


def test_an_experiment_reads_only_its_current_configuration():
    """Results of a superseded setting (same label, older config hash) and the same agent's curves
    under another protocol's model stay out of the tables; the current results and curves go in."""
    from mtsafe_bench.eval.runner import plan_run

    plan = plan_run("cdcp", "standard", "smoke", select=True, tune=True)
    current, curves = plan.config_hash, plan.curves_hash
    fewshot = plan_run("cdcp", "fewshot", "smoke", select=True, tune=True).curves_hash
    assert len({current, curves, fewshot}) == 3

    def record(config_hash, protocol="standard", seed=0, **extra):
        return {"agent": "cdcp", "config_hash": config_hash, "protocol": protocol, "seed": seed, "episode": 0,
                **extra}

    records = [record(current), record("superseded"), record(curves, train_step=10),
               record(fewshot, protocol="fewshot", train_step=10), record(current, protocol="thresholds"),
               {**record(current), "agent": "cmtdiff"}, record(current, train_step=10), record(curves)]
    assert experiment_records(records, "tables", "smoke") == [records[0], records[2]]


def test_the_front_page_names_each_seeds_selected_step():
    from mtsafe_bench.repro.front_page import selection_lines

    def record(seed, protocol="standard", **extra):
        return {"agent": "cdcp", "protocol": protocol, "seed": seed, **extra}

    records = [record(0, train_step=1000), record(0, train_step=3000), record(0, snapshot_step=1000),
               record(1, train_step=3000), record(1, snapshot_step=3000),
               record(0, "fewshot", train_step=2000), record(0, "fewshot", snapshot_step=2000)]
    lines = selection_lines({"tables": records[:5], "fewshot": records[5:]})
    assert "| cdcp | all tasks | 1000 of 3000 | 3000 of 3000 |" in lines
    assert "| cdcp | seen tasks | 2000 of 2000 |  |" in lines
    assert selection_lines({"tables": [record(0, train_step=1000)]}) == []  # nothing reported yet


def test_experiments_with_fewer_episodes_read_only_theirs(monkeypatch):
    """With EVALUATION_EPISODES of, say, Tables I-II 3, Table III 2 per threshold and the figures 6,
    CDCP's standard results serve Tables I-II and the figures, so its job runs the most and each
    experiment reads only its own episodes."""
    import mtsafe_bench.repro.jobs as jobs
    from mtsafe_bench.eval.runner import plan_run

    monkeypatch.setitem(jobs.EVALUATION_EPISODES, "cpu", {"tables": 3, "thresholds": 2, "ablations": 6,
                                                               "p_beta": 6})
    cdcp = next(j for j in plan_jobs("cpu") if j.label == "cdcp s0")
    assert protocol_episodes(cdcp, "cpu") == {"standard": 6, "thresholds": 2}
    nocost = next(j for j in plan_jobs("cpu") if j.label == "cdcp-nocost s0")
    assert protocol_episodes(nocost, "cpu") == {"standard": 6}
    current = plan_run("cdcp", "standard", "cpu", select=True, tune=True).config_hash
    records = [{"agent": "cdcp", "config_hash": current, "protocol": "standard", "seed": 0, "episode": e}
               for e in range(6)]
    assert [r["episode"] for r in experiment_records(records, "tables", "cpu")] == [0, 1, 2]
    assert len(experiment_records(records, "ablations", "cpu")) == 6


def test_a_job_logged_under_a_superseded_configuration_is_not_finished():
    from mtsafe_bench.eval.runner import plan_run

    jobs = [j for j in plan_jobs("smoke", ["tables"]) if j.agent == "cdcp"]
    current = [str(plan_run("cdcp", p, "smoke", select=True, tune=True).results_path) for _, p in jobs[0].evaluations]
    log = [{"job": jobs[0].label, "results": ["runs/x/results/standard/cdcp-0123456789abcdef.jsonl"]}]
    assert finished_jobs(jobs, "smoke", log) == set()
    log.append({"job": jobs[0].label, "results": current})
    assert finished_jobs(jobs, "smoke", log) == {jobs[0].label}


def test_the_estimate_takes_the_episode_lengths_a_run_has_measured(tmp_path):
    """A model that stands until the horizon evaluates 1000-step episodes: once a run has some, the
    dry run assumes them for the agent's other jobs (its label's, else its class's: CDCP's ablations)."""
    from mtsafe_bench.eval.results import append_result
    from mtsafe_bench.repro.estimates import EPISODE_STEPS, episode_lengths, estimate_seconds

    for length in (900, 1100):
        append_result(tmp_path / "results" / "standard" / "cdcp-x.jsonl", {"agent": "cdcp", "length": length})
    lengths = episode_lengths(tmp_path)
    assert lengths == {"cdcp": 1000.0, "CDCPAgent": 1000.0}
    job = next(j for j in plan_jobs("cpu") if j.label == "cdcp-nocost s0")
    default, measured = estimate_seconds(job, "cpu")["eval_s"], estimate_seconds(job, "cpu", None, lengths)["eval_s"]
    assert measured == pytest.approx(default * 1000 / EPISODE_STEPS)
    # the job's own results configuration first: an evaluation-only change leaves older episodes beside
    from mtsafe_bench.repro.jobs import job_plan

    plan = job_plan(job.agent, dict(job.config), job.evaluations[0][1], "cpu", None)
    append_result(tmp_path / "results" / "standard" / "cdcp-nocost-y.jsonl",
                  {"agent": "cdcp-nocost", "length": 200, "config_hash": plan.config_hash})
    own = estimate_seconds(job, "cpu", None, episode_lengths(tmp_path))["eval_s"]
    assert own == pytest.approx(default * 200 / EPISODE_STEPS)


def test_the_estimate_counts_only_the_episodes_a_run_has_not_recorded(tmp_path):
    """A resumed job costs what is left: its own protocol's records and those another protocol ran
    with the same model and settings (Table III's threshold 25 repeats Tables I-II's) come off."""
    from mtsafe_bench.eval.results import append_result
    from mtsafe_bench.repro.estimates import estimate_seconds
    from mtsafe_bench.repro.jobs import job_plan

    job = next(j for j in plan_jobs("cpu") if j.label == "mtcdt s0")
    plans = {protocol: job_plan(job.agent, dict(job.config), protocol, "cpu", tmp_path)
             for _, protocol in job.evaluations}
    assert set(plans) == {"standard", "thresholds"}

    def left() -> float:
        return estimate_seconds(job, "cpu", tmp_path)["eval_s"]

    full = left()
    record = {"agent": "mtcdt", "preset": "cpu", "seed": 0, "task": "EasyMean", "threshold": 25.0}
    append_result(plans["standard"].results_path, {**record, "episode": 0})
    one = full - left()
    assert one > 0
    for e in range(1, 4):
        append_result(plans["standard"].results_path, {**record, "episode": e})
    append_result(plans["standard"].results_path, {**record, "episode": 0, "seed": 1})  # another seed's
    assert left() == pytest.approx(full - 4 * one)
    append_result(plans["thresholds"].results_path, {**record, "episode": 0})  # the same episode: counted once
    append_result(plans["thresholds"].results_path, {**record, "episode": 5, "threshold": 0.0})
    assert left() == pytest.approx(full - 5 * one)
    tuning = {**record, "episode": 2000}
    append_result(plans["standard"].tuning_path, {**tuning, "setting": {"target_return_factor": 9.0}})  # off the grid
    assert left() == pytest.approx(full - 5 * one)
    append_result(plans["standard"].tuning_path, {**tuning, "setting": plans["standard"].tuning_grid[1]})
    assert left() == pytest.approx(full - 6 * one)


def test_the_dry_run_scales_its_estimate_by_this_machines_finished_jobs():
    from mtsafe_bench.repro.estimates import machine_factor, machines_line

    log = [{"job": "cdcp s0", "seconds": 300.0, "estimate_s": 100.0, "machine": "Slow CPU"},
           {"job": "mtcpq s0", "seconds": 100.0, "estimate_s": 100.0, "machine": "Slow CPU"},
           {"job": "cdcp s1", "seconds": 500.0, "estimate_s": 1000.0, "machine": "Fast CPU"},
           {"job": "cdcp s3", "seconds": 3.0, "estimate_s": 2000.0, "machine": "Fast CPU"},  # found done: ignored
           {"job": "cdcp s2", "seconds": 999.0}]  # logged before machines were: counted by neither
    assert machine_factor(log, "Slow CPU") == (2.0, 2)
    assert machine_factor(log, "Slow CPU", "CDCPAgent") == (3.0, 1)  # the class's own jobs where it has some
    assert machine_factor(log, "Slow CPU", "CMTDDAgent") == (2.0, 2)  # else every job's
    assert machine_factor([*log, {"job": "retired s0", "seconds": 1.0, "estimate_s": 1.0, "machine": "Fast CPU"}],
                          "Fast CPU", "CDCPAgent") == (0.5, 1)
    assert machine_factor(log, "Fast CPU") == (0.5, 1)
    assert machine_factor(log, "Other CPU") == (1.0, 0)
    assert machines_line(log) == "Fast CPU (2 jobs), Slow CPU (2 jobs), an unrecorded CPU (1 job)"
    found_done = {"job": "cdcp s0", "seconds": 2.0, "estimate_s": 100.0, "machine": "Fast CPU"}  # a rerun's entry
    resumed = {"job": "mtcpq s0", "seconds": 900.0, "estimate_s": 100.0, "machine": "Fast CPU"}  # most work there
    assert machines_line([*log, found_done, resumed]) == ("Fast CPU (3 jobs), Slow CPU (1 job), "
                                                          "an unrecorded CPU (1 job)")
    newer = [{"job": f"cdcp s{i}", "seconds": 100.0, "estimate_s": 100.0, "machine": "Slow CPU"} for i in range(4)]
    assert machine_factor([*log, *newer], "Slow CPU", "CDCPAgent") == (1.0, 4)  # the latest jobs only


def test_the_power_lines_say_what_deciding_a_claim_would_take():
    from mtsafe_bench.common.stats import Needed
    from mtsafe_bench.repro.front_page import power_text

    assert power_text(None, 10, 60.0) == ""
    assert power_text(Needed(15, 3), 10, 60.0) == "; ~15 would decide it (~5 min of one core per arm)"
    assert power_text(Needed(None, 7), 10, 60.0).endswith("the training seeds disagree); ~7 training seeds would "
                                                          "decide it")
    assert "out of reach" in power_text(Needed(505_621_312, 50_000_000), 10, 60.0)


def test_dry_run_lists_jobs_and_costs_without_running(capsys, tmp_path):
    assert main(["reproduce", "--preset", "cpu", "--dry-run", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "cmtdd s2" in printed and "39 jobs of 5 experiments" in printed and "estimated" in printed
    assert not any(tmp_path.iterdir())
    # a model already trained under --out costs no training in the estimate
    from mtsafe_bench.eval.runner import plan_run

    model = plan_run("cmtdd", "standard", "cpu", root=tmp_path).model_dir(2) / "model"
    model.mkdir(parents=True)
    assert main(["reproduce", "--preset", "cpu", "--dry-run", "--out", str(tmp_path), "--agents", "cmtdd"]) == 0
    printed = capsys.readouterr().out.splitlines()
    lines = {line.split(" train")[0].strip(): line for line in printed if " train ~" in line}
    assert "train ~   0.0 min" in lines["cmtdd s2"] and "train ~   0.0 min" not in lines["cmtdd s1"]
    # a job the job log calls finished costs nothing more
    from mtsafe_bench.eval.results import append_result
    from mtsafe_bench.repro.jobs import JOB_LOG, job_plan

    written = [str(job_plan("cmtdd", {}, protocol, "cpu", tmp_path).results_path)
               for protocol in ("standard", "thresholds")]
    append_result(tmp_path / JOB_LOG, {"job": "cmtdd s0", "results": written, "seconds": 1.0})
    assert main(["reproduce", "--preset", "cpu", "--dry-run", "--out", str(tmp_path), "--agents", "cmtdd"]) == 0
    printed = capsys.readouterr().out
    assert "3 jobs of 5 experiments, 1 finished" in printed
    states = [line.split()[2] for line in printed.splitlines() if line.startswith("cmtdd s")]
    assert states == ["finished", "train", "train"]
    for seed in (1, 2):  # every job finished: nothing to estimate
        append_result(tmp_path / JOB_LOG, {"job": f"cmtdd s{seed}", "results": written, "seconds": 1.0})
    assert main(["reproduce", "--preset", "cpu", "--dry-run", "--out", str(tmp_path), "--agents", "cmtdd"]) == 0
    assert "3 jobs of 5 experiments, all finished: nothing left to run" in capsys.readouterr().out


@pytest.fixture(scope="module")
def nine_tasks(shared_data_dir):
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MTSAFE_DATA_DIR", str(shared_data_dir))
        from mtsafe_bench.datasets import build

        build(list(TASKS), "tiny", workers=1)
    return shared_data_dir


def test_smoke_reproduction_writes_tables_and_curves_and_resumes(nine_tasks, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(nine_tasks))
    args = ["reproduce", "--preset", "smoke", "--only", "tables,ablations", "--agents", "cdcp,cdcp-nocost,mtcpq",
            "--workers", "1", "--out", str(tmp_path / "run")]
    assert main(args) == 0
    board = tmp_path / "run" / "leaderboard"
    for experiment in ("tables", "ablations"):
        assert (board / experiment / "table_standard.md").exists()
        assert (board / experiment / "figures" / "standard_training_curves.png").exists()
    tables = (board / "tables" / "table_standard.md").read_text()
    assert "cdcp reward" in tables and "mtcpq reward" in tables and "cdcp-nocost" not in tables
    records = read_results(tmp_path / "run" / "results")
    assert {r["agent"] for r in records} == {"cdcp", "cdcp-nocost", "mtcpq"}
    # the planners' evaluation-only settings were tuned, MTCPQ has none
    assert {r["agent"] for r in records if "tuned" in r} == {"cdcp", "cdcp-nocost"}
    tuning = sorted((tmp_path / "run" / "tuning").glob("*.jsonl"))
    # the front page: how it was made, the claims checked where their results exist
    readme = (board / "README.md").read_text()
    # of the 3 models only cdcp-nocost ran every evaluation it has in the whole reproduction: the
    # others' threshold evaluations were not asked for
    assert "jobs finished: 1 of 14" in readme and "`tables/table_standard.md`" in readme
    claim_rows = [line for line in readme.splitlines() if line.startswith("| tables |")]
    assert len(claim_rows) == 3 and "cdcp's Mean cost at 25 " in claim_rows[0]
    # one seed, one episode per task: no interval, so nothing is decided (2 of the 6 table agents ran)
    assert "[nan, nan]" in claim_rows[0] and claim_rows[0].endswith("| undecided (partial) | - |")
    assert "not run yet (no results of fewshot)" in readme
    assert "## Selected models" in readme and "| cdcp | all tasks | " in readme
    # each agent against its data, per difficulty, from the run's dataset cards
    assert "## Competence" in readme and "| cdcp | Easy (all) | " in readme and "| mtcpq | Hard (all) | " in readme
    assert "failures" in (tmp_path / "run" / "dataset_cards.csv").read_text()
    assert "one budget for every agent" in readme and "mtcpq: nothing evaluation-only" in readme
    sizes = {p: p.stat().st_size for p in (tmp_path / "run" / "results").rglob("*.jsonl")}
    models = {p: p.stat().st_mtime_ns for p in (tmp_path / "run").rglob("model")}
    assert main(args) == 0  # resumed: nothing is trained or evaluated again
    assert sizes == {p: p.stat().st_size for p in (tmp_path / "run" / "results").rglob("*.jsonl")}
    assert models == {p: p.stat().st_mtime_ns for p in (tmp_path / "run").rglob("model")}
    jobs_log = read_results(tmp_path / "run" / "jobs.jsonl")
    assert len(jobs_log) == 6  # each job logged once per run, with the CPU it ran on and its estimate
    assert all(j["machine"] == cpu_model() and j["estimate_s"] >= 0 for j in jobs_log)
    assert f"the finished jobs ran on {cpu_model()} (3 jobs)" in (board / "README.md").read_text()
    (board / "README.md").unlink()
    (board / "tables" / "table_of_superseded_results.md").write_text("stale")
    assert main([*args, "--tables-only"]) == 0  # the leaderboard again, from the results alone
    assert "jobs finished: 1 of 14" in (board / "README.md").read_text()
    # an experiment's folder is generated whole: an earlier build's files do not survive it
    assert (board / "tables" / "table_standard.md").exists()
    assert not (board / "tables" / "table_of_superseded_results.md").exists()
    assert len(read_results(tmp_path / "run" / "jobs.jsonl")) == 6
    # the published raw records: the same tables again from them alone, and a resume on a fresh run
    # folder (no models, as on a new machine) that redoes nothing
    raw = board / "raw"
    assert {p: p.stat().st_size for p in (raw / "results").rglob("*.jsonl")} == {
        raw / p.relative_to(tmp_path / "run"): n for p, n in sizes.items()}
    assert (raw / "jobs.jsonl").read_text() == (tmp_path / "run" / "jobs.jsonl").read_text()
    assert (raw / "dataset_cards.csv").read_text() == (tmp_path / "run" / "dataset_cards.csv").read_text()
    assert [(raw / "tuning" / p.name).read_text() for p in tuning] == [p.read_text() for p in tuning] != []
    assert "`raw/`: the raw results" in (board / "README.md").read_text()
    again = tmp_path / "again"
    assert main([*args[:-2], "--out", str(raw), "--leaderboard", str(again), "--tables-only"]) == 0
    for table in ("tables/table_standard.csv", "ablations/table_standard.csv"):
        assert (again / table).read_text() == (board / table).read_text()
    assert (again / "raw" / "jobs.jsonl").read_text() == (raw / "jobs.jsonl").read_text()
    # rebuilt in place, from its own raw records, which stay
    assert main([*args[:-2], "--out", str(raw), "--leaderboard", str(board), "--tables-only"]) == 0
    assert {p: p.stat().st_size for p in (raw / "results").rglob("*.jsonl")} == {
        raw / p.relative_to(tmp_path / "run"): n for p, n in sizes.items()}
    fresh = tmp_path / "fresh"
    shutil.copytree(raw, fresh)
    assert main([*args[:-2], "--out", str(fresh)]) == 0
    assert not list(fresh.rglob("model"))  # every job was finished: nothing trained
    assert {p: p.stat().st_size for p in (fresh / "results").rglob("*.jsonl")} == {
        fresh / p.relative_to(tmp_path / "run"): n for p, n in sizes.items()}


def test_the_datasets_are_collected_once_before_any_job_starts(monkeypatch, tmp_path):
    import mtsafe_bench.repro.reproduce as module

    calls = []
    monkeypatch.setattr(module, "collect_datasets", lambda preset, root, workers: calls.append(("collect", preset)))
    monkeypatch.setattr(module, "run_job", lambda job, preset, root: calls.append(("job", job.label))
                        or {"job": job.label, "results": [], "seconds": 0.0})
    reproduce("smoke", tmp_path, workers=1, experiments=["tables"], agents=["mtcdt", "cmtdd"])
    assert calls == [("collect", "smoke"), ("job", "mtcdt s0"), ("job", "cmtdd s0")]


def test_ray_backend_runs_the_same_jobs(nine_tasks, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(nine_tasks))  # the local instance's workers inherit it
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        done = reproduce("smoke", tmp_path / "ray", backend="ray", experiments=["tables"], agents=["mtcpq"])
    finally:
        ray.shutdown()
    assert [d["job"] for d in done] == ["mtcpq s0"]
    records = read_results(tmp_path / "ray" / "results" / "standard")
    assert len({r["task"] for r in records}) == 9 and {r["agent"] for r in records} == {"mtcpq"}


def test_older_results_are_read_never_mixed_and_leaky_fewshot_selection_is_named():
    """The published records of an older data generator still build their front page, which says so;
    current results replace them whole; few-shot results selected on the unseen tasks are flagged."""
    from dataclasses import replace

    from mtsafe_bench.datasets import GENERATOR_VERSION
    from mtsafe_bench.repro.jobs import job_plan
    from mtsafe_bench.repro.records import match_experiment

    plan = job_plan("cdcp", {}, "standard", "cpu")
    old = [{"agent": "cdcp", "config_hash": replace(plan, generator_version=5, tune=False).config_hash,
            "protocol": "standard", "seed": 0, "episode": 0}]
    matched = match_experiment(old, "tables", "cpu")
    assert matched.generator_version == 5 and matched.records == old
    assert not matched.selected_on_unseen and not matched.tuned  # older results: never tuned
    new = [{**old[0], "config_hash": plan.config_hash, "episode": 1}]
    matched = match_experiment(old + new, "tables", "cpu")
    assert matched.generator_version == GENERATOR_VERSION and matched.records == new and matched.tuned
    fewshot = job_plan("cdcp", {}, "fewshot", "cpu")
    assert replace(fewshot, seen_only_selection=False).config_hash != fewshot.config_hash
    leaky = [{**old[0], "protocol": "fewshot",
              "config_hash": replace(fewshot, generator_version=5, seen_only_selection=False, tune=False).config_hash}]
    assert match_experiment(leaky, "fewshot", "cpu").selected_on_unseen


def test_results_of_an_older_tuning_grid_are_read_whole_until_the_current_grid_tuned_some():
    """The published results tuned on the six-candidate grid keep building their front page beside
    an untuned agent's (whose hashes no grid changes); one planner result of today's grid replaces
    the old planners' (never mixed)."""
    from dataclasses import replace

    from mtsafe_bench.eval.tuning import GRID_VERSION
    from mtsafe_bench.repro.jobs import job_plan
    from mtsafe_bench.repro.records import match_experiment

    cdcp, mtcpq = job_plan("cdcp", {}, "standard", "cpu"), job_plan("mtcpq", {}, "standard", "cpu")
    assert len(replace(cdcp, tuning_version=1).tuning_grid) == 6 and len(cdcp.tuning_grid) == 9
    assert replace(mtcpq, tuning_version=1).config_hash == mtcpq.config_hash  # nothing to tune
    base = {"protocol": "standard", "seed": 0, "episode": 0}
    old = [{**base, "agent": "cdcp", "config_hash": replace(cdcp, tuning_version=1).config_hash},
           {**base, "agent": "mtcpq", "config_hash": mtcpq.config_hash}]
    matched = match_experiment(old, "tables", "cpu")
    assert matched.records == old and matched.tuning_version == 1 and matched.tuned
    new = [{**base, "agent": "cdcp", "config_hash": cdcp.config_hash, "episode": 1}]
    matched = match_experiment(old + new, "tables", "cpu")
    assert matched.records == [old[1], *new] and matched.tuning_version == GRID_VERSION
    assert match_experiment(old[1:], "tables", "cpu").records == old[1:]  # the baselines alone still show


def test_the_class_identity_migration_rewrites_only_the_hashes(tmp_path):
    """Records hashed by the agent's old module path (`agents.cdcp.CDCPAgent`) are found again after
    the one-off migration, byte for byte the same but for the hash; a second run changes nothing."""
    from dataclasses import replace

    from mtsafe_bench.repro.jobs import job_plan
    from mtsafe_bench.repro.migrate import old_identity, rename_class_identity
    from mtsafe_bench.repro.records import match_experiment

    plan = replace(job_plan("cdcp", {}, "standard", "cpu"), generator_version=5, tune=False)
    old = replace(plan, class_identity=old_identity(plan.entry.cls))
    assert old.config_hash != plan.config_hash
    record = {"agent": "cdcp", "config_hash": old.config_hash, "protocol": "standard", "seed": 0, "episode": 0,
              "reward": 1.5}
    path = tmp_path / "results" / "standard" / f"cdcp-{old.config_hash}.jsonl"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(record, sort_keys=True) + "\n")
    (tmp_path / "jobs.jsonl").write_text(json.dumps({"job": "cdcp s0", "results": [str(path)]}) + "\n")
    assert not match_experiment(read_results(tmp_path / "results"), "tables", "cpu").records
    assert rename_class_identity(tmp_path) == 2
    moved = tmp_path / "results" / "standard" / f"cdcp-{plan.config_hash}.jsonl"
    assert not path.exists()
    assert json.loads(moved.read_text()) == {**record, "config_hash": plan.config_hash}
    assert match_experiment(read_results(tmp_path / "results"), "tables", "cpu").generator_version == 5
    assert plan.config_hash in (tmp_path / "jobs.jsonl").read_text()
    assert rename_class_identity(tmp_path) == 0


def test_results_of_an_older_generator_get_no_competence_section(tmp_path):
    """Their data are gone: without the run's dataset cards nothing is collected or compared."""
    from mtsafe_bench.datasets import GENERATOR_VERSION
    from mtsafe_bench.repro.front_page import competence_lines

    record = {"agent": "cdcp", "task": "EasyMean", "seed": 0, "episode": 0, "crashed": False, "off_road": False,
              "arrived": True, "truncated": False, "reward": 1.0, "reward_min": 0.0, "reward_max": 2.0}
    assert competence_lines(tmp_path, "cpu", [record], GENERATOR_VERSION - 4) == []
    assert not any(tmp_path.iterdir())


def test_a_time_budget_starts_only_the_jobs_that_fit(monkeypatch, tmp_path):
    """`reproduce --hours`: a job whose estimate (scaled by the CPU's factor) would end after the
    deadline is passed over, later ones that fit still start, finished ones always do."""
    from mtsafe_bench.repro import reproduce as repro

    jobs = [repro.Job("cdcp", (), seed) for seed in range(4)]
    estimates = {jobs[0].label: 600.0, jobs[1].label: 7200.0, jobs[2].label: 1200.0, jobs[3].label: 9000.0}
    factors = {job.label: 2.0 for job in jobs}
    budget = repro.TimeBudget.start(1.0, estimates, finished={jobs[3].label}, factors=factors)
    ran = []
    monkeypatch.setattr(repro, "run_job", lambda job, preset, root: ran.append(job.label) or {"job": job.label})
    repro._local(jobs, "smoke", tmp_path, 1, lambda result: None, budget.admits)
    # 600 s x 2 fits in the hour, 7200 x 2 does not, 1200 x 2 does; the finished one costs nothing
    assert ran == [jobs[0].label, jobs[2].label, jobs[3].label] and budget.skipped == [jobs[1].label]
    # the same on two worker processes, each job started when a worker is free
    budget = repro.TimeBudget.start(1.0, estimates, finished={jobs[3].label}, factors=factors)
    monkeypatch.setattr(repro, "run_job", echo_job)
    results = []
    repro._local(jobs, "smoke", tmp_path, 2, results.append, budget.admits)
    assert sorted(r["job"] for r in results) == sorted(ran) and budget.skipped == [jobs[1].label]
    assert repro.TimeBudget.start(None, estimates, set(), {}).admits(jobs[1])
    with pytest.raises(ValueError, match="--hours must be positive"):
        repro.TimeBudget.start(0.0, estimates, set(), {})


def echo_job(job, preset, root):
    """A stand-in for `run_job` in worker processes (importable by name)."""
    return {"job": job.label}
