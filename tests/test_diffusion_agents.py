"""The diffusion baselines CMTDD and CMTDiff on the shared planner: training, the pieces that
differ from CDCP (imposed current state, inverse dynamics, guidance), save/load, all nine tasks."""

import numpy as np
import pytest
import torch

from conftest import OBS_SIZE, SMALL_TASKS, assert_dropping_slots_keeps_actions, fixed_batch_loss
from mtsafe_agents.cdcp import CDCPAgent
from mtsafe_agents.cmtdd import CMTDDAgent, InverseDynamics
from mtsafe_agents.cmtdiff import CMTDiffAgent
from mtsafe_bench.datasets import build
from mtsafe_bench.eval.agent import TrainingData
from mtsafe_bench.eval.protocols import get_protocol
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import task_contexts
from mtsafe_bench.sim.tasks import TASKS


@pytest.fixture(scope="module")
def data(shared_data_dir):
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MTSAFE_DATA_DIR", str(shared_data_dir))
        contexts = task_contexts(SMALL_TASKS, get_protocol("standard").restricted(SMALL_TASKS), "tiny", 25.0)
        return TrainingData(build(SMALL_TASKS, "tiny", workers=1), contexts, 25.0)


@pytest.fixture(scope="module", params=[("cmtdd", CMTDDAgent), ("cmtdiff", CMTDiffAgent)], ids=["cmtdd", "cmtdiff"])
def trained(request, data):
    name, cls = request.param
    agent = get_agent(name).create(preset="tiny", config={"steps": 250})
    agent.fit(data)
    return agent, cls


def nine_task_contexts(data):
    """Every task, with EasySparse's expert prompts standing in where a task has none here."""
    base = data.contexts["EasySparse"]
    return [base.with_(task=t, task_index=spec.index, seed=i) for i, (t, spec) in enumerate(TASKS.items())]


def test_training_lowers_the_loss(trained, data):
    agent, _ = trained
    untrained = get_agent(agent.name).create(preset="tiny", config={"steps": 1})
    untrained.fit(data)
    assert fixed_batch_loss(agent, agent) < 0.7 * fixed_batch_loss(untrained, agent)


def test_save_load_gives_identical_actions_on_all_nine_tasks(trained, data, tmp_path):
    agent, cls = trained
    agent.save(tmp_path / "model")
    loaded = cls.load(tmp_path / "model")
    contexts = nine_task_contexts(data)
    observations = data.datasets["EasySparse"]["observations"][:9]
    agent.reset(contexts)
    loaded.reset(contexts)
    actions = agent.act(observations)
    assert actions.shape == (9, 2) and np.isfinite(actions).all() and np.abs(actions).max() <= 1.0
    assert np.array_equal(actions, loaded.act(observations))


def test_dropping_finished_slots_keeps_the_other_slots_actions(trained, data):
    agent, _ = trained
    assert_dropping_slots_keeps_actions(agent, nine_task_contexts(data))


def test_cmtdd_plans_start_exactly_at_the_current_state(data):
    agent = get_agent("cmtdd").create(preset="tiny", config={"steps": 5})
    agent.fit(data)
    observations = data.datasets["EasySparse"]["observations"][20:24]
    agent.reset([data.contexts["EasySparse"].with_(seed=i) for i in range(4)])
    agent.act(observations)
    current = agent.net["obs_norm"](torch.as_tensor(observations))
    assert agent.last_plan.shape == (4, agent.config["horizon"], OBS_SIZE)
    assert torch.equal(agent.last_plan[:, 0], current)
    assert not torch.equal(agent.last_plan[:, 1], current)  # the rest is generated


@pytest.mark.parametrize("prediction", ["sample", "epsilon"])
def test_cmtdd_plans_stay_in_the_range_of_the_data(data, prediction):
    """States are standardised, not clipped: from predicted noise, DDIM's first step divides by
    sqrt(alpha_bar) at the last timestep and the plans leave the data's range by orders of magnitude
    (the `cpu` failure, docs/agents.md); CMTDD predicts the states (x_0) instead. The former setting,
    epsilon, is the witness that the check can fail."""
    assert all(p["prediction"] == "sample" for p in CMTDDAgent.PRESETS.values())
    agent = get_agent("cmtdd").create(preset="tiny", config={"steps": 20, "prediction": prediction})
    agent.fit(data)
    observations = data.datasets["EasySparse"]["observations"][20:24]
    agent.reset([data.contexts["EasySparse"].with_(seed=i) for i in range(4)])
    agent.act(observations)
    data_range = agent.net["obs_norm"](torch.as_tensor(data.datasets["EasySparse"]["observations"])).abs().max()
    spread = float(agent.last_plan[:, 1:].abs().max() / data_range)
    assert (spread < 3.0) if prediction == "sample" else (spread > 10.0)


def test_inverse_dynamics_recovers_actions_of_a_linear_system():
    rng = np.random.default_rng(0)
    a_matrix, b_matrix = rng.normal(size=(6, 6)) * 0.3, rng.normal(size=(6, 2))

    def batch(n):
        s = rng.normal(size=(n, 6))
        a = rng.uniform(-0.9, 0.9, size=(n, 2))
        return [torch.as_tensor(v, dtype=torch.float32) for v in (s, s @ a_matrix.T + a @ b_matrix.T, a)]

    torch.manual_seed(0)
    model = InverseDynamics(6, 2, 64)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(800):
        loss = model.loss(*batch(128)).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    s, s_next, a = batch(512)
    error = ((model(s, s_next) - a) ** 2).mean().item()
    assert error < 0.02 * a.var().item()


def test_the_three_planners_differ_in_conditioning_and_guidance(data):
    cdcp, cmtdiff, cmtdd = (get_agent(n).create(preset="tiny") for n in ("cdcp", "cmtdiff", "cmtdd"))
    spec = {"obs_dim": OBS_SIZE, "act_dim": 2, "text_dim": 384, "tasks": SMALL_TASKS}
    assert list(cdcp.context_inputs(spec)) == ["text", "prompt", "observations"]
    assert list(cmtdiff.context_inputs(spec)) == ["prompt", "observations"]
    assert list(cmtdd.context_inputs(spec)) == ["task"]
    assert cdcp.guidance().masks == ((True, False), (False, True), (False, False))
    for agent in (cmtdiff, cmtdd):
        assert agent.guidance().masks == ((True, True), (False, False))
        assert agent.training_patterns() == [(True, True)]
    assert isinstance(cdcp, CDCPAgent) and cmtdd.target == "states" and cmtdiff.target == "actions"


def test_embedding_the_context_once_per_action_changes_no_bit(trained, data, monkeypatch):
    """`sample(reuse_context=True)` (the default) embeds the conditions and context once for every
    denoising step and guidance branch: the same actions, to the bit, as embedding them every time."""
    import mtsafe_agents.common.planner as planner
    from mtsafe_agents.common.diffusion import sample

    agent, _ = trained
    contexts = nine_task_contexts(data)
    observations = data.datasets["EasySparse"]["observations"][:9]
    actions = []
    for reuse in (False, True):
        monkeypatch.setattr(planner, "sample", lambda *a, reuse=reuse, **k: sample(*a, reuse_context=reuse, **k))
        agent.reset(contexts)
        steps = []
        for step in range(3):
            steps.append(agent.act(observations))
            agent.observe(np.zeros(9), np.full(9, 2.0 * step))  # the cost condition moves
        actions.append(np.stack(steps))
    assert actions[0].tobytes() == actions[1].tobytes()
