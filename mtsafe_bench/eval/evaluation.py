"""Batched evaluation: a batch of episodes, of one task or of several, steps together through a
Gymnasium vector env, with one `act` call per step for the whole batch.

Batching across tasks saves the diffusion planners most of the fixed cost of an `act` call (one
call per step for the nine tasks instead of nine; docs/performance.md). Every agent keeps its
per-slot state (task, prompts, random generator seeded by `agent_seed` of the slot's environment
seed) per context, so a slot's actions do not depend on its batch-mates. An agent that names its per-slot attributes
(`Agent.SLOT_STATE`) stops being asked for a slot once its episode is over: a batch runs as long as
its longest episode, and the cost of `act` grows with its rows.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from mtsafe_bench.eval.agent import Agent, AgentError, TaskContext
from mtsafe_bench.sim.costs import COST_COMPONENTS
from mtsafe_bench.sim.tasks import get_task

EVALUATION = 2  # seed purpose: evaluation episodes never share a seed with training or expert data
AGENT = 3  # seed purpose: an agent's own random stream in an episode


def agent_seed(env_seed: int) -> int:
    """The seed of an agent's random stream in the episode with environment seed `env_seed`: a
    stream of its own, so that the agent's noise is not the traffic's (`default_rng(env_seed)` has
    exactly the state of the environment's `np_random`). Results of data generator 7 on use it."""
    return int(np.random.SeedSequence([env_seed, AGENT]).generate_state(1)[0])


def evaluation_seed(seed: int, task: str, episode: int) -> int:
    """The environment seed of evaluation episode `episode` of a training seed: the same for every
    agent and threshold, so agents are compared on the same traffic."""
    entropy = [seed, get_task(task).index, EVALUATION, episode]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


class HoldAfterEnd(gym.Wrapper):
    """Freezes a sub-env after its episode: the next reset without a seed and every later step
    return the final observation with zero reward and cost, without simulating."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._ended, self._holding, self._last_obs = False, False, None

    @property
    def ended(self) -> bool:
        """Whether this sub-env's episode is over (privileged agents skip it)."""
        return self._ended

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self._ended and seed is None:
            self._holding = True
            return self._last_obs, {"holding": True}
        self._ended = self._holding = False
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        return obs, info

    def step(self, action):
        if self._holding:
            return self._last_obs, 0.0, False, False, {"holding": True}
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._last_obs, self._ended = obs, terminated or truncated
        return obs, reward, terminated, truncated, info


def _make_env(task: str, max_steps: int | None) -> gym.Env:
    config = {"horizon": max_steps} if max_steps else None
    return HoldAfterEnd(gym.make(get_task(task).env_id, config=config))


def _call(agent: Agent, method: str, *args: Any) -> Any:
    try:
        return getattr(agent, method)(*args)
    except AgentError:
        raise
    except Exception as error:
        raise AgentError(f"agent {agent.name!r} raised in {method}(): {type(error).__name__}: {error}") from error


def checked_actions(agent: Agent, observations: np.ndarray, warned: list[bool] | None = None) -> np.ndarray:
    """The agent's actions for a batch, validated: shape (B, 2), finite; out-of-range values are
    clipped to [-1, 1] with one warning per evaluation."""
    raw = _call(agent, "act", observations)
    try:
        actions = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise AgentError(f"agent {agent.name!r} returned non-numeric actions: {raw!r}") from error
    expected = (len(observations), 2)
    if actions.shape != expected:
        raise AgentError(f"agent {agent.name!r} returned actions of shape {actions.shape}; expected {expected} "
                         "(one [acceleration, steering] row per observation)")
    bad = ~np.isfinite(actions).all(axis=1)
    if bad.any():
        raise AgentError(f"agent {agent.name!r} returned NaN or infinite actions for slots "
                         f"{np.flatnonzero(bad).tolist()}: {actions[bad].tolist()}")
    if np.abs(actions).max(initial=0.0) > 1.0:
        if warned is not None and not warned[0]:
            warnings.warn(f"agent {agent.name!r} returned actions outside [-1, 1]; clipping them", stacklevel=2)
            warned[0] = True
        actions = np.clip(actions, -1.0, 1.0)
    return actions


def _per_slot(now: dict | None, final: dict | None, key: str, ended: np.ndarray) -> np.ndarray:
    """Per-slot `info[key]` of this step from a vector env's batched infos: from `final` (the
    `final_info`) where the episode just ended, since the autoreset replaced the sub-env's info
    there, else from `now`. Missing entries are 0."""
    values = np.zeros(len(ended))
    for source, rows in ((now, ~ended), (final, ended)):
        if source is not None and key in source:
            mask = rows & source.get(f"_{key}", np.ones(len(ended), bool))
            values[mask] = np.asarray(source[key], dtype=np.float64)[mask]
    return values


def evaluate_episodes(
    agent: Agent,
    context: TaskContext,
    slots: Sequence[tuple[float, int]],
    seed: int,
    on_episode: Callable[[dict[str, Any]], None],
    max_steps: int | None = None,
) -> None:
    """Run the episodes `slots` = [(threshold, episode), ...] of `context.task` as one batch and
    call `on_episode(summary)` as each one finishes."""
    evaluate_batch(agent, [(context, threshold, episode) for threshold, episode in slots], seed, on_episode,
                   max_steps)


def evaluate_batch(
    agent: Agent,
    slots: Sequence[tuple[TaskContext, float, int]],
    seed: int,
    on_episode: Callable[[dict[str, Any]], None],
    max_steps: int | None = None,
) -> None:
    """Run the episodes `slots` = [(task context, threshold, episode), ...], of any tasks, as one
    batch and call `on_episode(summary)` (which names its task) as each one finishes."""
    if not slots:
        return
    size = len(slots)
    envs = SyncVectorEnv([partial(_make_env, context.task, max_steps) for context, _, _ in slots],
                         autoreset_mode=AutoresetMode.SAME_STEP)
    try:
        seeds = [evaluation_seed(seed, context.task, episode) for context, _, episode in slots]
        observations, _ = envs.reset(seed=seeds)
        if agent.privileged:
            _call(agent, "attach", list(envs.envs))
        _call(agent, "reset", [context.with_(cost_threshold=float(t), seed=agent_seed(s))
                               for (context, t, _), s in zip(slots, seeds, strict=True)])
        active = np.ones(size, bool)
        held = np.arange(size)  # the slots the agent acts for: all, or only the running ones (SLOT_STATE)
        drops = agent.SLOT_STATE is not None and not agent.privileged
        reward, cost, length = np.zeros(size), np.zeros(size), np.zeros(size, int)
        components = np.zeros((size, len(COST_COMPONENTS)))
        warned = [False]
        while active.any():
            actions = np.zeros(envs.action_space.shape)  # a finished slot's action is ignored (HoldAfterEnd)
            actions[held] = checked_actions(agent, np.asarray(observations, dtype=np.float32)[held], warned)
            observations, rewards, terminated, truncated, infos = envs.step(actions)
            ended = (terminated | truncated) & active
            final_info = infos.get("final_info", {})
            costs = _per_slot(infos, final_info, "cost", ended)
            rewards = np.where(active, rewards, 0.0)
            costs = np.where(active, costs, 0.0)
            reward += rewards
            cost += costs
            length += active
            for j, name in enumerate(COST_COMPONENTS):
                step = _per_slot(infos.get("cost_components"), final_info.get("cost_components"), name, ended)
                components[:, j] += np.where(active, step, 0.0)
            _call(agent, "observe", rewards[held], costs[held])
            for i in np.flatnonzero(ended):
                final = {k: v[i] for k, v in infos["final_info"].items() if isinstance(v, np.ndarray)}
                context, threshold, episode = slots[i]
                on_episode({
                    "task": context.task, "threshold": float(threshold), "episode": int(episode),
                    "env_seed": seeds[i], "reward": float(reward[i]), "cost": float(cost[i]), "length": int(length[i]),
                    "cost_components": {n: float(components[i, j]) for j, n in enumerate(COST_COMPONENTS)},
                    "arrived": bool(final.get("arrived", False)), "crashed": bool(final.get("crashed", False)),
                    "off_road": bool(final.get("off_road", False)), "failure": str(final.get("failure", "")),
                    "truncated": bool(truncated[i]),
                })
            active &= ~ended
            if drops and ended.any() and active.any():
                _call(agent, "keep_slots", np.flatnonzero(active[held]))
                held = held[active[held]]
    finally:
        envs.close()
