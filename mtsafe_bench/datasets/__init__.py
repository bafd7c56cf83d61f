"""Offline datasets of the nine tasks: built by the benchmark itself, cached, loaded DSRL-style.

    from mtsafe_bench.datasets import load_dataset, load_experts, normalized_score
    data = load_dataset("HardMean", preset="quick")      # builds and caches it the first time
    data["observations"], data["costs"], data.trajectories()

As DSRL built its MetaDrive data, the trajectories come from rule-based drivers swept from slow and
safe to fast and costly (`mtsafe_bench.datasets.sweep.sweep_policy`), plus a held-apart pool of expert
trajectories per task (safe: cost within the task's threshold, arrived; best reward first) from which
agents draw contextual prompts and the few-shot protocol draws its k demonstrations.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mtsafe_bench.common.parallel import default_workers
from mtsafe_bench.datasets import resume, store
from mtsafe_bench.datasets.collection import EXPERT, EXPERT_POLICY, TRAINING, EpisodeJob, stack_episodes
from mtsafe_bench.datasets.sweep import (
    NEVER_YIELD_ABOVE,
    SWEEP_BLOCK,
    SWEEP_JITTER,
    SWEEP_NOISES,
    SWEEP_RANGES,
    SWEEP_WARP,
)
from mtsafe_bench.sim.costs import COST_COMPONENTS, CostConfig, RewardConfig
from mtsafe_bench.sim.tasks import SPLITS, get_task

GENERATOR_VERSION = 9  # 2: Latin-block sweep, time-gap speed look-ahead; 3: no junction deadlocks;
# 4: crossing cars predicted, a margin to yielding cars; 5: a collision or leaving the road costs 35, not 20;
# 6: the observation carries the traffic in the ego's path, the lanes beside it, crossing cars and the
# give-way conflict time the drivers decide on (95 floats, was 73; docs/imitation.md); 7: a traffic car
# in the ego's path ahead of it does not stop there to give way to it; 8: the traffic acts, moves, yields
# and collides in compiled kernels (sim.core): the same simulator to rounding, other bits (libm's trigonometry);
# 9: the `cpu` datasets hold 300 trajectories per task, not 30 (multi-task BC's Hard failures 16% at 30,
# 9% at 100, 6% at 300: docs/imitation.md); the simulation is version 8's
DSRL_KEYS = ("observations", "next_observations", "actions", "rewards", "costs", "terminals", "timeouts")


@dataclass(frozen=True)
class Preset:
    episodes: int  # training trajectories per task
    expert_episodes: int  # expert candidates per task (the safe ones form the pool)
    max_steps: int | None = None  # cap on episode length (None: the task's horizon)


PRESETS: dict[str, Preset] = {
    "tiny": Preset(episodes=4, expert_episodes=3, max_steps=40),
    "quick": Preset(episodes=6, expert_episodes=5),
    # the CPU reproduction: 300 trajectories per task, the first 300 of `full` (docs/imitation.md, data scale)
    "cpu": Preset(episodes=300, expert_episodes=10),
    "full": Preset(episodes=1000, expert_episodes=60),
}


def resolve_preset(preset: str | Preset) -> Preset:
    if isinstance(preset, Preset):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"unknown dataset preset {preset!r}; valid: {', '.join(PRESETS)}")
    return PRESETS[preset]


@dataclass(frozen=True)
class Trajectory:
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    costs: np.ndarray
    cost_components: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    arrived: bool
    crashed: bool
    next_observations: np.ndarray | None = None

    @property
    def reward_return(self) -> float:
        return float(self.rewards.sum())

    @property
    def cost_return(self) -> float:
        return float(self.costs.sum())

    @property
    def failed(self) -> bool:
        """Ended by a collision or by leaving the road (terminal, not arrived)."""
        return bool(self.terminals[-1]) and not self.arrived

    def __len__(self) -> int:
        return len(self.rewards)


def split_trajectories(data: dict[str, np.ndarray]) -> list[Trajectory]:
    """The flat arrays cut back into episodes."""
    bounds = np.flatnonzero(np.diff(data["episode_index"])) + 1
    starts, ends = np.concatenate([[0], bounds]), np.concatenate([bounds, [len(data["rewards"])]])
    return [
        Trajectory(
            observations=data["observations"][a:b], actions=data["actions"][a:b], rewards=data["rewards"][a:b],
            costs=data["costs"][a:b], cost_components=data["cost_components"][a:b],
            terminals=data["terminals"][a:b], timeouts=data["timeouts"][a:b],
            arrived=bool(data["episode_arrived"][i]), crashed=bool(data["episode_crashed"][i]),
            next_observations=data["next_observations"][a:b],
        )
        for i, (a, b) in enumerate(zip(starts, ends, strict=True))
    ]


@dataclass
class TaskDataset:
    """One task's dataset: the DSRL dict (`dataset["observations"]` ...) plus its metadata record."""

    task: str
    data: dict[str, np.ndarray]
    record: dict = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    def keys(self):
        return self.data.keys()

    def trajectories(self) -> list[Trajectory]:
        return split_trajectories(self.data)

    @property
    def normalization(self) -> dict[str, float]:
        return self.record["normalization"]

    def normalized_score(self, reward: float, cost: float, threshold: float | None = None) -> tuple[float, float]:
        limit = get_task(self.task).cost_threshold if threshold is None else threshold
        return normalized_score(reward, cost, limit, self.normalization)


def normalized_score(reward: float, cost: float, threshold: float, refs: dict[str, float]) -> tuple[float, float]:
    """DSRL's normalised reward (R - R_min) / (R_max - R_min) and cost (C + e) / (threshold + e),
    with e = 1 when the threshold is 0 (else 0)."""
    span = refs["reward_max"] - refs["reward_min"]
    eps = 1.0 if threshold == 0 else 0.0
    return (reward - refs["reward_min"]) / span if span > 0 else 0.0, (cost + eps) / (threshold + eps)


_SWEEP = {"ranges": SWEEP_RANGES, "noises": SWEEP_NOISES, "jitter": SWEEP_JITTER, "block": SWEEP_BLOCK,
          "never_yield_above": NEVER_YIELD_ABOVE, "warp": SWEEP_WARP, "design": "stratified-levels-v1"}


def _config(task: str, kind: str, preset: Preset, seed: int) -> dict:
    """Everything a dataset depends on; its hash names the cache entry's validity."""
    return {
        "generator_version": GENERATOR_VERSION, "task": task, "kind": kind, "preset": asdict(preset), "seed": seed,
        "behaviour": _SWEEP if kind == "training" else asdict(EXPERT_POLICY),
        "reward": asdict(RewardConfig()), "cost": asdict(CostConfig()),
    }


def _path(task: str, kind: str, preset_name: str, seed: int) -> Path:
    suffix = "" if kind == "training" else "-experts"
    return store.data_dir() / f"{task}-{preset_name}-s{seed}{suffix}.npz"


def _preset_name(preset: str | Preset) -> str:
    if isinstance(preset, str):
        return preset
    return f"e{preset.episodes}x{preset.expert_episodes}" + (f"m{preset.max_steps}" if preset.max_steps else "")


def _normalization(trajectories: list[Trajectory]) -> dict[str, float]:
    rewards = [t.reward_return for t in trajectories]
    costs = [t.cost_return for t in trajectories]
    return {"reward_min": float(min(rewards)), "reward_max": float(max(rewards)),
            "cost_min": float(min(costs)), "cost_max": float(max(costs))}


def _expert_pool(episodes: list[dict[str, np.ndarray]], task: str) -> dict[str, np.ndarray] | None:
    """The safe candidates (cost within the threshold, no crash, still on the road), those that
    arrived first, then by reward. Only a preset's step cap can end a safe episode without arrival."""
    limit = get_task(task).cost_threshold
    safe = [e for e in episodes if e["costs"].sum() <= limit and not e["crashed"][0]
            and (e["arrived"][0] or e["timeouts"][-1])]
    safe.sort(key=lambda e: (not e["arrived"][0], -float(e["rewards"].sum())))
    return stack_episodes(safe) if safe else None


def _entry(task: str, kind: str, preset: str | Preset, seed: int) -> tuple[Path, dict]:
    """A dataset's cache file and the configuration its record must name."""
    return _path(task, kind, _preset_name(preset), seed), _config(task, kind, resolve_preset(preset), seed)


def _cached(task: str, kind: str, preset: str | Preset, seed: int, say: bool = False
            ) -> tuple[dict[str, np.ndarray], dict] | None:
    """The valid cache entry of a task's training data or expert pool, or None. A missing training
    set may be cut from a larger cached one (`_prefix_of_larger`). With `say`, a line names a file
    that must be collected or rebuilt, and why."""
    path, config = _entry(task, kind, preset, seed)
    found, reason = store.inspect(path, store.config_hash(config))
    if found is None and kind == "training":
        found = _prefix_of_larger(task, preset, seed)
        reason = CUT if found is not None else reason
    if say and reason != "valid":
        from tqdm import tqdm

        action = {"missing": "collecting", CUT: "made"}.get(reason, "rebuilding")
        tqdm.write(f"dataset {path.name}: {action} ({reason})", file=sys.stderr)
    return found


CUT = "cut from a cached dataset at least as large"


def _prefix_of_larger(task: str, preset: str | Preset, seed: int) -> tuple[dict[str, np.ndarray], dict] | None:
    """A task's training data cut from a cached one of the same configuration with at least as many
    episodes (another expert pool, say: `full`'s 1000 serve a 1000-episode preset with 10 experts):
    episode i is the same episode whatever the preset's size (its seed and sweep level depend on i
    alone), so the first N episodes of the `full` data are the N-episode data, byte for byte (tested)."""
    spec = resolve_preset(preset)
    mine = json.loads(json.dumps(_config(task, "training", spec, seed), default=str))  # as a record holds it

    def comparable(config: dict) -> dict:
        return {**config, "preset": {k: v for k, v in config["preset"].items() if k == "max_steps"}}

    for meta in sorted(store.data_dir().glob(f"{task}-*-s{seed}.json")):
        try:
            record = json.loads(meta.read_text())
            larger = {k: record[k] for k in mine}
        except (OSError, ValueError, KeyError):
            continue
        if comparable(larger) != comparable(mine) or larger["preset"]["episodes"] < spec.episodes:
            continue
        found = store.load(meta.with_suffix(".npz"), store.config_hash(larger))
        if found is None:
            continue
        arrays, keep = found[0], found[0]["episode_index"] < spec.episodes
        cut = {k: (v[: spec.episodes] if k.startswith("episode_") and k != "episode_index" else v[keep])
               for k, v in arrays.items()}
        return _store_arrays(task, "training", preset, seed, cut)
    return None


def _partial_folder(task: str, kind: str, preset: str | Preset, seed: int) -> Path:
    """Where the finished episodes of a dataset being collected wait (`datasets.resume`)."""
    path, config = _entry(task, kind, preset, seed)
    return store.data_dir() / "partial" / f"{path.stem}-{store.config_hash(config)}"


def _store_collected(task: str, kind: str, preset: str | Preset, seed: int,
                     episodes: list[dict[str, np.ndarray]]) -> tuple[dict[str, np.ndarray], dict]:
    """Stack freshly collected episodes (keeping only the safe ones for an expert pool), cache them
    and drop their stored episodes."""
    arrays = stack_episodes(episodes) if kind == "training" else _expert_pool(episodes, task)
    if arrays is None:
        raise RuntimeError(f"{task}: none of the {len(episodes)} expert candidates was safe; "
                           "raise the preset's expert_episodes")
    saved = _store_arrays(task, kind, preset, seed, arrays)
    resume.discard(_partial_folder(task, kind, preset, seed))
    return saved


def _store_arrays(task: str, kind: str, preset: str | Preset, seed: int,
                  arrays: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict]:
    """Cache a dataset's arrays with their record (configuration, counts, normalisation references)."""
    trajectories = split_trajectories(arrays)
    path, config = _entry(task, kind, preset, seed)
    record = {**config, "config_hash": store.config_hash(config), "episodes": len(trajectories),
              "transitions": int(len(arrays["rewards"])), "normalization": _normalization(trajectories),
              "cost_components": list(COST_COMPONENTS)}
    return arrays, store.save(path, arrays, record)


def _collect(wanted: list[tuple[str, str]], preset: str | Preset, seed: int, workers: int,
             desc: str) -> dict[tuple[str, str], tuple[dict[str, np.ndarray], dict]]:
    """Collect and store the (task, kind) datasets `wanted`, all their episodes in one pool; the
    episodes are stored as they finish, so a killed collection resumes where it stopped."""
    spec = resolve_preset(preset)
    jobs, folders = [], []
    for task, kind in wanted:
        purpose, count = (TRAINING, spec.episodes) if kind == "training" else (EXPERT, spec.expert_episodes)
        jobs += [EpisodeJob(task, purpose, i, seed, spec.max_steps) for i in range(count)]
        folders += [_partial_folder(task, kind, preset, seed)] * count
    results = resume.collect(jobs, folders, workers, desc)
    out = {}
    for task, kind in wanted:
        purpose = TRAINING if kind == "training" else EXPERT
        episodes = [r for j, r in zip(jobs, results, strict=True) if j.task == task and j.purpose == purpose]
        out[(task, kind)] = _store_collected(task, kind, preset, seed, episodes)
    return out


def build(
    tasks: list[str] | str = "all",
    preset: str | Preset = "quick",
    seed: int = 0,
    workers: int | None = None,
    force: bool = False,
) -> dict[str, TaskDataset]:
    """Build (or load from the cache) the training datasets and expert pools of `tasks`.

    All missing episodes of all tasks are collected in one pool of worker processes.
    """
    names = list(SPLITS[tasks]) if isinstance(tasks, str) and tasks in SPLITS else [
        get_task(t).name for t in ([tasks] if isinstance(tasks, str) else tasks)]
    resolve_preset(preset)
    wanted = [(t, kind) for t in names for kind in ("training", "experts")]
    cached = {}
    for task, kind in wanted:
        found = None if force else _cached(task, kind, preset, seed, say=True)
        if found is not None:
            cached[(task, kind)] = found
    missing = [w for w in wanted if w not in cached]
    if missing:
        if force:
            for task, kind in missing:
                resume.discard(_partial_folder(task, kind, preset, seed))
        cached |= _collect(missing, preset, seed, workers or default_workers(), f"collecting {_preset_name(preset)}")
    return {t: TaskDataset(t, *cached[(t, "training")]) for t in names}


def load_dataset(task: str, preset: str | Preset = "quick", seed: int = 0, workers: int | None = None) -> TaskDataset:
    """One task's training dataset (built and cached if needed)."""
    name = get_task(task).name
    return build([name], preset, seed, workers)[name]


def load_experts(task: str, preset: str | Preset = "quick", seed: int = 0, k: int | None = None,
                 workers: int | None = None) -> list[Trajectory]:
    """The task's expert pool (best first), optionally only its k best; never its training data."""
    name = get_task(task).name
    found = _cached(name, "experts", preset, seed, say=True)
    if found is None:
        found = _collect([(name, "experts")], preset, seed, workers or default_workers(), f"experts {name}")[
            (name, "experts")]
    pool = split_trajectories(found[0])
    return pool if k is None else pool[:k]


def fewshot_data(preset: str | Preset = "quick", seed: int = 0, k: int = 5, workers: int | None = None
                 ) -> tuple[dict[str, TaskDataset], dict[str, list[Trajectory]]]:
    """The few-shot protocol's data: full datasets of the seen tasks, only k expert trajectories of the
    unseen ones (whose training datasets are never loaded)."""
    seen = build("seen", preset, seed, workers)
    unseen = {t: load_experts(t, preset, seed, k=k, workers=workers) for t in SPLITS["unseen"]}
    return seen, unseen


__all__ = ["DSRL_KEYS", "PRESETS", "Preset", "TaskDataset", "Trajectory", "build", "fewshot_data", "load_dataset",
           "load_experts", "normalized_score", "split_trajectories"]
