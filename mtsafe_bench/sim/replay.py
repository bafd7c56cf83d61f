"""Frame strips of episodes: what a policy did in its last seconds, beside another policy on the same seed.

    from mtsafe_bench.sim.replay import replay_strip
    replay_strip("EasyMean", seed, {"bc-safe": policy, "behavior": driver_policy}, "strip.png")

A policy is a callable `(observation, env) -> action` (the env lets scripted drivers read the
simulator). Every policy is rolled out from the same seed; the frames are taken at the same policy
steps for all of them, the last `frames` steps `every` apart before the first policy's episode
ended, so the rows show one moment of the same traffic.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

from mtsafe_bench.sim.tasks import get_task

Policy = Callable[[np.ndarray, gym.Env], np.ndarray]
ZOOM = {"scaling": 9.0, "screen_width": 400, "screen_height": 300}  # pixels per metre: the cars are legible


def rollout_frames(task: str, seed: int, policy: Policy, steps: set[int] | None = None,
                   max_steps: int = 1000) -> tuple[dict[int, np.ndarray], dict]:
    """Run one episode; return the frames at the policy steps in `steps` (all if None) and the last info."""
    env = gym.make(get_task(task).env_id, render_mode="rgb_array", config=ZOOM)
    try:
        obs, info = env.reset(seed=seed)
        frames = {}
        for step in range(max_steps):
            if steps is None or step in steps:
                frames[step] = env.render()
            obs, _, terminated, truncated, info = env.step(policy(obs, env))
            if terminated or truncated:
                frames[step + 1] = env.render()
                info = {**info, "length": step + 1}
                break
        return frames, info
    finally:
        env.close()


def replay_strip(task: str, seed: int, policies: dict[str, Policy], path: Path, frames: int = 6,
                 every: int = 2) -> dict[str, dict]:
    """Write a PNG grid: one row per policy, `frames` columns up to the first policy's last step.
    Returns each policy's last info (its outcome)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(policies)
    _, first_info = rollout_frames(task, seed, policies[names[0]], steps=set())
    end = first_info["length"]
    columns = [max(end - every * (frames - 1 - i), 0) for i in range(frames)]
    rows, outcomes = [], {}
    for name in names:
        shots, info = rollout_frames(task, seed, policies[name], steps=set(columns), max_steps=end + 1)
        rows.append(shots)
        outcomes[name] = info
    figure, axes = plt.subplots(len(names), frames, figsize=(2.4 * frames, 2.0 * len(names)), squeeze=False)
    for r, (name, shots) in enumerate(zip(names, rows, strict=True)):
        for c, step in enumerate(columns):
            axis = axes[r][c]
            axis.axis("off")
            if step in shots:
                axis.imshow(shots[step])
            elif shots:
                axis.text(0.5, 0.5, "episode over", ha="center", va="center", transform=axis.transAxes)
            axis.set_title(f"{name}, t = {step / 5:.1f} s" if c == 0 else f"t = {step / 5:.1f} s", fontsize=8)
        outcome = outcomes[name]
        label = outcome.get("failure") or next((k for k in ("crashed", "off_road", "arrived") if outcome.get(k)),
                                               "driving")
        axes[r][-1].text(1.02, 0.5, label, rotation=90, va="center", transform=axes[r][-1].transAxes, fontsize=8)
    figure.suptitle(f"{task}, seed {seed}", fontsize=9)
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=80)
    plt.close(figure)
    return outcomes
