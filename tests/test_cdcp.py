"""CDCP and the shared diffusion core: closed forms, guidance, gradient sync, conditions, training."""

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

import mtsafe_agents.common.planner as planner
from conftest import OBS_SIZE, SMALL_TASKS, assert_dropping_slots_keeps_actions, fixed_batch_loss
from mtsafe_agents.cdcp import CDCPAgent, GradSync, TaskWeights
from mtsafe_agents.common.diffusion import Guidance, NoiseSchedule, condition_masks, guided_eps, sample
from mtsafe_agents.common.sequences import discounted_to_go, sample_windows, task_windows
from mtsafe_bench.datasets import build
from mtsafe_bench.eval import runner
from mtsafe_bench.eval.agent import AgentError, TrainingData
from mtsafe_bench.eval.protocols import get_protocol
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import task_contexts


def cosine_alpha_bar(k, steps, s=0.008):
    """Nichol & Dhariwal's cosine schedule: alpha_bar_k = prod_{i <= k} (1 - beta_i), with
    beta_i = min(1 - f(i + 1) / f(i), 0.999) and f(t) = cos^2((t / K + s) / (1 + s) * pi / 2)."""

    def f(t):
        return math.cos((t / steps + s) / (1 + s) * math.pi / 2) ** 2

    return math.prod(1 - min(1 - f(i + 1) / f(i), 0.999) for i in range(k + 1))


def test_noise_schedule_matches_the_cosine_closed_form():
    schedule = NoiseSchedule(50, clip=None)
    for k in (0, 10, 49):
        assert schedule.alpha_bar[k].item() == pytest.approx(cosine_alpha_bar(k, 50), rel=1e-4)
    x0, noise = torch.randn(4, 3, 2), torch.randn(4, 3, 2)
    k = torch.tensor([0, 5, 20, 49])
    ab = schedule.alpha_bar[k].reshape(-1, 1, 1)
    assert torch.allclose(schedule.add_noise(x0, k, noise), ab.sqrt() * x0 + (1 - ab).sqrt() * noise, atol=1e-6)


def test_ddim_and_ddpm_steps_match_their_closed_forms():
    schedule = NoiseSchedule(20, clip=None)
    x, eps, noise = torch.randn(3, 4, 2), torch.randn(3, 4, 2), torch.randn(3, 4, 2)
    ks = schedule.timesteps("ddim", 4)
    assert ks[0] == 19 and len(ks) == 4 and ks == sorted(ks, reverse=True)
    k, k_prev = ks[0], ks[1]
    ab, ab_prev = schedule.alpha_bar[k], schedule.alpha_bar[k_prev]
    x0 = (x - (1 - ab).sqrt() * eps) / ab.sqrt()
    assert torch.allclose(schedule.step(eps, k, x), ab_prev.sqrt() * x0 + (1 - ab_prev).sqrt() * eps, atol=1e-5)
    assert schedule.timesteps("ddpm", None) == list(range(19, -1, -1))
    k = 10
    ab, ab_prev = schedule.alpha_bar[k], schedule.alpha_bar[k - 1]
    beta = 1 - ab / ab_prev
    x0 = (x - (1 - ab).sqrt() * eps) / ab.sqrt()
    mean = ab_prev.sqrt() * beta / (1 - ab) * x0 + (1 - beta).sqrt() * (1 - ab_prev) / (1 - ab) * x
    variance = beta * (1 - ab_prev) / (1 - ab)
    temperature = 0.3
    expected = mean + (temperature * variance).sqrt() * noise  # low-temperature DDPM: N(mu, alpha Sigma)
    assert torch.allclose(schedule.step(eps, k, x, noise, temperature), expected, atol=1e-5)


class StubDenoiser(torch.nn.Module):
    """eps = 1 + 10 * R-given + 100 * C-given: each guidance branch is recognisable."""

    def forward(self, x, k, batch, mask):
        level = 1 + 10 * mask[:, 0].float() + 100 * mask[:, 1].float()
        return level.reshape(-1, 1, 1) * torch.ones_like(x) + 0 * batch["cost"].sum()


def test_guidance_is_eq_03_in_one_batched_pass():
    kappa = 0.7
    x = torch.zeros(5, 3, 2)
    eps = guided_eps(StubDenoiser(), x, 3, {"cost": torch.zeros(5, 1)}, Guidance.cdcp(kappa))
    expected = kappa * ((1 + 10) + (1 + 100)) + (1 - 2 * kappa) * 1  # kappa(eps_R + eps_C) + (1 - 2 kappa) eps_0
    assert torch.allclose(eps, torch.full_like(x, expected))


def test_condition_dropout_trains_every_pattern_the_sampler_queries():
    masks = condition_masks(20000, 0.8, 2, torch.Generator().manual_seed(0), torch.device("cpu"))
    patterns = {p: (masks == torch.tensor(p)).all(1).float().mean().item()
                for p in ((False, False), (True, False), (False, True), (True, True))}
    assert patterns[(False, False)] == pytest.approx(0.2, abs=0.01)
    for p in ((True, False), (False, True), (True, True)):
        assert patterns[p] == pytest.approx(0.8 / 3, abs=0.01)


def test_gradsync_raises_the_weight_of_the_task_whose_loss_decays_slower():
    shared = torch.nn.Parameter(torch.ones(3))
    weights = TaskWeights(2)
    sync = GradSync(weights, shared, eta=0.5, mix=0.5, lr=0.05)
    for t in range(60):
        # synthetic losses with the same gradient at the shared layer; task 0 converges faster
        fast, slow = 1.0 * 0.9 ** t, 1.0 * 0.99 ** t
        shared_term = (0.1 * shared).sum()
        sync.step(torch.stack([fast + shared_term, slow + shared_term]))
    w = weights.w.detach()
    assert w[1] > w[0] and w.sum().item() == pytest.approx(2.0)


def test_conditions_are_normalised_and_the_cost_condition_falls_as_cost_accrues(agent_data):
    assert discounted_to_go(np.array([1.0, 1.0, 1.0]), 0.5).tolist() == [1.75, 1.5, 1.0]
    dataset = build(["EasyMean"], "tiny", workers=1)["EasyMean"]
    windows = task_windows(dataset, 0.99, cost_gamma=1.0)
    for values in (windows.reward_to_go, windows.cost_to_go):
        assert values.min() >= 0 and values.max() <= 1
    # undiscounted C at an episode's first step is its cost over the task's costliest episode: the same
    # quantity as the test-time budget / C_max; the discounted C of the paper is smaller
    episodes = dataset.trajectories()
    costs = np.array([t.cost_return for t in episodes])
    assert np.allclose(windows.cost_to_go[np.unique(windows.starts)], costs / costs.max(), atol=1e-5)
    discounted = task_windows(dataset, 0.99, cost_gamma=0.9)
    assert (discounted.cost_to_go <= windows.cost_to_go + 1e-6).all()
    part = sample_windows(windows, np.array([0, 5, len(windows.actions) - 1]), history=2, horizon=4)
    assert part["observations"].shape == (3, 2, OBS_SIZE) and part["actions"].shape == (3, 4, 2)
    assert np.array_equal(part["observations"][0, 0], part["observations"][0, 1])  # padded with the first state
    assert (part["actions"][2, 1:] == 0).all()  # zero-padded after the end


@pytest.fixture(scope="module")
def trained(shared_data_dir):
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MTSAFE_DATA_DIR", str(shared_data_dir))
        contexts = task_contexts(SMALL_TASKS, get_protocol("standard").restricted(SMALL_TASKS), "tiny", 25.0)
        data = TrainingData(build(SMALL_TASKS, "tiny", workers=1), contexts, 25.0)
        agent = get_agent("cdcp").create(preset="tiny", config={"steps": 300})
        agent.fit(data)
    return agent, contexts, data


def test_training_lowers_the_loss(trained):
    agent, _, data = trained
    untrained = get_agent("cdcp").create(preset="tiny", config={"steps": 1})
    untrained.fit(data)
    assert fixed_batch_loss(agent, agent) < 0.7 * fixed_batch_loss(untrained, agent)


def test_cost_condition_tracks_budget_and_save_load_gives_identical_actions(trained, tmp_path):
    agent, contexts, data = trained
    batch = [contexts["EasySparse"].with_(seed=7), contexts["EasyDense"].with_(seed=8, cost_threshold=0.0)]
    agent.reset(batch)
    start = agent.cost_condition()
    assert 0 < start[0] <= 1 and start[1] == 0.0
    agent.observe(np.zeros(2), np.array([10.0, 0.0]))
    assert agent.cost_condition()[0] < start[0]
    agent.save(tmp_path / "cdcp")
    loaded = CDCPAgent.load(tmp_path / "cdcp")
    observations = data.datasets["EasySparse"]["observations"][:2]
    agent.reset(batch)
    loaded.reset(batch)
    assert np.array_equal(agent.act(observations), loaded.act(observations))


def test_the_reward_condition_falls_with_the_budget_when_asked_and_keeps_the_hashes_when_not(trained):
    agent, contexts, _ = trained
    batch = [contexts["EasySparse"].with_(seed=1, cost_threshold=30.0),
             contexts["EasyDense"].with_(seed=2, cost_threshold=0.0),
             contexts["EasySparse"].with_(seed=3, cost_threshold=12.5)]
    eta = agent.config["eta_reward"]
    saved = dict(agent.config)
    try:
        agent.config.update(reward_floor=1.0)
        agent.reset(batch)
        assert np.allclose(agent.reward_condition(), eta)  # the paper's R = eta_R, whatever the budget
        agent.config.update(reward_floor=0.25, budget_reference=25.0)
        agent.reset(batch)
        assert np.allclose(agent.reward_condition(), eta * np.array([1.0, 0.25, 0.25 + 0.75 * 0.5]))
        agent.observe(np.zeros(3), np.array([10.0, 0.0, 12.5]))
        assert np.allclose(agent.reward_condition(), eta * np.array([0.25 + 0.75 * 0.8, 0.25, 0.25]))
        agent.config.update(use_cost=False)  # the ablation without the cost condition sees no budget
        assert np.allclose(agent.reward_condition(), eta)
        for bad in ({"reward_floor": 1.5}, {"reward_floor": float("nan")}, {"budget_reference": 0.0}):
            agent.config.update({"reward_floor": 0.25, "budget_reference": 25.0, **bad})
            with pytest.raises(AgentError, match="reward_floor must be in"):
                agent.reset(batch)
    finally:
        agent.config.clear()
        agent.config.update(saved)
    assert get_agent("cdcp").create(preset="cpu").config["reward_floor"] < 1.0
    assert get_agent("cmtdiff").create(preset="cpu").config["reward_floor"] == 1.0
    # an evaluation-only setting: the same model, other results; at its former value, the hashes of before
    plain = runner.plan_run("cmtdiff", "standard", "tiny", config={"reward_floor": 1.0, "budget_reference": 25.0})
    before = {k: v for k, v in plain.config.items() if k not in ("reward_floor", "budget_reference")}
    assert replace(plain, config=before).config_hash == plain.config_hash
    lowered = runner.plan_run("cdcp", "standard", "tiny", config={"reward_floor": 0.5})
    constant = runner.plan_run("cdcp", "standard", "tiny", config={"reward_floor": 1.0})
    assert lowered.model_hash == constant.model_hash and lowered.config_hash != constant.config_hash


def test_dropping_finished_slots_keeps_the_other_slots_actions(trained):
    agent, contexts, _ = trained
    slots = [contexts[task].with_(seed=seed, cost_threshold=threshold) for seed, (task, threshold)
             in enumerate([(t, th) for t in SMALL_TASKS for th in (30.0, 25.0, 0.0)])]
    assert_dropping_slots_keeps_actions(agent, slots, keep=(1, 3, 4))


def test_an_episode_is_the_same_alone_and_among_other_episodes(trained):
    """Determinism across batch compositions: an episode evaluated by itself (a resumed evaluation
    that skips its finished neighbours) gives the record it gets in a batch of other thresholds and
    tasks, to the bit."""
    from mtsafe_bench.eval.evaluation import evaluate_batch

    agent, contexts, _ = trained
    a, b = SMALL_TASKS[0], SMALL_TASKS[-1]
    alone, mixed = [], []
    evaluate_batch(agent, [(contexts[a], 25.0, 0)], seed=5, on_episode=alone.append, max_steps=25)
    slots = [(contexts[b], 0.0, 1), (contexts[a], 30.0, 0), (contexts[a], 25.0, 0), (contexts[b], 25.0, 2),
             (contexts[a], 0.0, 1), (contexts[b], 30.0, 0)]
    evaluate_batch(agent, slots, seed=5, on_episode=mixed.append, max_steps=25)
    same = [r for r in mixed if (r["task"], r["threshold"], r["episode"]) == (a, 25.0, 0)]
    assert same == alone and len(mixed) == len(slots)


def test_a_lower_cost_condition_gives_slower_actions_as_in_the_data(trained):
    """In the behaviour data high cost-to-go goes with speeding: asking for less cost must brake."""
    agent, contexts, data = trained
    observations = np.repeat(data.datasets["EasySparse"]["observations"][10:11], 16, axis=0)
    throttle = {}
    for budget in (0.0, 60.0):
        agent.reset([contexts["EasySparse"].with_(seed=i, cost_threshold=budget) for i in range(16)])
        throttle[budget] = agent.act(observations)[:, 0].mean()
    assert throttle[0.0] < throttle[60.0]


@pytest.mark.parametrize("options", [{"state_in_actions": True}, {"prediction": "sample", "first_action_weight": 5.0},
                                     {"normalize_actions": False, "ema_decay": 0.0}])
def test_study_options_train_and_act(options, trained):
    _, contexts, data = trained
    agent = get_agent("cdcp").create(preset="tiny", config={"steps": 5, **options})
    agent.fit(data)
    assert agent.schedule.prediction == options.get("prediction", "epsilon")
    assert ("ema" in agent.net) == (options.get("ema_decay", 0.9) > 0)
    assert ("act_norm" in agent.net) == options.get("normalize_actions", True)
    agent.reset([contexts["EasySparse"].with_(seed=i) for i in range(3)])
    actions = agent.act(data.datasets["EasySparse"]["observations"][:3])
    assert actions.shape == (3, 2) and np.isfinite(actions).all() and np.abs(actions).max() <= 1.0


def test_sample_prediction_loss_targets_x0():
    """With `prediction: sample` the loss compares the output with x_0, weighting the first element."""
    from mtsafe_agents.common.diffusion import diffusion_loss

    class Echo(torch.nn.Module):  # outputs a constant: the loss is then a closed form of the target
        def forward(self, x, k, batch, mask):
            return torch.zeros_like(x)

    x0 = torch.tensor([[[1.0], [2.0]]])
    schedule = NoiseSchedule(10, prediction="sample")
    loss = diffusion_loss(Echo(), schedule, x0, {}, torch.ones(1, 1, dtype=torch.bool), first_weight=3.0)
    # weights (3, 1) / mean 2 -> (1.5, 0.5): (1.5 * 1 + 0.5 * 4) / 2
    assert loss.item() == pytest.approx((1.5 * 1.0 + 0.5 * 4.0) / 2)


def test_the_step_token_last_runs_the_context_once_per_plan_and_predicts_the_same(trained):
    """`step_token: last` puts k just before x_k, so the conditions' and context's keys and values
    are computed once per plan: each denoising step then predicts what the whole sequence predicts
    (to float rounding), and the agent acts the same as recomputing everything every step."""
    _, contexts, data = trained
    agent = get_agent("cdcp").create(preset="tiny", config={"steps": 20, "step_token": "last"})
    agent.fit(data)
    denoiser = agent.acting_model()["denoiser"]
    assert denoiser.step_last
    rows = 4
    batch = agent.prepare({"observations": data.datasets["EasySparse"]["observations"][:2 * rows].reshape(rows, 2, -1),
                           "reward": np.full((rows, 1), 0.3, np.float32), "cost": np.full((rows, 1), 0.1, np.float32),
                           **agent.context_features(contexts["EasySparse"], rows, np.random.default_rng(0))})
    mask = torch.tensor([[True, False], [False, True], [False, False], [True, True]])
    x, k = torch.randn(rows, agent.config["horizon"], 2), torch.tensor([0, 3, 9, 19])
    with torch.no_grad():
        encoded = denoiser.encode(batch)
        whole = denoiser(x, k, batch, mask)
        cached = denoiser(x, k, batch, mask, encoded, denoiser.prefix(encoded, mask))
    assert torch.allclose(whole, cached, atol=1e-5) and not torch.equal(whole, denoiser(x, k + 1, batch, mask))

    observations = data.datasets["EasySparse"]["observations"][:3]
    slots = [contexts["EasySparse"].with_(seed=i, cost_threshold=t) for i, t in enumerate((0.0, 25.0, 30.0))]
    actions = []
    for reuse in (False, True):
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(planner, "sample", lambda *a, reuse=reuse, **kw: sample(*a, reuse_context=reuse, **kw))
            agent.reset(slots)
            actions.append(agent.act(observations))
    assert np.allclose(actions[0], actions[1], atol=1e-4)
    assert_dropping_slots_keeps_actions(agent, slots + slots, keep=(0, 4, 5))


def test_a_model_saved_before_the_step_token_existed_keeps_k_first(trained, tmp_path):
    """A config key added later (`Agent.ABSENT_KEYS`): a model file without it loads with the value
    it was trained with, and a config at that value names the same model as before the key existed,
    so the earlier models and their published results stay valid."""
    _, contexts, data = trained
    assert CDCPAgent.ABSENT_KEYS["step_token"] == "first" != get_agent("cdcp").create(preset="cpu").config["step_token"]
    assert get_agent("cmtdiff").create(preset="cpu").config["step_token"] == "first"
    agent = get_agent("cdcp").create(preset="tiny", config={"steps": 20, "step_token": "first"})
    agent.fit(data)
    agent.save(tmp_path / "cdcp")
    payload = torch.load(tmp_path / "cdcp", weights_only=True)
    del payload["config"]["step_token"]
    torch.save(payload, tmp_path / "old")
    loaded = CDCPAgent.load(tmp_path / "old")
    assert loaded.config["step_token"] == "first" and not loaded.acting_model()["denoiser"].step_last
    observations = data.datasets["EasySparse"]["observations"][:2]
    for each in (agent, loaded):
        each.reset([contexts["EasySparse"].with_(seed=3), contexts["EasyDense"].with_(seed=4)])
    assert np.array_equal(agent.act(observations), loaded.act(observations))

    first = runner.plan_run("cdcp", "standard", "tiny", config={"step_token": "first"})
    last = runner.plan_run("cdcp", "standard", "tiny", config={"step_token": "last"})
    without = {k: v for k, v in first.config.items() if k != "step_token"}
    assert replace(first, config=without).model_hash == first.model_hash != last.model_hash
    with pytest.raises(AgentError, match="step_token must be 'first' or 'last'"):
        get_agent("cdcp").create(preset="tiny", config={"step_token": "middle", "steps": 1}).fit(data)
