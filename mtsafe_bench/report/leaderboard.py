"""The leaderboard: the paper's tables and figures, rebuilt from results files alone.

Tables (Markdown, CSV and LaTeX, one file each):
- `standard` -> Tables I-II: per task and Mean, reward and cost (mean [95% interval]) of each agent;
- `thresholds` -> Table III: the Mean row of each agent at each threshold;
- `fewshot` -> Table IV: per task, then the Mean over seen (trained) and over unseen tasks;
- below each, every agent's Mean row in full: both intervals, the normalised reward's mean and IQM,
  the normalised cost, and the failure, arrival and truncation rates (`mtsafe_bench.report.aggregate`).
In every row the best reward among the safe agents (normalised cost <= 1) is bold, and a cost
marked with a dagger is above the threshold (a double dagger: its interval is, too). The CSV files
hold the unrounded long form.
Markdown and LaTeX are written by two small functions here, not by pandas' `to_markdown` and
`to_latex`, which would add the `tabulate` and `jinja2` dependencies for a few lines of output.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd

from mtsafe_bench.common.files import atomic_write_text
from mtsafe_bench.report.aggregate import results_frame, summary
from mtsafe_bench.report.order import agent_order, row_order

UNSAFE, DECIDED_UNSAFE, BOLD = "†", "‡", "**"


def _range(low: float, high: float, spec: str = ".2f") -> str:
    return f"[{low:{spec}}, {high:{spec}}]"


def _bracketed(value: float, low: float, high: float, spec: str = ".2f") -> str:
    """'value [low, high]', or the value alone where there is no interval."""
    return f"{value:{spec}} {_range(low, high, spec)}" if pd.notna(low) else f"{value:{spec}}"


def _cell(row: pd.Series, measure: str) -> str:
    """A measure's mean with its interval over episodes, or, where a cell has one episode per seed,
    the one over seeds."""
    low, high = row[f"{measure}_low"], row[f"{measure}_high"]
    if pd.isna(low):
        low, high = row[f"{measure}_seeds_low"], row[f"{measure}_seeds_high"]
    return _bracketed(row[f"{measure}_mean"], low, high)


def _interval(row: pd.Series, column: str, percent: bool = False) -> str:
    """A column with its `_low` / `_high` companions."""
    return _bracketed(row[column], row[f"{column}_low"], row[f"{column}_high"], ".0%" if percent else ".2f")


def _wide(table: pd.DataFrame, row_key: str, col_key: str) -> tuple[list[str], list[str], dict]:
    """cells[(row, col)] = (reward text, cost text), with the best safe reward bold and unsafe
    costs marked."""
    rows, cols = row_order(table[row_key]) if row_key == "task" else list(dict.fromkeys(table[row_key])), None
    cols = agent_order(table[col_key]) if col_key == "agent" else list(dict.fromkeys(table[col_key]))
    cells = {}
    for row in rows:
        part = table[table[row_key] == row]
        safe = part[part["safe"]]
        best = safe["reward_mean"].max() if len(safe) else None
        for _, r in part.iterrows():
            reward = _cell(r, "reward")
            if r["safe"] and best is not None and r["reward_mean"] == best and col_key == "agent":
                reward = f"{BOLD}{reward}{BOLD}"
            mark = "" if r["safe"] else f" {DECIDED_UNSAFE if r['safe_verdict'] == 'no' else UNSAFE}"
            cost = _cell(r, "cost") + mark
            cells[(row, r[col_key])] = (reward, cost)
    return rows, cols, cells


def _markdown(title: str, row_label: str, rows: list, cols: list, cells: dict) -> str:
    header = f"| {row_label} | " + " | ".join(f"{c} reward | {c} cost" for c in cols) + " |"
    lines = [f"### {title}", "", header, "|" + "---|" * (1 + 2 * len(cols))]
    for row in rows:
        values = [v for c in cols for v in cells.get((row, c), ("–", "–"))]
        lines.append(f"| {row} | " + " | ".join(values) + " |")
    return "\n".join(lines) + "\n"


def _latex(title: str, row_label: str, rows: list, cols: list, cells: dict) -> str:
    def tex(text: str) -> str:
        text = text.replace(DECIDED_UNSAFE, r"$^\ddagger$").replace(UNSAFE, r"$^\dagger$")
        if text.startswith(BOLD):
            text = r"\textbf{" + text.strip("*") + "}"
        return text

    spec = "l" + "rr" * len(cols)
    lines = [r"\begin{table}[t]", r"\centering", f"\\caption{{{title}}}", f"\\begin{{tabular}}{{{spec}}}",
             r"\toprule", " & ".join([row_label] + [f"\\multicolumn{{2}}{{c}}{{{c}}}" for c in cols]) + r" \\",
             " & ".join([""] + ["reward", "cost"] * len(cols)) + r" \\", r"\midrule"]
    for row in rows:
        values = [tex(v) for c in cols for v in cells.get((row, c), ("--", "--"))]
        lines.append(" & ".join([str(row)] + values) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def _write(path: Path, text: str) -> Path:
    return atomic_write_text(path, text)


TITLES = {
    "standard": "Tables I-II: reward and cost per task at threshold {t:g}",
    "thresholds": "Table III: mean reward and cost over the tasks at each threshold (no retraining)",
    "fewshot": "Table IV: few-shot generalisation, trained (seen) and unseen tasks at threshold {t:g}",
}


SUMMARY_ROWS = ("Mean", "Seen mean", "Unseen mean")
LEGEND = (f"\nBold: the best reward among safe agents (normalised cost <= 1). {UNSAFE}: cost above the threshold; "
          f"{DECIDED_UNSAFE}: its whole interval is. Mean [95% interval over episodes, resampled within each task "
          "and training seed; with one episode per seed, over seeds]; "
          "Mean rows: per (seed, episode), the average over the tasks. The intervals' rule: "
          "`mtsafe_bench.common.stats`.\n")


def mean_rows_markdown(table: pd.DataFrame) -> str:
    """Every agent's Mean rows with all their statistics: the interval over episodes and the one that
    also resamples training seeds, the normalised reward's mean and IQM, the normalised cost, and the
    failure / arrival / truncation rates, over how many tasks, seeds and episodes."""
    rows = table[table["task"].isin(SUMMARY_ROWS)]
    lines = ["### Mean rows in full", "",
             "| row | agent | threshold | reward | reward, seeds resampled | cost | cost, seeds resampled | "
             "normalised reward | IQM | normalised cost | safe | failed | arrived | truncated | tasks x episodes "
             "|", "|" + "---|" * 15]
    rank = {agent: i for i, agent in enumerate(agent_order(rows["agent"]))}
    rows = rows.assign(rank=rows["agent"].map(rank))
    rows = rows.sort_values(["task", "threshold", "rank"], ascending=[True, False, True], kind="stable")
    for _, r in rows.iterrows():
        seeds = {m: _range(r[f"{m}_seeds_low"], r[f"{m}_seeds_high"]) if pd.notna(r[f"{m}_seeds_low"]) else "–"
                 for m in ("reward", "cost")}
        lines.append(
            f"| {r['task']} | {r['agent']} | {r['threshold']:g} | {_cell(r, 'reward')} | {seeds['reward']} | "
            f"{_cell(r, 'cost')} | {seeds['cost']} | {_cell(r, 'normalized_reward')} | "
            f"{_interval(r, 'normalized_reward_iqm')} | {_cell(r, 'normalized_cost')} | {r['safe_verdict']} | "
            f"{_interval(r, 'failure', True)} | {_interval(r, 'arrival', True)} | {_interval(r, 'truncation', True)} | "
            f"{r['tasks']} x {r['episodes']} ({r['seeds']} seed{'s' * (r['seeds'] != 1)}) |")
    return "\n".join(lines) + "\n\n\"safe\": yes or no when the normalised cost's interval lies on one side of 1. " \
        "Failed: a collision or leaving the road; intervals of rates are Wilson's.\n"


def tables(frame: pd.DataFrame) -> dict[str, tuple[str, str, pd.DataFrame]]:
    """Per protocol: (markdown, latex, long-form summary)."""
    out = {}
    if "train_step" in frame:  # evaluations during training are curves, not table entries
        frame = frame[frame["train_step"].isna()]
    for protocol, part in frame.groupby("protocol", sort=False):
        table = summary(part)
        blocks_md, blocks_tex = [], []
        if protocol == "thresholds":
            means = table[table["task"] == "Mean"].copy()
            means["threshold_label"] = means["threshold"].map(lambda t: f"threshold {t:g}")
            rows, cols, cells = _wide(means, "agent", "threshold_label")
            rows = agent_order(rows)
            blocks_md.append(_markdown(TITLES["thresholds"], "agent", rows, cols, cells))
            blocks_tex.append(_latex(TITLES["thresholds"], "agent", rows, cols, cells))
        else:
            for threshold, at in table.groupby("threshold", sort=False):
                title = TITLES.get(protocol, f"{protocol} at threshold {{t:g}}").format(t=threshold)
                rows, cols, cells = _wide(at, "task", "agent")
                blocks_md.append(_markdown(title, "task", rows, cols, cells))
                blocks_tex.append(_latex(title, "task", rows, cols, cells))
        out[protocol] = ("\n".join(blocks_md) + LEGEND + "\n" + mean_rows_markdown(table),
                         "\n".join(blocks_tex), table)
    return out


def build_leaderboard(results: Path | Iterable[dict[str, Any]], out: Path, figures: bool = True) -> list[Path]:
    """Write every table (and figure) that the results support to `out`; return the paths."""
    from mtsafe_bench.eval.results import read_results

    records = read_results(Path(results)) if isinstance(results, str | Path) else list(results)
    frame = results_frame(records)
    out = Path(out)
    written = []
    for protocol, (markdown, latex, table) in tables(frame).items():
        written.append(_write(out / f"table_{protocol}.md", markdown))
        written.append(_write(out / f"table_{protocol}.tex", latex))
        written.append(_write(out / f"table_{protocol}.csv", table.to_csv(index=False)))
    if figures:
        from mtsafe_bench.report.figures import leaderboard_figures

        written += leaderboard_figures(frame, out / "figures")
    return written
