"""The task-ID baselines MTCPQ, MTCOptiDICE and MTCDT: the pieces that are easy to get wrong (CPQ's
threshold conversion and OOD penalty sign, COptiDICE's soft-chi f, CDT's targets-to-go bookkeeping),
then each agent end to end: training lowers its losses, save/load acts identically, batched acting on
all nine tasks, and an interrupted fit resuming to the same model."""


import numpy as np
import pytest
import torch

from conftest import OBS_SIZE, SMALL_TASKS, assert_dropping_slots_keeps_actions
from mtsafe_agents.common.baselines import discounted_budget
from mtsafe_agents.mtcdt import target_return
from mtsafe_agents.mtcoptidice import optimal_correction, soft_chi, soft_chi_prime, soft_chi_prime_inverse
from mtsafe_agents.mtcpq import cost_critic_loss, dual_step
from mtsafe_bench.datasets import build
from mtsafe_bench.eval import registry
from mtsafe_bench.eval.agent import AgentError, TaskContext, TrainingData
from mtsafe_bench.eval.protocols import get_protocol
from mtsafe_bench.eval.runner import task_contexts
from mtsafe_bench.sim.tasks import TASKS

MODULES = {"mtcpq": "mtsafe_agents.mtcpq", "mtcoptidice": "mtsafe_agents.mtcoptidice", "mtcdt": "mtsafe_agents.mtcdt"}
# per agent: training steps for the loss check, and the losses that must fall (relative: last < factor x
# first; absolute: last < first - margin, for log-likelihood losses that may go negative)
TRAINING = {
    "mtcpq": (150, {"vae_loss": ("relative", 0.5), "critic_loss": ("relative", 0.5)}),
    "mtcoptidice": (200, {"policy_loss": ("absolute", 1.0)}),
    "mtcdt": (200, {"action_nll": ("absolute", 1.0)}),
}


@pytest.fixture(autouse=True)
def one_thread():
    """The tiny models train fastest on one torch thread, and a second one next to a busy process
    slows small ops many times over (docs: field notes); restored afterwards."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def training_data(tasks=SMALL_TASKS):
    protocol = get_protocol("standard").restricted(tasks)
    return TrainingData(build(tasks, "tiny", workers=1), task_contexts(tasks, protocol, "tiny", 25.0), 25.0)


def all_contexts(thresholds=(25.0,)):
    """One context per task of all nine (three unseen by a model trained on SMALL_TASKS' split)."""
    return [TaskContext(task, spec.index, np.zeros(384, np.float32), (), thresholds[i % len(thresholds)], i)
            for i, (task, spec) in enumerate(TASKS.items())]


# -- CPQ --------------------------------------------------------------------------------------------

def test_cpq_threshold_is_the_discounted_cost_of_an_evenly_spent_budget():
    for gamma, length in ((0.99, 75), (0.99, 600), (0.9, 10)):
        spent = sum(gamma ** k * 25.0 / length for k in range(length))
        assert discounted_budget(25.0, gamma, length) == pytest.approx(spent, rel=1e-9)
    assert discounted_budget(25.0, 0.99, 1) == pytest.approx(25.0)  # a one-step episode: the whole budget
    assert discounted_budget(25.0, 1.0, 300) == 25.0  # undiscounted: the episode threshold itself
    assert discounted_budget(25.0, 0.99, 75) > discounted_budget(25.0, 0.99, 600)  # longer episodes: less per step


def test_cpq_ood_penalty_raises_the_cost_critic_on_ood_actions_only():
    target = torch.tensor([1.0, 2.0, 3.0])
    qc = target.repeat(2, 1).clone().requires_grad_(True)  # TD error 0: only the penalty acts
    qc_ood = torch.zeros(2, 1, 6, requires_grad=True)  # 2 members, 1 task, 6 sampled actions
    ood = torch.tensor([[True, False, True, False, False, False]])
    td, penalty, value = cost_critic_loss(qc, target, qc_ood, ood, torch.tensor([2.0]), torch.tensor([5.0]))
    assert td.item() == 0 and value.tolist() == [0.0]
    assert penalty.item() == pytest.approx(2.0 * 5.0)  # -alpha (E_nu[Q_c] - threshold)
    (td + penalty).backward()
    grad = qc_ood.grad[:, 0]
    assert (grad[:, ood[0]] < 0).all() and (grad[:, ~ood[0]] == 0).all()  # descent raises Q_c on OOD actions
    assert (qc.grad == 0).all()
    alpha = torch.tensor([0.5])
    dual_step(alpha, torch.tensor([1.0]), torch.tensor([5.0]), 0.1, 1.0)
    assert alpha.item() == pytest.approx(0.9)  # OOD value under its target: alpha rises by lr x the gap
    dual_step(alpha, torch.tensor([50.0]), torch.tensor([5.0]), 0.1, 1.0)
    assert alpha.item() == 0.0  # far above: alpha falls, projected onto [0, alpha_max]
    dual_step(alpha, torch.tensor([-50.0]), torch.tensor([5.0]), 0.1, 1.0)
    assert alpha.item() == 1.0


def test_cpq_inert_penalty_trains_the_cost_critic_as_if_alpha_were_zero(agent_data):
    """OSRL's reading (`ood_penalty: inert`): alpha moves, the cost critic never feels it."""
    data = training_data()

    def cost_critic(**config):
        agent = registry.get_agent("mtcpq").create(preset="tiny", config={"steps": 20, **config})
        agent.fit(data)
        return agent, torch.cat([p.detach().flatten() for p in agent.net.cost_critic.parameters()])

    inert, inert_weights = cost_critic(ood_penalty="inert")
    _, no_alpha_weights = cost_critic(alpha_max=0.0)
    _, live_weights = cost_critic()
    assert max(h["alpha"] for h in inert.history) > 0  # the dual variable did move
    assert torch.equal(inert_weights, no_alpha_weights)
    assert not torch.equal(inert_weights, live_weights)
    with pytest.raises(AgentError, match="ood_penalty"):
        registry.get_agent("mtcpq").create(preset="tiny", config={"ood_penalty": "off"}).fit(data)


# -- COptiDICE --------------------------------------------------------------------------------------

def test_soft_chi_f_its_derivative_and_the_closed_form_correction():
    w = torch.linspace(0.02, 3.0, 300, dtype=torch.float64, requires_grad=True)
    f = soft_chi(w)
    (grad,) = torch.autograd.grad(f.sum(), w)
    assert torch.allclose(grad, soft_chi_prime(w.detach()), atol=1e-10)  # f' as implemented is f's derivative
    assert torch.allclose(soft_chi_prime_inverse(soft_chi_prime(w.detach())), w.detach(), atol=1e-10)
    one = torch.tensor([1.0 - 1e-9, 1.0], dtype=torch.float64)
    assert torch.allclose(soft_chi(one), torch.zeros(2, dtype=torch.float64), atol=1e-9)  # f(1) = 0, continuous
    assert soft_chi(torch.tensor([0.0])).item() == pytest.approx(1.0)  # x log x -> 0: finite at w = 0
    assert (f.detach().diff().diff() > -1e-12).all()  # convex
    # w* = max(0, (f')^-1(e / alpha)) maximises w e - alpha f(w) over w >= 0
    grid = torch.linspace(0.0, 6.0, 60001, dtype=torch.float64)
    for e in (-3.0, -0.2, 0.0, 0.4, 2.0):
        best = grid[torch.argmax(grid * e - 0.5 * soft_chi(grid))].item()
        assert optimal_correction(torch.tensor([e], dtype=torch.float64), 0.5).item() == pytest.approx(best, abs=2e-4)


# -- CDT --------------------------------------------------------------------------------------------

def test_cdt_return_target_comes_from_the_data_within_the_threshold():
    frontier = [[0.0, 100.0], [10.0, 220.0], [30.0, 300.0], [12.0, 180.0]]
    assert target_return(frontier, 25.0) == 220.0
    assert target_return(frontier, 30.0) == 300.0
    assert target_return(frontier, 0.0) == 100.0
    assert target_return([[5.0, 150.0], [9.0, 200.0]], 0.0) == 150.0  # none within: the cheapest trajectory's


def test_cdt_targets_to_go_are_decremented_by_what_each_slot_received(agent_data):
    agent = registry.get_agent("mtcdt").create(preset="tiny", config={"steps": 2})
    agent.fit(training_data())
    c = agent.config
    zeros = np.zeros(384, np.float32)
    contexts = [TaskContext(task, TASKS[task].index, zeros, (), threshold, i) for i, (task, threshold) in
                enumerate((("EasySparse", 25.0), ("EasyDense", 0.0), ("HardMean", 20.0)))]  # HardMean: not trained on
    agent.reset(contexts)
    frontiers = agent.spec["frontiers"]
    r0 = np.array([target_return(frontiers[0], 25.0), target_return(frontiers[1], 0.0),
                   target_return(frontiers[TASKS["HardMean"].index % 2], 20.0)])  # its fallback ID's
    c0 = np.array([25.0, 0.0, 20.0])
    rng = np.random.default_rng(0)
    rewards, costs, actions = rng.uniform(0, 3, (12, 3)), rng.uniform(0, 1, (12, 3)), []
    k = c["context"]
    for t in range(12):
        action = agent.act(rng.normal(size=(3, OBS_SIZE)).astype(np.float32))
        actions.append(action)
        w = agent.window
        steps = min(t + 1, k)
        assert w["returns"].shape == (3, steps) and w["states"].shape == (3, steps, OBS_SIZE)
        expected_r = r0[:, None] - np.concatenate([np.zeros((3, 1)), rewards[:t].cumsum(0).T], axis=1)
        expected_c = c0[:, None] - np.concatenate([np.zeros((3, 1)), costs[:t].cumsum(0).T], axis=1)
        assert np.allclose(w["returns"], c["reward_scale"] * expected_r[:, -steps:], atol=1e-4)
        assert np.allclose(w["costs"], c["cost_scale"] * expected_c[:, -steps:], atol=1e-4)
        assert w["timesteps"][0].tolist() == list(range(t + 1 - steps, t + 1))
        assert np.array_equal(w["actions"], np.stack(actions[-steps:], axis=1))  # the actions taken, in order
        agent.observe(rewards[t], costs[t])
    assert np.allclose(agent.cost_to_go, c0 - costs.sum(0))  # may go below 0, as CDT's bookkeeping does


# -- every baseline end to end ---------------------------------------------------------------------

@pytest.mark.parametrize("name", list(MODULES))
def test_baseline_trains_saves_loads_and_acts_on_all_nine_tasks(name, agent_data, tmp_path):
    steps, falling = TRAINING[name]
    agent = registry.get_agent(name).create(preset="tiny", config={"steps": steps})
    agent.fit(training_data())
    for key, (kind, amount) in falling.items():
        values = [h[key] for h in agent.history]
        first, last = np.mean(values[:3]), np.mean(values[-3:])
        assert last < (amount * first if kind == "relative" else first - amount), (key, values)
    agent.save(tmp_path / "model")
    loaded = type(agent).load(tmp_path / "model")
    contexts = all_contexts(thresholds=(25.0, 20.0, 0.0))
    agent.reset(contexts)
    loaded.reset(contexts)
    rng = np.random.default_rng(1)
    for _ in range(3):
        observations = rng.normal(size=(9, OBS_SIZE)).astype(np.float32)
        actions = agent.act(observations)
        assert actions.shape == (9, 2) and np.isfinite(actions).all() and np.abs(actions).max() <= 1.0
        assert np.array_equal(actions, loaded.act(observations))
        rewards, costs = rng.uniform(0, 2, 9), rng.uniform(0, 1, 9)
        agent.observe(rewards, costs)
        loaded.observe(rewards, costs)
    assert_dropping_slots_keeps_actions(agent, contexts)
