"""Windows of trajectories for the sequence agents: the state history O (l steps, padded at the
start with the first state), the next h actions (zero-padded after the end), the normalised
discounted reward- and cost-to-go at the window's start (Eq. 19), and chi-pair expert prompts."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtsafe_bench.datasets import TaskDataset, Trajectory


def discounted_to_go(values: np.ndarray, gamma: float) -> np.ndarray:
    """sum_{t' >= t} gamma^(t' - t) v_t' for every t (the remaining discounted return)."""
    out = np.zeros(len(values), dtype=np.float64)
    running = 0.0
    for t in range(len(values) - 1, -1, -1):
        running = values[t] + gamma * running
        out[t] = running
    return out


@dataclass
class TaskWindows:
    """One task's trajectories, flattened, with what a window needs precomputed."""

    observations: np.ndarray  # (N, obs)
    actions: np.ndarray  # (N, act)
    next_observations: np.ndarray  # (N, obs)
    reward_to_go: np.ndarray  # (N,) normalised to [0, 1] by the task's maximum
    cost_to_go: np.ndarray  # (N,) remaining cost (discounted by cost_gamma) over the task's maximum episode cost
    starts: np.ndarray  # (N,) index of each row's episode start
    ends: np.ndarray  # (N,) index one past each row's episode end
    reward_scale: float
    cost_scale: float


def task_windows(dataset: TaskDataset, gamma: float, cost_gamma: float | None = None) -> TaskWindows:
    """R: reward-to-go discounted by `gamma` over its largest value; C: cost-to-go discounted by
    `cost_gamma` (default `gamma`) over the largest undiscounted episode cost, C_max."""
    trajectories = dataset.trajectories()
    rtg = [discounted_to_go(t.rewards, gamma) for t in trajectories]
    ctg = [discounted_to_go(t.costs, gamma if cost_gamma is None else cost_gamma) for t in trajectories]
    reward_scale = max(float(max(r.max() for r in rtg)), 1e-6)
    cost_scale = max(float(max(t.cost_return for t in trajectories)), 1e-6)
    starts, ends, offset = [], [], 0
    for t in trajectories:
        starts.append(np.full(len(t), offset))
        ends.append(np.full(len(t), offset + len(t)))
        offset += len(t)
    return TaskWindows(
        observations=np.concatenate([t.observations for t in trajectories]).astype(np.float32),
        actions=np.concatenate([t.actions for t in trajectories]).astype(np.float32),
        next_observations=np.concatenate([t.next_observations for t in trajectories]).astype(np.float32),
        reward_to_go=np.clip(np.concatenate(rtg) / reward_scale, 0, 1).astype(np.float32),
        cost_to_go=np.clip(np.concatenate(ctg) / cost_scale, 0, 1).astype(np.float32),
        starts=np.concatenate(starts), ends=np.concatenate(ends),
        reward_scale=reward_scale, cost_scale=cost_scale,
    )


def sample_windows(w: TaskWindows, rows: np.ndarray, history: int, horizon: int) -> dict[str, np.ndarray]:
    """State histories (rows, l, obs), action sequences (rows, h, act), R and C (rows, 1)."""
    hist = rows[:, None] + np.arange(-history + 1, 1)[None, :]
    hist = np.maximum(hist, w.starts[rows][:, None])
    ahead = rows[:, None] + np.arange(horizon)[None, :]
    valid = ahead < w.ends[rows][:, None]
    actions = w.actions[np.minimum(ahead, w.ends[rows][:, None] - 1)] * valid[..., None]
    return {"observations": w.observations[hist], "actions": actions.astype(np.float32),
            "reward": w.reward_to_go[rows, None], "cost": w.cost_to_go[rows, None]}


def states_ahead(w: TaskWindows, rows: np.ndarray, horizon: int) -> np.ndarray:
    """The states s_t ... s_{t+h-1} from each row (rows, h, obs), the episode's last state repeated
    after its end (a planned state sequence stops where the car stops)."""
    ahead = np.minimum(rows[:, None] + np.arange(horizon)[None, :], w.ends[rows][:, None] - 1)
    return w.observations[ahead]


class PromptPool:
    """A task's expert trajectories as one array of (state, action) pairs, from which prompts of chi
    consecutive pairs are drawn (Eq. 35); built once per pool, drawn from every step."""

    def __init__(self, prompts: tuple[Trajectory, ...] | list[Trajectory]) -> None:
        self.prompts = prompts  # kept so that a cache keyed by id(prompts) never sees the id reused
        self.pairs = np.concatenate([np.concatenate([t.observations, t.actions], axis=1) for t in prompts]
                                    ).astype(np.float32)
        self.lengths = np.array([len(t) for t in prompts])
        self.offsets = np.concatenate([[0], np.cumsum(self.lengths)[:-1]])

    def sample(self, chi: int, rng: np.random.Generator, rows: int = 1) -> np.ndarray:
        """`rows` prompts (rows, chi, obs+act), each from a random trajectory of the pool at a random
        start; a trajectory shorter than chi is repeated from its start."""
        chosen = rng.integers(len(self.lengths), size=rows)
        lengths = self.lengths[chosen]
        starts = rng.integers(np.maximum(lengths - chi, 0) + 1)
        index = self.offsets[chosen, None] + (starts[:, None] + np.arange(chi)[None, :]) % lengths[:, None]
        return self.pairs[index]
