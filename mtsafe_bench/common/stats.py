"""Intervals for every number the benchmark compares, and the three-valued verdict they decide.

- Rates of a few outcomes (a failure rate of 50 episodes): the Wilson score interval (scipy).
- Means over episodes, per task or over tasks: a 95% percentile bootstrap, stratified (every
  resample keeps the design's tasks and seeds; episodes are resampled within each (task, training
  seed)), by `scipy.stats.bootstrap` with one sample per (task, seed): the uncertainty of these
  trained models. The "seeds" interval also resamples the training seeds, then episodes within each
  (task, seed): the variation a reader who retrains sees, and the one claims are decided by. scipy
  has no nested resampling, so that one is numpy, on the same percentile rule.
- IQM: the mean of the middle 50% of the pooled episodes (rliable's interquartile mean), with the
  same stratified interval.
- A verdict is "yes" or "no" only when the interval lies entirely on one side of the claim's
  boundary, otherwise "undecided".
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest, bootstrap, trim_mean

CONFIDENCE = 0.95
RESAMPLES = 2000
YES, NO, UNDECIDED = "yes", "no", "undecided"


def wilson_interval(successes: int, trials: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate (well behaved at 0 and 1 successes, unlike the
    normal approximation); (0, 1) when there are no trials."""
    if trials == 0:
        return 0.0, 1.0
    ci = binomtest(int(successes), int(trials)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def rate_text(successes: int, trials: int) -> str:
    """'k/n = p% [lo%, hi%]': a rate with its 95% Wilson interval, as the reports print it."""
    lo, hi = wilson_interval(successes, trials)
    return f"{successes}/{trials} = {successes / max(trials, 1):.0%} [{lo:.0%}, {hi:.0%}]"


def iqm(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle half (25% trimmed from each end)."""
    return trim_mean(values, 0.25, axis=axis)


def _mean_of_tasks(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean([s.mean(axis=axis) for s in samples], axis=0)


def _pooled_iqm(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    return iqm(np.concatenate(samples, axis=axis), axis=axis)


STATISTICS: dict[str, Callable[..., np.ndarray]] = {"mean": _mean_of_tasks, "iqm": _pooled_iqm}


def episode_interval(cube: np.ndarray, statistic: str = "mean", seed: int = 0) -> tuple[float, float]:
    """Interval of the statistic of `cube` (tasks x seeds x episodes; the mean is the mean of the
    cells' means) with the training seeds held fixed: episodes resampled within each (task, seed).
    NaN with a single episode per cell (nothing to resample)."""
    cube = np.asarray(cube, dtype=float)
    samples = [cell for task in cube for cell in task]
    if not samples or cube.shape[2] < 2:
        return float("nan"), float("nan")
    value = float(STATISTICS[statistic](*samples))
    if all(np.ptp(s) == 0 for s in samples):  # nothing varies: every resample is the estimate
        return value, value
    result = bootstrap(samples, STATISTICS[statistic], n_resamples=RESAMPLES, confidence_level=CONFIDENCE,
                       method="percentile", vectorized=True, rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def seed_interval(cube: np.ndarray, statistic: str = "mean", seed: int = 0) -> tuple[float, float]:
    """Interval over training seeds resampled (the same seeds for every task: one model serves all
    tasks), then episodes resampled within each (task, seed). NaN with a single seed."""
    cube = np.asarray(cube, dtype=float)
    tasks, seeds, episodes = cube.shape
    if seeds < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    chosen_seeds = rng.integers(seeds, size=(RESAMPLES, 1, seeds, 1))
    chosen_episodes = rng.integers(episodes, size=(RESAMPLES, tasks, seeds, episodes))
    task_index = np.arange(tasks)[None, :, None, None]
    resampled = cube[task_index, chosen_seeds, chosen_episodes]  # (resamples, tasks, seeds, episodes)
    flat = resampled.reshape(RESAMPLES, tasks, -1)
    values = flat.mean(axis=2).mean(axis=1) if statistic == "mean" else iqm(flat.reshape(RESAMPLES, -1))
    low, high = np.quantile(values, [(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2])
    return float(low), float(high)


def slope_weights(x: Sequence[float]) -> np.ndarray:
    """Weights w with sum(w_i y_i) the least-squares slope of y over x: a paired slope per episode
    is then a weighted sum of its measures at each x."""
    x = np.asarray(x, dtype=float)
    return (x - x.mean()) / ((x - x.mean()) ** 2).sum()


def verdict(low: float, high: float, boundary: float, above: bool) -> str:
    """Whether the claim "the quantity is above `boundary`" (`above`) or "below or at it" holds:
    yes or no when the interval lies on one side, undecided when it straddles it or is unknown."""
    if not (np.isfinite(low) and np.isfinite(high)):
        return UNDECIDED
    if above:
        return YES if low > boundary else NO if high <= boundary else UNDECIDED
    return YES if high <= boundary else NO if low > boundary else UNDECIDED


def all_of(verdicts: Sequence[str]) -> str:
    """A claim made of parts that must all hold: no if any part is no, yes if all are yes."""
    if NO in verdicts:
        return NO
    return YES if verdicts and all(v == YES for v in verdicts) else UNDECIDED


@dataclass(frozen=True)
class Needed:
    """What would decide an undecided comparison at the same estimate and spread. `episodes`: per
    task in all, at today's training seeds (None where more episodes alone cannot: the seeds
    disagree by more than the distance to the boundary); `seeds`: training seeds that would, at
    today's episodes per seed."""

    episodes: int | None
    seeds: int


def design_to_decide(estimate: float, boundary: float, episode_interval: tuple[float, float],
                     seeds_interval: tuple[float, float], seeds: int, episodes: int) -> Needed | None:
    """Split the deciding interval's squared half-width into the training seeds' part and the
    episodes' part, and solve each design for a half-width below the distance to the boundary.

    The seeds-fixed interval gives the episodes' part e (shrinking as 1/episodes). Resampling S seeds
    adds (S-1)/S of the seed means' variance, which holds e once more, so the deciding interval's
    square is w = (S-1)/S x seeds' own variance / S + (1 + (S-1)/S) e: only the second term shrinks
    with more episodes, both with more seeds. With one seed the seeds' part is unknown and taken as
    0. None when the estimate sits on the boundary or the spread is unknown."""
    distance = abs(estimate - boundary)
    episode_part = ((episode_interval[1] - episode_interval[0]) / 2) ** 2
    whole = ((seeds_interval[1] - seeds_interval[0]) / 2) ** 2 if np.isfinite(seeds_interval[0]) else episode_part
    if not (np.isfinite(episode_part) and distance > 0):
        return None
    shrinking = (1 + (seeds - 1) / seeds) * episode_part
    fixed = max(whole - shrinking, 0.0)
    more_episodes = None
    if fixed < distance ** 2:
        more_episodes = max(int(np.ceil(episodes * shrinking / (distance ** 2 - fixed))), episodes)
    more_seeds = max(int(np.ceil(seeds * max(whole, shrinking) / distance ** 2)), seeds)
    return Needed(more_episodes, more_seeds)
