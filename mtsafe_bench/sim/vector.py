"""`SafeDrivingVectorEnv`: N scenes of one task behind Gymnasium's `VectorEnv` interface, made by
`gym.make_vec("mtsafe_bench/<Task>-v0", num_envs=N, vectorization_mode="vector_entry_point")`.

Gymnasium 1.x semantics: next-step autoreset (an episode's last step returns its final observation;
the following `step` call resets that scene and returns the first observation of the next episode,
with zero reward and cost, whatever action it was given), `reset(seed=s)` seeds scene i with
s + i (or takes a list), and the infos are batched with their `_key` masks: `info["cost"]` is an
array of the N per-step costs. The scenes step one after the other in one call; each scene's
traffic runs in the compiled kernels of `sim.core`, and the Python around them (the traffic
management, the scene, the substeps' glue) runs once per scene: about 60% of a batched step
(`benchmarks/kernel_share.py`, docs/performance.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mtsafe_bench.sim.env import SafeDrivingEnv


class SafeDrivingVectorEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, num_envs: int, task: str = "EasySparse", config: dict | None = None,
                 render_mode: str | None = None, **_: Any) -> None:
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self.envs = [SafeDrivingEnv(task, config, render_mode) for _ in range(self.num_envs)]
        self.render_mode = render_mode
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._pending_reset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None or isinstance(seed, int | np.integer):
            seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset got {len(seeds)} seeds for {self.num_envs} environments")
        observations, infos = [], []
        for env, s in zip(self.envs, seeds, strict=True):
            observation, info = env.reset(seed=s, options=options)
            observations.append(observation)
            infos.append(info)
        self._pending_reset[:] = False
        return np.stack(observations), self._batch_infos(infos)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape} (one [acceleration, steering] row "
                             f"per environment), got {actions.shape}")
        checked = self._checked(actions)
        observations, infos = [], []
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        for i, env in enumerate(self.envs):
            if self._pending_reset[i]:
                observation, info = env.reset()  # its info's cost is 0, as the reward
            else:
                observation, rewards[i], terminated[i], truncated[i], info = env.step_checked(checked[i])
            observations.append(observation)
            infos.append(info)
        self._pending_reset = terminated | truncated
        return np.stack(observations), rewards, terminated, truncated, self._batch_infos(infos)

    def _checked(self, actions: np.ndarray) -> np.ndarray:
        """The batch clipped to [-1, 1], checked at once; a row that `SafeDrivingEnv.check_action`
        refuses raises its error (rows of scenes about to reset are ignored, as their actions are)."""
        try:
            values = actions.astype(np.float64)
        except (TypeError, ValueError):
            values = None
        live = np.flatnonzero(~self._pending_reset)
        if values is None or not np.isfinite(values[live]).all():
            values = np.zeros(self.action_space.shape)
            for i in live.tolist():
                values[i] = self.envs[i].check_action(actions[i])
            return values
        return np.clip(values, -1.0, 1.0)

    def _batch_infos(self, infos: list[dict]) -> dict[str, Any]:
        """`VectorEnv._add_info` over the scenes' infos, key by key instead of scene by scene: the
        same arrays and `_key` masks, where every scene gives the same keys (they always do)."""
        keys = infos[0].keys()
        if any(info.keys() != keys for info in infos):
            batched: dict[str, Any] = {}
            for i, info in enumerate(infos):
                batched = self._add_info(batched, info, i)
            return batched
        batched, everywhere = {}, np.ones(self.num_envs, dtype=bool)
        for key in keys:
            values = [info[key] for info in infos]
            first = values[0]
            if isinstance(first, dict):
                batched[key] = self._batch_infos(values)
            elif type(first) in (int, float, bool) or isinstance(first, np.number):
                batched[key] = np.array(values, dtype=type(first))
            elif isinstance(first, np.ndarray) and key != "final_obs":
                batched[key] = np.array(values, dtype=first.dtype)
            else:
                batched[key] = np.empty(self.num_envs, dtype=object)
                batched[key][:] = values
            batched[f"_{key}"] = everywhere.copy()
        return batched

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode is None:
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
