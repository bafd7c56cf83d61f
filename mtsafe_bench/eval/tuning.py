"""Tuning of evaluation-only settings, with one budget for every agent.

Some agents have settings that change how a trained model acts but not the model (`Agent.EVAL_KEYS`:
a diffusion planner's guidance weight and test-time targets, a decision transformer's target
return). Chosen by hand for one agent and left at defaults for the others, they favour the first in
every comparison. So each agent names at most `BUDGET` candidate settings (`Agent.tuning_grid`:
exactly `BUDGET`, its preset's own first, or none when it has nothing to tune), and for each
training seed the same step picks one:

- the seed's reported model (the selected snapshot, `selection`) acts with every candidate on the
  tasks it was trained on (never a few-shot protocol's unseen tasks) at the training threshold,
  `tuning_episodes` episodes per task, numbered from TUNING_EPISODES_FROM: seeds disjoint from the
  reported episodes (from 0) and from the training curves' (from 1000);
- the rule is model selection's: among the candidates whose mean cost is within the threshold, the
  best mean DSRL-normalised reward, ties to the earlier candidate; if none is within it, the preset's
  own setting (tuning only replaces a default with a setting it measured to be safe).

Why per seed and not once per agent: a seed's reported model is chosen per seed, and a per-seed
step needs no job to wait for another's. The candidates' records go to `<run>/tuning/`, outside
`results/`, so no table ever reads them; the reported records carry the chosen setting (`tuned`).

The grids have versions (GRID_VERSION, BUDGETS): version 1, six candidates per agent, tuned the
results published before a1fe96d; version 2 has nine. An agent's `tuning_grid(config, version)`
still builds the old one, so the results it tuned keep their hashes and stay readable.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

GRID_VERSION = 2  # of the agents' tuning grids; older ones name the hashes of older results
BUDGETS = {1: 6, 2: 9}  # candidate settings per agent and seed of each version, the preset's own among them
BUDGET = BUDGETS[GRID_VERSION]
TUNING_EPISODES_FROM = 2000  # tuning episodes are numbered from here (reported: 0, curves: 1000)
RULE = "best-safe-reward-else-preset"  # part of every tuned result's hash


def scaled_grid(config: Mapping[str, Any], factors: Mapping[str | tuple[str, ...], Sequence[float | Sequence[float]]],
                cap: Mapping[str, float] | None = None, budget: int = BUDGET) -> list[dict[str, Any]]:
    """The candidates of `BUDGET` settings: every combination of the config's values times each
    group's factors (a group of keys shares one factor, or takes one factor per key from a tuple:
    CDCP's eta_R and eta_C halve together, and eta_C alone doubles), capped per key by `cap`, the
    preset's own values (all factors 1) first. An agent whose combinations are not exactly `budget`
    (its grid version's) is a programming error: the budget is the point."""
    groups = [(key,) if isinstance(key, str) else tuple(key) for key in factors]
    choices = [[value if isinstance(value, Sequence) else (value,) * len(keys) for value in values]
               for keys, values in zip(groups, factors.values(), strict=True)]
    choices = [sorted(values, key=lambda f: any(x != 1.0 for x in f)) for values in choices]
    grid = []
    for combination in itertools.product(*choices):
        setting = {}
        for keys, key_factors in zip(groups, combination, strict=True):
            for key, factor in zip(keys, key_factors, strict=True):
                value = round(float(config[key]) * factor, 6)
                setting[key] = min(value, cap[key]) if cap and key in cap else value
        if setting not in grid:
            grid.append(setting)
    if len(grid) != budget:
        raise ValueError(f"a tuning grid has {len(grid)} distinct settings, not the budget of {budget}")
    return grid


def setting_key(setting: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted(setting.items()))


def choose_setting(records: list[dict[str, Any]], grid: list[dict[str, Any]], threshold: float) -> dict[str, Any]:
    """The rule of the module docstring over one seed's tuning records (each with its `setting`)."""
    from mtsafe_bench.eval.selection import best_safe, mean_scores

    position = {setting_key(s): i for i, s in enumerate(grid)}
    scores = mean_scores([r for r in records if setting_key(r["setting"]) in position],
                         lambda r: setting_key(r["setting"]))
    best = best_safe(scores, threshold, order=lambda key: -position[key], fallback=setting_key(grid[0]))
    return dict(best)
