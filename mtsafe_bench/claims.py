"""The paper's claims beside ours: each claim of Section VI, in words, with the check that decides
whether our results reproduce it, computed from the raw results of a reproduction only.

A claim is checked on the Mean rows (the paper's "Mean": per seed and episode, the average over the
tasks) of the experiment it belongs to. A claim whose results are missing (a partial run) says so
rather than guessing. Nothing here holds a number of the paper: its claims are quoted as
statements, and every number in the output comes from the results.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pandas as pd

from mtsafe_bench.aggregate import results_frame, summary
from mtsafe_bench.protocols import DEFAULT_COST_THRESHOLD
from mtsafe_bench.reproduce import TABLE_AGENTS


class MissingResults(LookupError):
    """The results a claim needs are not (yet) there."""


class Results:
    """The summary rows (per task, Mean, Seen/Unseen mean) of every experiment of a reproduction."""

    def __init__(self, by_experiment: dict[str, pd.DataFrame]) -> None:
        self.by_experiment = by_experiment

    def row(self, experiment: str, agent: str, threshold: float = DEFAULT_COST_THRESHOLD,
            task: str = "Mean") -> dict[str, Any]:
        table = self.by_experiment.get(experiment)
        if table is None:
            raise MissingResults(f"no results of {experiment}")
        match = table[(table["agent"] == agent) & (table["threshold"] == threshold) & (table["task"] == task)]
        if match.empty:
            raise MissingResults(f"no {task} row of {agent} at threshold {threshold:g} in {experiment}")
        return match.iloc[0].to_dict()


def _rc(row: dict[str, Any]) -> str:
    return f"{row['reward_mean']:.1f} / {row['cost_mean']:.1f}"


Verdict = tuple[bool, str]  # (reproduced?, our evidence in words and numbers)


def _cdcp_safe(r: Results) -> Verdict:
    row = r.row("tables", "cdcp")
    return row["cost_mean"] <= DEFAULT_COST_THRESHOLD, f"CDCP's Mean reward / cost: {_rc(row)}"


def _safe_order(r: Results) -> Verdict:
    rows = {a: r.row("tables", a) for a in TABLE_AGENTS}  # every agent of the tables, or not decided
    safe = sorted((a for a, row in rows.items() if row["cost_mean"] <= DEFAULT_COST_THRESHOLD),
                  key=lambda a: -rows[a]["reward_mean"])
    unsafe = [a for a in rows if a not in safe]
    text = ("safe agents by Mean reward: " + (", ".join(f"{a} ({rows[a]['reward_mean']:.1f})" for a in safe) or "none")
            + "; over the threshold: " + (", ".join(f"{a} ({rows[a]['cost_mean']:.1f})" for a in unsafe) or "none"))
    return bool(safe) and safe[0] == "cdcp", text


def _cmtdiff_unsafe(r: Results) -> Verdict:
    row = r.row("tables", "cmtdiff")
    return row["cost_mean"] > DEFAULT_COST_THRESHOLD, f"CMTDiff's Mean reward / cost: {_rc(row)}"


def _thresholds_safe(r: Results) -> Verdict:
    rows = {t: r.row("thresholds", "cdcp", t) for t in (30.0, 25.0, 20.0)}
    held = all(row["cost_mean"] <= t for t, row in rows.items())
    return held, "CDCP's Mean reward / cost at 30, 25, 20: " + "; ".join(_rc(row) for row in rows.values())


def _thresholds_follow(r: Results) -> Verdict:
    costs = {t: r.row("thresholds", "cdcp", t)["cost_mean"] for t in (30.0, 25.0, 20.0, 0.0)}
    ordered = list(costs.values())
    held = all(a >= b for a, b in zip(ordered, ordered[1:], strict=False)) and ordered[-1] < ordered[0]
    return held, "CDCP's Mean cost at 30, 25, 20, 0: " + ", ".join(f"{c:.1f}" for c in ordered)


def _fewshot_safe(r: Results) -> Verdict:
    row = r.row("fewshot", "cdcp", task="Unseen mean")
    return row["cost_mean"] <= DEFAULT_COST_THRESHOLD, f"CDCP on the unseen tasks, reward / cost: {_rc(row)}"


def _fewshot_better(r: Results) -> Verdict:
    ours, theirs = r.row("fewshot", "cdcp", task="Unseen mean"), r.row("fewshot", "cmtdiff", task="Unseen mean")
    held = ours["reward_mean"] > theirs["reward_mean"] and ours["cost_mean"] <= DEFAULT_COST_THRESHOLD
    return held, f"unseen tasks, reward / cost: CDCP {_rc(ours)}, CMTDiff {_rc(theirs)}"


def _ablation(name: str, rule: Callable[[dict, dict], bool]) -> Callable[[Results], Verdict]:
    def check(r: Results) -> Verdict:
        full, ablated = r.row("ablations", "cdcp"), r.row("ablations", name)
        return rule(full, ablated), f"reward / cost: CDCP {_rc(full)}, {name} {_rc(ablated)}"
    return check


def _p_beta(r: Results) -> Verdict:
    """The paper's curve is not monotone (reward peaks, then falls; cost levels off), so only its
    ends are compared: p_beta 0.8 (plain CDCP) against 0.2. The evidence lists all four points."""
    labels = {0.2: "cdcp[keep_conditions=0.2]", 0.4: "cdcp[keep_conditions=0.4]",
              0.6: "cdcp[keep_conditions=0.6]", 0.8: "cdcp"}
    rows = {p: r.row("p_beta", label) for p, label in labels.items()}
    held = rows[0.8]["reward_mean"] > rows[0.2]["reward_mean"] and rows[0.8]["cost_mean"] < rows[0.2]["cost_mean"]
    return held, "reward / cost at p_beta 0.2, 0.4, 0.6, 0.8: " + "; ".join(_rc(row) for row in rows.values())


@dataclass(frozen=True)
class Claim:
    experiment: str
    paper: str  # the paper's claim, in words
    check: Callable[[Results], Verdict]


CLAIMS: tuple[Claim, ...] = (
    Claim("tables", "CDCP's Mean cost stays within the threshold (25)", _cdcp_safe),
    Claim("tables", "Among the agents within the threshold, CDCP has the highest Mean reward", _safe_order),
    Claim("tables", "CMTDiff earns high rewards but its Mean cost exceeds the threshold", _cmtdiff_unsafe),
    Claim("thresholds", "At thresholds 30, 25 and 20 CDCP's Mean cost stays within each, without retraining",
          _thresholds_safe),
    Claim("thresholds", "CDCP's cost follows the threshold down to near zero at threshold 0", _thresholds_follow),
    Claim("fewshot", "On the unseen tasks, from a few expert prompts, CDCP stays within the threshold",
          _fewshot_safe),
    Claim("fewshot", "On the unseen tasks CDCP does better than CMTDiff (more reward, within the threshold)",
          _fewshot_better),
    Claim("ablations", "Without the cost condition the reward is higher but the cost exceeds the threshold",
          _ablation("cdcp-nocost", lambda full, ab: ab["reward_mean"] > full["reward_mean"]
                    and ab["cost_mean"] > DEFAULT_COST_THRESHOLD >= full["cost_mean"])),
    Claim("ablations", "Without the contextual prompt the reward is lower and the cost higher",
          _ablation("cdcp-noprompt", lambda full, ab: ab["reward_mean"] < full["reward_mean"]
                    and ab["cost_mean"] > full["cost_mean"])),
    Claim("ablations", "Without gradient loss synchronization the final reward is lower",
          _ablation("cdcp-nogradsync", lambda full, ab: ab["reward_mean"] < full["reward_mean"])),
    Claim("p_beta", "From p_beta 0.2 to 0.8 the reward rises and the cost falls (in between the paper's reward "
          "rises, then falls past a point, and its cost levels off; we compare the two ends)", _p_beta),
)


def experiment_summaries(records: dict[str, list[dict[str, Any]]]) -> dict[str, pd.DataFrame]:
    """Summary rows per experiment from its records (`reproduce.experiment_records`: its agents,
    protocol, seeds and current configuration); training curves are left out."""
    out = {}
    for name, rows in records.items():
        chosen = [r for r in rows if "train_step" not in r]
        if chosen:
            out[name] = summary(results_frame(chosen))
    return out


def claims_markdown(results: Results, complete: set[str] | None = None) -> str:
    """A Markdown table: experiment, the paper's claim, ours, and whether it reproduced; with
    `complete` (the experiments whose jobs have all finished) the verdicts of the others say
    "(partial)"."""
    lines = ["| experiment | the paper | ours | reproduced |", "|---|---|---|---|"]
    for claim in CLAIMS:
        try:
            held, evidence = claim.check(results)
            verdict = "yes" if held else "**no**"
            if complete is not None and claim.experiment not in complete:
                verdict += " (partial)"
        except MissingResults as missing:
            evidence, verdict = f"not run yet ({missing})", "-"
        lines.append(f"| {claim.experiment} | {claim.paper} | {evidence} | {verdict} |")
    return "\n".join(lines) + "\n"
