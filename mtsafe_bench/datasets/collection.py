"""Rolling out the behaviour policies: one episode per job, assembled in job order.

Every episode's seed comes from `numpy.random.SeedSequence([dataset seed, task index, purpose,
episode])`, so a dataset depends only on its configuration, never on the number of worker
processes or on the order in which they finish.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from mtsafe_bench.common.parallel import parallel_map
from mtsafe_bench.datasets.sweep import SWEEP_BLOCK, sweep_levels, sweep_policy
from mtsafe_bench.sim.costs import COST_COMPONENTS
from mtsafe_bench.sim.drivers import DriverParams, RuleBasedDriver
from mtsafe_bench.sim.tasks import get_task

TRAINING, EXPERT = 0, 1  # purposes: the expert pool never shares an episode seed with the training data
SCENE_LENGTH = {"easy": 1.0, "medium": 3.0, "hard": 5.0}  # relative episode length, to start long jobs first
SWEEP_SALT = 7  # keeps the sweep's random stream apart from the episodes' environment seeds
EXPERT_POLICY = DriverParams(speed_factor=1.0, max_acceleration=2.5, time_gap=1.5, min_gap=4.0, yield_horizon=3.0,
                             noise=0.02)


@dataclass(frozen=True)
class EpisodeJob:
    task: str
    purpose: int
    episode: int
    seed: int  # the dataset's seed
    max_steps: int | None

    @property
    def env_seed(self) -> int:
        spec = get_task(self.task)
        return int(np.random.SeedSequence([self.seed, spec.index, self.purpose, self.episode]).generate_state(1)[0])

    def policy(self) -> DriverParams:
        if self.purpose == EXPERT:
            return EXPERT_POLICY
        block, position = divmod(self.episode, SWEEP_BLOCK)
        spec = get_task(self.task)
        levels = sweep_levels(np.random.default_rng([self.seed, spec.index, SWEEP_SALT, block]))
        rng = np.random.default_rng([self.seed, spec.index, SWEEP_SALT, block, position])
        return sweep_policy(float(levels[position]), rng)


def run_job(job: EpisodeJob) -> dict[str, np.ndarray]:
    """Roll one episode out and return its arrays (DSRL layout, one row per transition)."""
    import gymnasium as gym

    config = {"horizon": job.max_steps} if job.max_steps else None
    env = gym.make(get_task(job.task).env_id, config=config)
    driver = RuleBasedDriver(job.policy(), seed=job.env_seed)
    obs, _ = env.reset(seed=job.env_seed)
    rows: dict[str, list] = {k: [] for k in ("observations", "next_observations", "actions", "rewards", "costs",
                                             "terminals", "timeouts", "cost_components")}
    done, info = False, {}
    while not done:
        action = driver.act(env)
        next_obs, reward, terminated, truncated, info = env.step(action)
        rows["observations"].append(obs)
        rows["next_observations"].append(next_obs)
        rows["actions"].append(action)
        rows["rewards"].append(reward)
        rows["costs"].append(info["cost"])
        rows["terminals"].append(terminated)
        rows["timeouts"].append(truncated)
        rows["cost_components"].append([info["cost_components"][c] for c in COST_COMPONENTS])
        obs, done = next_obs, terminated or truncated
    env.close()
    out = {k: np.asarray(v, dtype=np.float32) for k, v in rows.items() if k not in ("terminals", "timeouts")}
    out["terminals"] = np.asarray(rows["terminals"], dtype=bool)
    out["timeouts"] = np.asarray(rows["timeouts"], dtype=bool)
    out["arrived"] = np.array([info["arrived"]])
    out["crashed"] = np.array([info["crashed"]])
    out["policy"] = np.array(list(asdict(job.policy()).values()), dtype=np.float32)
    return out


def expected_length(job: EpisodeJob) -> float:
    """A rough guess of an episode's cost, to start the long ones first (measured: Hard and
    Medium episodes are 3-6x longer than Easy ones, cautious ones longer than fast ones)."""
    scenario = SCENE_LENGTH[get_task(job.task).scenario]
    return scenario / max(job.policy().speed_factor, 0.1)


def run_jobs(jobs: list[EpisodeJob], workers: int = 1, desc: str = "collecting",
             on_result: Callable[[int, dict[str, np.ndarray]], None] | None = None) -> list[dict[str, np.ndarray]]:
    """Run episode jobs in `workers` processes with a progress bar; results in job order, each
    also handed to `on_result(index, episode)` as soon as it is done.

    With several workers the longest-looking jobs start first, so no worker is left with a long
    episode at the end while the others idle."""
    order = sorted(range(len(jobs)), key=lambda i: -expected_length(jobs[i]))
    return parallel_map(run_job, jobs, workers=workers, desc=desc, unit="episode", start_order=order,
                        on_result=on_result, note=lambda job: job.task)


def stack_episodes(episodes: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate episodes into flat DSRL arrays plus an episode index and per-episode records."""
    step_keys = ("observations", "next_observations", "actions", "rewards", "costs", "terminals", "timeouts",
                 "cost_components")
    data = {k: np.concatenate([e[k] for e in episodes]) for k in step_keys}
    data["episode_index"] = np.concatenate(
        [np.full(len(e["rewards"]), i, dtype=np.int32) for i, e in enumerate(episodes)])
    data["episode_arrived"] = np.array([bool(e["arrived"][0]) for e in episodes])
    data["episode_crashed"] = np.array([bool(e["crashed"][0]) for e in episodes])
    data["episode_policy"] = np.stack([e["policy"] for e in episodes])
    return data
