import os

import pytest

# pygame warns on every import without it; rendering itself is offscreen (render_mode="rgb_array").
os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")
# One torch thread, here and in the CLIs the tests start: the test models are tiny, and on 2 cores a
# second thread only waits (beside any other busy process, an MLP's 800 steps took 122 s, not 16).
os.environ.setdefault("OMP_NUM_THREADS", "1")

OBS_SIZE = 95  # the observation of generator version 6 (mtsafe_bench.sim.observation.feature_names(8))
SMALL_TASKS = ["EasySparse", "EasyDense"]  # one seen and one unseen task: every protocol has work on both


@pytest.fixture(scope="session")
def shared_data_dir(tmp_path_factory):
    """One data folder for the agent and protocol tests, so the tiny datasets, expert pools and
    text embeddings are built once per test session."""
    path = tmp_path_factory.mktemp("shared-data")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MTSAFE_DATA_DIR", str(path))
        from mtsafe_bench.datasets import build

        build(SMALL_TASKS, "tiny", workers=1)
    return path


@pytest.fixture
def agent_data(shared_data_dir, monkeypatch):
    monkeypatch.setenv("MTSAFE_DATA_DIR", str(shared_data_dir))
    return shared_data_dir


def fixed_batch_loss(agent, reference):
    """A diffusion planner's loss on one fixed batch of `reference`'s training data with fixed
    noise and steps, all conditions given: the same measurement before and after training."""
    import numpy as np
    import torch

    from mtsafe_agents.common.diffusion import diffusion_loss

    saved, reference.rng = reference.rng, np.random.default_rng(123)
    try:
        x0, batch = reference.training_batch()
    finally:
        reference.rng = saved  # the fixture's agent keeps its own stream for the tests after this one
    mask = torch.ones(len(x0), len(agent.conditions()), dtype=torch.bool)
    with torch.no_grad():
        loss = diffusion_loss(agent.denoiser, agent.schedule, x0, batch, mask, torch.Generator().manual_seed(0))
    return loss.mean().item()


def assert_dropping_slots_keeps_actions(agent, contexts, keep=(0, 2, 5), steps=3):
    """After `keep_slots`, the kept slots get the actions they get when every slot goes on, to the bit:
    an agent's `SLOT_STATE` names all of its per-slot state (finished episodes are dropped in
    evaluation), and a row's result does not depend on the batch's size (`torch_agent.rowwise`)."""
    import numpy as np

    rng = np.random.default_rng(2)
    rows, dim = len(contexts), agent.spec["obs_dim"]
    observations = rng.normal(size=(2 * steps, rows, dim)).astype(np.float32)
    rewards, costs = rng.uniform(0, 2, (2 * steps, rows)), rng.uniform(0, 1, (2 * steps, rows))
    agent.reset(contexts)
    full = []
    for t in range(2 * steps):
        full.append(agent.act(observations[t]))
        agent.observe(rewards[t], costs[t])
    agent.reset(contexts)
    for t in range(steps):
        agent.act(observations[t])
        agent.observe(rewards[t], costs[t])
    kept = np.array(keep)
    agent.keep_slots(kept)
    for t in range(steps, 2 * steps):
        actions = agent.act(observations[t][kept])
        assert actions.shape == (len(kept), 2)
        assert np.array_equal(actions, full[t][kept]), (t, actions - full[t][kept])
        agent.observe(rewards[t][kept], costs[t][kept])
