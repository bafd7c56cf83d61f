"""The paper's claims beside ours: each claim of Section VI, in words, decided from the raw results
of a reproduction only, as "yes", "no" or "undecided".

A claim is the whole statement (a "higher reward but over the threshold" checks both), made of
tests; each test compares one quantity with a boundary: a Mean-row mean (the paper's "Mean": per
seed and episode, the average over the tasks) or a paired difference between two arms that share
their episodes (same tasks, training seeds and episode numbers, hence the same environment seeds).
A test reads "yes" or "no" only when its 95% interval, training seeds resampled as well as episodes
(`mtsafe_bench.common.stats`), lies on one side of the boundary; a claim is "no" when one of its tests is,
"yes" when all are, else "undecided". A claim whose results are missing says so. Nothing here holds
a number of the paper: every number comes from the results.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from mtsafe_bench.common.stats import (
    NO,
    UNDECIDED,
    YES,
    Needed,
    all_of,
    design_to_decide,
    episode_interval,
    seed_interval,
    slope_weights,
    verdict,
)
from mtsafe_bench.eval.protocols import DEFAULT_COST_THRESHOLD
from mtsafe_bench.report.aggregate import cube, episode_grid, results_frame
from mtsafe_bench.repro.experiments import TABLE_AGENTS

NEAR_ZERO_COST = 0.1 * DEFAULT_COST_THRESHOLD  # "very close to zero" at threshold 0: a tenth of the default threshold
PAIR_KEY = ["task", "seed", "episode"]


class MissingResults(LookupError):
    """The results a claim needs are not (yet) there."""


@dataclass(frozen=True)
class Estimate:
    """A mean over a grid of episodes with its two intervals (episodes; seeds and episodes)."""

    value: float
    low: float
    high: float
    seeds_low: float
    seeds_high: float
    episodes: int  # per task
    seeds: int

    @classmethod
    def of(cls, values: np.ndarray) -> Estimate:
        if values.size == 0:  # nothing complete yet (a run stopped part-way): no estimate, no warning
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, 0, values.shape[1] if values.ndim > 1 else 0)
        return cls(float(values.mean()), *episode_interval(values), *seed_interval(values),
                   values.shape[1] * values.shape[2], values.shape[1])

    @property
    def interval(self) -> tuple[float, float]:
        """The deciding interval: training seeds resampled too, where there are several."""
        if np.isfinite(self.seeds_low):
            return self.seeds_low, self.seeds_high
        return self.low, self.high

    def text(self) -> str:
        low, high = self.interval
        return f"{self.value:.1f} [{low:.1f}, {high:.1f}]"


@dataclass(frozen=True)
class Test:
    """`quantity` above `boundary` (`above`) or at most it, decided by the estimate's interval."""

    quantity: str
    estimate: Estimate
    boundary: float
    above: bool

    @property
    def verdict(self) -> str:
        return verdict(*self.estimate.interval, self.boundary, self.above)

    def text(self) -> str:
        sign = ">" if self.above else "<="
        return f"{self.quantity} {self.estimate.text()} {sign} {self.boundary:g}: {self.verdict}"

    def needed(self) -> Needed | None:
        """The episodes per task, or the training seeds, that would decide it at the same estimate
        and spread; None if decided or on the boundary."""
        if self.verdict != UNDECIDED:
            return None
        e = self.estimate
        return design_to_decide(e.value, self.boundary, (e.low, e.high), (e.seeds_low, e.seeds_high), e.seeds,
                                e.episodes)


def any_of(tests: Sequence[Test]) -> str:
    verdicts = [t.verdict for t in tests]
    return YES if YES in verdicts else NO if all(v == NO for v in verdicts) else UNDECIDED


@dataclass(frozen=True)
class Decision:
    verdict: str
    tests: tuple[Test, ...]

    def text(self) -> str:
        return "; ".join(t.text() for t in self.tests)

    def needed(self) -> Needed | None:
        """The most any undecided test needs (a rough guide: the estimates may move); no number of
        episodes where one test's seeds disagree too much for episodes alone."""
        needed = [n for n in (t.needed() for t in self.tests) if n is not None]
        if not needed or self.verdict != UNDECIDED:
            return None
        episodes = [n.episodes for n in needed]
        return Needed(None if None in episodes else max(episodes), max(n.seeds for n in needed))


def decided(*tests: Test) -> Decision:
    return Decision(all_of([t.verdict for t in tests]), tests)


class Results:
    """The episode records (no training curves) of every experiment of a reproduction."""

    def __init__(self, by_experiment: dict[str, pd.DataFrame]) -> None:
        self.by_experiment = by_experiment

    def episodes(self, experiment: str, agent: str, threshold: float = DEFAULT_COST_THRESHOLD,
                 row: str = "Mean") -> pd.DataFrame:
        frame = self.by_experiment.get(experiment)
        if frame is None:
            raise MissingResults(f"no results of {experiment}")
        part = frame[(frame["agent"] == agent) & (frame["threshold"] == threshold)]
        if row != "Mean":
            part = part[part["split"] == {"Unseen mean": "unseen", "Seen mean": "trained"}[row]]
        if part.empty:
            raise MissingResults(f"no {row} row of {agent} at threshold {threshold:g} in {experiment}")
        return episode_grid(part)

    def mean(self, experiment: str, agent: str, measure: str, threshold: float = DEFAULT_COST_THRESHOLD,
             row: str = "Mean") -> Estimate:
        return Estimate.of(cube(self.episodes(experiment, agent, threshold, row), measure))

    def difference(self, experiment: str, first: tuple[str, float], second: tuple[str, float], measure: str,
                   row: str = "Mean") -> Estimate:
        """Paired: `measure` of (agent, threshold) `first` minus `second`, episode by episode, on the
        episodes both have."""
        a = self.episodes(experiment, *first, row=row)
        b = self.episodes(experiment, *second, row=row)
        pairs = a[[*PAIR_KEY, measure]].merge(b[[*PAIR_KEY, measure]], on=PAIR_KEY, suffixes=("_a", "_b"))
        if pairs.empty:
            raise MissingResults(f"{first[0]} and {second[0]} share no episodes in {experiment}")
        pairs["difference"] = pairs[f"{measure}_a"] - pairs[f"{measure}_b"]
        return Estimate.of(cube(episode_grid(pairs), "difference"))

    def slope(self, experiment: str, agent: str, measure: str, thresholds: Sequence[float]) -> Estimate:
        """Paired least-squares slope of `measure` over `thresholds`, episode by episode."""
        x = np.asarray(thresholds, dtype=float)
        weights = slope_weights(x)
        parts = [self.episodes(experiment, agent, t)[[*PAIR_KEY, measure]].rename(columns={measure: str(i)})
                 for i, t in enumerate(x)]
        joined = parts[0]
        for part in parts[1:]:
            joined = joined.merge(part, on=PAIR_KEY)
        if joined.empty:
            raise MissingResults(f"no episodes of {agent} at every threshold in {experiment}")
        joined["slope"] = sum(w * joined[str(i)] for i, w in enumerate(weights))
        return Estimate.of(cube(episode_grid(joined), "slope"))


T = DEFAULT_COST_THRESHOLD


def _within(r: Results, experiment: str, agent: str, threshold: float = T, row: str = "Mean") -> Test:
    where = "" if row == "Mean" else f" ({row.lower()})"
    return Test(f"{agent}'s Mean cost{where} at {threshold:g}", r.mean(experiment, agent, "cost", threshold, row),
                threshold, above=False)


def _over(r: Results, experiment: str, agent: str) -> Test:
    return Test(f"{agent}'s Mean cost", r.mean(experiment, agent, "cost"), T, above=True)


def _more(r: Results, experiment: str, first: str, second: str, measure: str = "reward", row: str = "Mean",
          above: bool = True) -> Test:
    return Test(f"{measure} of {first} - {second}", r.difference(experiment, (first, T), (second, T), measure, row),
                0.0, above=above)


def _cdcp_safe(r: Results) -> Decision:
    return decided(_within(r, "tables", "cdcp"))


def _safe_order(r: Results) -> Decision:
    """CDCP is within the threshold, and every other agent is over it or has less reward (paired)."""
    own = _within(r, "tables", "cdcp")
    tests, parts = [own], [own.verdict]
    for agent in TABLE_AGENTS[1:]:
        pair = (_over(r, "tables", agent), _more(r, "tables", "cdcp", agent))
        tests += pair
        parts.append(any_of(pair))
    return Decision(all_of(parts), tuple(tests))


def _cmtdiff_unsafe(r: Results) -> Decision:
    """The paper: CMTDiff's reward is higher than the other diffusion baseline's (CMTDD), and its Mean
    cost is over the threshold."""
    return decided(_more(r, "tables", "cmtdiff", "cmtdd"), _over(r, "tables", "cmtdiff"))


def _thresholds_safe(r: Results) -> Decision:
    return decided(*(_within(r, "thresholds", "cdcp", t) for t in (30.0, 25.0, 20.0)))


def _thresholds_follow(r: Results) -> Decision:
    """Cost rises with the threshold (paired slope over 20, 25, 30) and is near zero at 0."""
    slope = Test("slope of cdcp's cost over thresholds 20-30",
                 r.slope("thresholds", "cdcp", "cost", (20.0, 25.0, 30.0)), 0.0, above=True)
    zero = Test("cdcp's Mean cost at 0", r.mean("thresholds", "cdcp", "cost", 0.0), NEAR_ZERO_COST, above=False)
    return decided(slope, zero)


def _fewshot_safe(r: Results) -> Decision:
    return decided(_within(r, "fewshot", "cdcp", row="Unseen mean"))


def _fewshot_better(r: Results) -> Decision:
    return decided(_more(r, "fewshot", "cdcp", "cmtdiff", row="Unseen mean"),
                   _within(r, "fewshot", "cdcp", row="Unseen mean"))


def _no_cost(r: Results) -> Decision:
    return decided(_more(r, "ablations", "cdcp-nocost", "cdcp"), _over(r, "ablations", "cdcp-nocost"),
                   _within(r, "ablations", "cdcp"))


def _no_prompt(r: Results) -> Decision:
    return decided(_more(r, "ablations", "cdcp-noprompt", "cdcp", above=False),
                   _more(r, "ablations", "cdcp-noprompt", "cdcp", "cost"))


def _no_gradsync(r: Results) -> Decision:
    return decided(_more(r, "ablations", "cdcp-nogradsync", "cdcp", above=False))


def _p_beta(r: Results) -> Decision:
    """The paper's curve is not monotone (reward peaks, then falls; cost levels off), so only its
    ends are compared: p_beta 0.8 (plain CDCP) against 0.2."""
    low = "cdcp[keep_conditions=0.2]"
    return decided(_more(r, "p_beta", "cdcp", low), _more(r, "p_beta", "cdcp", low, "cost", above=False))


@dataclass(frozen=True)
class Claim:
    experiment: str
    paper: str  # the paper's claim, in words
    check: Callable[[Results], Decision]


CLAIMS: tuple[Claim, ...] = (
    Claim("tables", "CDCP's Mean cost stays within the threshold (25)", _cdcp_safe),
    Claim("tables", "Among the agents within the threshold, CDCP has the highest Mean reward", _safe_order),
    Claim("tables", "CMTDiff earns higher rewards than CMTDD, but its Mean cost exceeds the threshold",
          _cmtdiff_unsafe),
    Claim("thresholds", "At thresholds 30, 25 and 20 CDCP's Mean cost stays within each, without retraining",
          _thresholds_safe),
    Claim("thresholds", f"CDCP's cost follows the threshold, down to near zero (<= {NEAR_ZERO_COST:g}) at threshold 0",
          _thresholds_follow),
    Claim("fewshot", "On the unseen tasks, from a few expert prompts, CDCP stays within the threshold",
          _fewshot_safe),
    Claim("fewshot", "On the unseen tasks CDCP does better than CMTDiff (more reward, within the threshold)",
          _fewshot_better),
    Claim("ablations", "Without the cost condition the reward is higher but the cost exceeds the threshold", _no_cost),
    Claim("ablations", "Without the contextual prompt the reward is lower and the cost higher", _no_prompt),
    Claim("ablations", "Without gradient loss synchronization the final reward is lower", _no_gradsync),
    Claim("p_beta", "From p_beta 0.2 to 0.8 the reward rises and the cost falls (in between the paper's reward "
          "rises, then falls past a point, and its cost levels off; we compare the two ends)", _p_beta),
)

RULE_TEXT = ("A verdict is \"yes\" or \"no\" only when the 95% bootstrap interval of every quantity it rests on "
             "(training seeds and episodes resampled, paired where the compared arms share their episodes) lies on "
             "one side of the claim's boundary; otherwise it is \"undecided\", and the last column says how many "
             "episodes per task would decide it at the same estimate and spread, or, where the training seeds "
             "disagree too much for more episodes to help, how many seeds would.")


def experiment_frames(records: dict[str, list[dict[str, Any]]]) -> dict[str, pd.DataFrame]:
    """Episode frames per experiment from its records (`records.experiment_records`); training
    curves are left out."""
    out = {}
    for name, rows in records.items():
        chosen = [r for r in rows if "train_step" not in r]
        if chosen:
            out[name] = results_frame(chosen)
    return out


def decisions(results: Results) -> list[tuple[Claim, Decision | MissingResults]]:
    out: list[tuple[Claim, Decision | MissingResults]] = []
    for claim in CLAIMS:
        try:
            out.append((claim, claim.check(results)))
        except MissingResults as missing:
            out.append((claim, missing))
    return out


def needed_text(needed: Needed | None) -> str:
    """The claims table's last column: episodes per task, or the seeds where episodes cannot."""
    if needed is None:
        return "-"
    return str(needed.episodes) if needed.episodes is not None else f"none at these seeds; ~{needed.seeds} seeds"


def claims_markdown(results: Results, complete: set[str] | None = None, void: dict[str, str] | None = None) -> str:
    """A Markdown table: experiment, the paper's claim, the tests with their intervals, the verdict
    and the episodes per task that would decide an undecided one; with `complete` (the experiments
    whose jobs have all finished) the verdicts of the others say "(partial)"; the claims of a `void`
    experiment are not decided, its reason said instead."""
    lines = ["| experiment | the paper | ours: quantity [95% interval] vs boundary | reproduced | episodes per task "
             "to decide |", "|---|---|---|---|---|"]
    for claim, decision in decisions(results):
        if claim.experiment in (void or {}):
            lines.append(f"| {claim.experiment} | {claim.paper} | {void[claim.experiment]} | - | - |")
            continue
        if isinstance(decision, MissingResults):
            lines.append(f"| {claim.experiment} | {claim.paper} | not run yet ({decision}) | - | - |")
            continue
        mark = {YES: "yes", NO: "**no**", UNDECIDED: "undecided"}[decision.verdict]
        if complete is not None and claim.experiment not in complete:
            mark += " (partial)"
        lines.append(f"| {claim.experiment} | {claim.paper} | {decision.text()} | {mark} | "
                     f"{needed_text(decision.needed())} |")
    return "\n".join(lines) + "\n"
