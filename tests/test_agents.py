"""The agent interface, the registry (built-in names, entry points, module:Class), text context,
and the bc-safe reference agent."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import OBS_SIZE, SMALL_TASKS
from mtsafe_agents.bc_safe import BCSafeAgent
from mtsafe_bench.cli import main
from mtsafe_bench.datasets import build
from mtsafe_bench.eval import registry
from mtsafe_bench.eval.agent import AgentError, TaskContext, TrainingData
from mtsafe_bench.eval.evaluation import evaluate_episodes
from mtsafe_bench.eval.protocols import get_protocol
from mtsafe_bench.eval.runner import run, task_contexts
from mtsafe_bench.sim.tasks import TASKS


def training_data(tasks=SMALL_TASKS):
    protocol = get_protocol("standard").restricted(tasks)
    contexts = task_contexts(tasks, protocol, "tiny", 25.0)
    return TrainingData(build(tasks, "tiny", workers=1), contexts, 25.0)


def context(task="EasySparse", seed=0, **changes):
    spec = TASKS[task]
    return TaskContext(task, spec.index, np.zeros(384, np.float32), (), 25.0, seed).with_(**changes)


def test_builtin_agents_are_listed(capsys):
    assert main(["agents"]) == 0
    printed = capsys.readouterr().out
    for name in ("random", "behavior", "bc-safe"):
        assert name in printed


def test_unknown_agent_and_bad_config_are_clear_errors():
    with pytest.raises(AgentError, match="unknown agent 'nope'.*bc-safe"):
        registry.get_agent("nope")
    with pytest.raises(AgentError, match="cannot import"):
        registry.get_agent("no_such_module:Agent")
    with pytest.raises(AgentError, match="unknown config keys \\['hiden'\\]"):
        registry.get_agent("bc-safe").create({"hiden": 3})
    with pytest.raises(AgentError, match="unknown preset 'huge'"):
        registry.get_agent("bc-safe").create(preset="huge")


def test_cli_rejects_malformed_config(agent_data, capsys):
    assert main(["run", "--agent", "random", "--preset", "tiny", "--config", "oops"]) == 2
    assert "malformed --config 'oops'" in capsys.readouterr().err


def test_config_values_are_checked_against_the_presets_types(tmp_path, monkeypatch, capsys):
    """`--config steps=abc` is a one-line error naming the key, before any data is built (an empty
    data folder stays empty); numbers convert where nothing is lost."""
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(tmp_path / "data"))
    assert main(["run", "--agent", "bc-safe", "--preset", "tiny", "--config", "steps=abc", "--out", str(tmp_path)]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "config key 'steps' expects int" in error[0]
    assert not (tmp_path / "data").exists()
    config = registry.get_agent("bc-safe").cls.resolve_config({"steps": 40.0, "lr": 1}, "tiny")
    assert config["steps"] == 40 and isinstance(config["steps"], int) and isinstance(config["lr"], float)
    with pytest.raises(AgentError, match="expects int"):
        registry.get_agent("bc-safe").cls.resolve_config({"steps": 2.5}, "tiny")


def test_text_embeddings_are_frozen_cached_and_distinct(agent_data, monkeypatch):
    from mtsafe_bench.eval import text

    embeddings = text.task_embeddings()
    assert set(embeddings) == set(TASKS)
    vectors = np.stack([embeddings[t] for t in TASKS])
    assert vectors.shape == (9, 384) and np.allclose(np.linalg.norm(vectors, axis=1), 1.0, atol=1e-5)
    similarity = vectors @ vectors.T
    assert (similarity[~np.eye(9, dtype=bool)] < 0.999).all()  # every description embeds differently
    monkeypatch.setattr(text, "encode", lambda texts: pytest.fail("the cache was not used"))
    again = text.task_embeddings()
    assert all(np.array_equal(again[t], embeddings[t]) for t in TASKS)


class NaNAgent(registry.get_agent("random").cls):
    def act(self, observations):
        actions = super().act(observations)
        actions[-1, 0] = np.nan
        return actions


def test_nan_actions_get_an_error_naming_the_agent(agent_data):
    agent = NaNAgent()
    agent.name = "nan-bot"
    with pytest.raises(AgentError, match="agent 'nan-bot' returned NaN or infinite actions for slots \\[1\\]"):
        evaluate_episodes(agent, context(), [(25.0, 0), (25.0, 1)], seed=0, on_episode=lambda r: None, max_steps=5)


def test_wrong_action_shape_and_exceptions_name_the_agent(agent_data):
    class Flat(NaNAgent):
        def act(self, observations):
            return np.zeros(2)

    class Broken(NaNAgent):
        def act(self, observations):
            raise RuntimeError("boom")

    for cls, message in ((Flat, "returned actions of shape \\(2,\\); expected \\(1, 2\\)"),
                         (Broken, "raised in act\\(\\): RuntimeError: boom")):
        agent = cls()
        agent.name = "bad-bot"
        with pytest.raises(AgentError, match=f"agent 'bad-bot' {message}"):
            evaluate_episodes(agent, context(), [(25.0, 0)], seed=0, on_episode=lambda r: None, max_steps=5)


def test_bc_safe_trains_saves_loads_and_acts_on_all_nine_tasks(agent_data, tmp_path):
    agent = registry.get_agent("bc-safe").create(preset="tiny", config={"steps": 120})
    agent.fit(training_data(), tmp_path / "ckpt")
    losses = [h["bc_loss"] for h in agent.history]
    assert np.mean(losses[-3:]) < 0.7 * np.mean(losses[:3])
    agent.save(tmp_path / "model")
    loaded = BCSafeAgent.load(tmp_path / "model")
    contexts = [context(t, seed=i) for i, t in enumerate(TASKS)]
    observations = np.random.default_rng(0).normal(size=(9, OBS_SIZE)).astype(np.float32)
    agent.reset(contexts)
    loaded.reset(contexts)
    actions = agent.act(observations)
    assert actions.shape == (9, 2) and np.isfinite(actions).all() and np.abs(actions).max() <= 1.0
    assert np.array_equal(actions, loaded.act(observations))


def test_rowwise_gives_each_row_the_same_bits_in_any_batch():
    """Below 16 rows torch's CPU matrix products may round a row otherwise than in a larger batch;
    `rowwise` pads every per-row argument (tensors and dicts of them) so that they do not."""
    from mtsafe_agents.common.torch_agent import INVARIANT_ROWS, rowwise

    torch.manual_seed(0)
    layer = torch.nn.Linear(512, 128)
    x = torch.randn(40, 512)

    def net(inputs, extra, scale):
        return layer(inputs) + layer(extra["more"]) * scale

    with torch.inference_mode():
        full = net(x, {"more": x.flip(0)}, 2.0)
        for rows in (1, 2, 3, 8, INVARIANT_ROWS - 1, INVARIANT_ROWS, 40):
            part = rowwise(net, x[:rows], {"more": x.flip(0)[:rows]}, 2.0)
            assert part.shape == (rows, 128) and torch.equal(part, full[:rows]), rows


RESUMABLE = [("bc-safe", "mtsafe_agents.bc_safe"), ("mtcpq", "mtsafe_agents.mtcpq"),
             ("mtcoptidice", "mtsafe_agents.mtcoptidice"), ("mtcdt", "mtsafe_agents.mtcdt"),
             ("cdcp", "mtsafe_agents.common.planner"), ("cmtdd", "mtsafe_agents.common.planner")]


@pytest.mark.parametrize("name, module", RESUMABLE)
def test_interrupted_fit_resumes_to_the_same_model(name, module, agent_data, tmp_path, monkeypatch):
    import importlib

    agent_module = importlib.import_module(module)
    data = training_data()
    straight = registry.get_agent(name).create(preset="tiny", seed=3)
    straight.fit(data, tmp_path / "a")

    real_train = agent_module.train

    def train_then_die(agent_name, step_fn, *args, **kwargs):
        def dying(step):
            if step == 30:
                raise KeyboardInterrupt
            return step_fn(step)

        return real_train(agent_name, dying, *args, **kwargs)

    monkeypatch.setattr(agent_module, "train", train_then_die)
    resumed = registry.get_agent(name).create(preset="tiny", seed=3)
    with pytest.raises(KeyboardInterrupt):
        resumed.fit(data, tmp_path / "b")
    assert (tmp_path / "b" / "checkpoint.pt").exists()  # preset tiny: a checkpoint every 20 steps
    monkeypatch.setattr(agent_module, "train", real_train)
    resumed = registry.get_agent(name).create(preset="tiny", seed=3)
    resumed.fit(data, tmp_path / "b")
    for key, value in straight.net.state_dict().items():
        assert torch.equal(value, resumed.net.state_dict()[key]), key
    assert straight.history == resumed.history


EXAMPLE_PACKAGE = Path(__file__).resolve().parent.parent / "examples" / "ridge_agent"


@pytest.fixture
def external_package(tmp_path, monkeypatch):
    """The documented example agent package (docs/agents.md), really installed: pip, with its entry
    point, into a private folder put on the path."""
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(EXAMPLE_PACKAGE)], check=True)
    monkeypatch.syspath_prepend(str(target))
    monkeypatch.setattr(registry, "_discovered", False)
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    return target


def test_the_example_package_agent_is_listed_trained_and_evaluated(external_package, agent_data, tmp_path, capsys):
    assert main(["agents"]) == 0
    assert "ridge-bc" in capsys.readouterr().out
    assert main(["run", "--agent", "ridge-bc", "--preset", "tiny", "--tasks", "EasySparse", "--config", "ridge=0.5",
                 "--workers", "1", "--out", str(tmp_path / "runs")]) == 0
    from mtsafe_bench.eval.results import read_results

    records = read_results(tmp_path / "runs" / "results")
    assert len(records) == 2 and {r["agent"] for r in records} == {"ridge-bc[ridge=0.5]"}
    assert all(r["length"] > 0 and np.isfinite(r["reward"]) for r in records)
    model = next((tmp_path / "runs" / "models").rglob("model"))
    agent = registry.get_agent("ridge-bc").cls.load(model)
    assert agent.config["ridge"] == 0.5 and agent.weights.shape[1] == 2


def test_module_class_agents_run_without_registration(agent_data, tmp_path):
    plan = run("mtsafe_agents.reference:RandomAgent", "standard", "tiny", root=tmp_path / "runs", workers=1,
               tasks=["EasySparse"])
    assert plan.results_path.exists()


def test_a_model_saved_by_other_code_is_a_clear_error(agent_data, tmp_path):
    agent = registry.get_agent("bc-safe").create(preset="tiny", config={"steps": 2})
    agent.fit(training_data())
    agent.save(tmp_path / "model")
    payload = torch.load(tmp_path / "model", weights_only=True)
    payload["state"].pop(next(iter(payload["state"])))  # as if a layer had been added since
    torch.save(payload, tmp_path / "model")
    with pytest.raises(AgentError, match="does not match this version of BCSafeAgent"):
        BCSafeAgent.load(tmp_path / "model")


def test_a_foreign_agents_package_does_not_hide_the_built_in_agents(tmp_path):
    """Other distributions install a top-level `agents` (openai-agents): first on the path, it must not
    change what the CLI lists, since the built-in agents ship as `mtsafe_agents`."""
    import os
    import subprocess
    import sys

    (tmp_path / "agents").mkdir()
    (tmp_path / "agents" / "__init__.py").write_text("FOREIGN = True\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    listing = subprocess.run([sys.executable, "-c", "import agents; assert agents.FOREIGN; "
                              "from mtsafe_bench.cli import main; main(['agents'])"],
                             capture_output=True, text=True, env=env, cwd=tmp_path, check=True).stdout
    for name in ("random", "behavior", "bc-safe", "cdcp", "cdcp-nocost", "mtcpq", "mtcoptidice", "mtcdt", "cmtdd",
                 "cmtdiff"):
        assert f"{name} " in listing or listing.startswith(name), name


def test_run_train_only_trains_and_evaluates_nothing(agent_data, tmp_path, capsys):
    """A model for a design question on validation episodes: trained, and no reported episode played."""
    assert main(["run", "--agent", "bc-safe", "--preset", "tiny", "--tasks", "EasySparse,EasyDense", "--config",
                 "steps=20", "--train-only", "--workers", "1", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    models = list(tmp_path.glob("models/*/*/model"))
    assert len(models) == 1 and f"trained bc-safe[steps=20] seed 0: {models[0]}" in printed
    assert not (tmp_path / "results").exists() or not any((tmp_path / "results").rglob("*.jsonl"))
