"""The learned agents' scaling curves, drawn from the points `imitation_gap.py` wrote.

    python benchmarks/scaling_figure.py [--points runs/agent-scaling/points.jsonl] [--out docs/figures]

Two figures, one column per difficulty, rows failure rate (collision or leaving the road), arrival
rate and mean normalised reward, each with its 95% interval (Wilson; the reward's bootstrap):
`agent_scaling_data.png` against training trajectories per task (a series per agent, evaluation
setting, training steps and task set; the behaviour data's failure rate dashed), `agent_scaling_steps.png`
against training steps (a series per agent, setting, data size and task set that has two or more). Nothing is
trained or evaluated here: a point exists once `imitation_gap.py` measured it.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mtsafe_bench.common.stats import wilson_interval  # noqa: E402
from mtsafe_bench.eval.registry import get_agent  # noqa: E402

GROUPS = ("Easy (all)", "Medium (all)", "Hard (all)")
ROWS = (("failed", "failure rate"), ("arrived", "arrival rate"), ("reward", "normalised reward"))


def read_points(path: Path) -> list[dict]:
    points = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    for p in points:
        config = dict(p["config"])
        p["steps"] = config.pop("steps", None) or get_agent(p["agent"]).cls.resolve_config(None, p["preset"])["steps"]
        p["setting"] = " ".join(f"{k}={v}" for k, v in sorted(config.items()))
    return points


def value(point: dict, row: str) -> tuple[float, float, float]:
    """The row's estimate and its interval at a point."""
    if row == "reward":
        return point["reward"], *point["reward_interval"]
    k, n = point[row], point["episodes"]
    return k / n, *wilson_interval(k, n)


def draw(points: list[dict], x: str, series_of, out: Path, xlabel: str, data_line: bool, least: int) -> None:
    """One figure of `points` against `x`, a series per `series_of(point)` with `least` x values or more."""
    series = defaultdict(list)
    for p in points:
        series[series_of(p)].append(p)
    series = {k: sorted(v, key=lambda p: p[x]) for k, v in series.items() if len({p[x] for p in v}) >= least}
    fig, axes = plt.subplots(len(ROWS), len(GROUPS), figsize=(13, 9), sharex=True, squeeze=False)
    for c, group in enumerate(GROUPS):
        for r, (row, label) in enumerate(ROWS):
            ax = axes[r][c]
            for name, members in sorted(series.items()):
                part = [p for p in members if p["group"] == group]
                if not part:
                    continue
                xs = [p[x] for p in part]
                estimates = [value(p, row) for p in part]
                ax.errorbar(xs, [e[0] for e in estimates], capsize=3, marker="o", label=name,
                            yerr=[[e[0] - e[1] for e in estimates], [e[2] - e[0] for e in estimates]])
            if data_line and row == "failed":  # one dashed line per task set: its data's failure rate
                data = defaultdict(dict)
                for p in points:
                    if p["group"] == group:
                        data[len(p["tasks"])][p[x]] = p["data_failed"] / max(p["data_episodes"], 1)
                for (n_tasks, rates), style in zip(sorted(data.items()), ("k--", "k:", "k-."), strict=False):
                    xs = sorted(rates)
                    ax.plot(xs, [rates[v] for v in xs], style, marker="_", markersize=14,  # a lone point shows
                            label=f"behaviour data, {n_tasks} tasks")
            ax.set_xscale("log")
            ax.grid(alpha=0.3)
            if r == 0:
                ax.set_title(group.replace(" (all)", ""))
            if c == 0:
                ax.set_ylabel(label)
            if r == len(ROWS) - 1:
                ax.set_xlabel(xlabel)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"written {out} ({len(series)} series)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=Path, default=Path("runs/agent-scaling/points.jsonl"))
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = parser.parse_args()
    if not args.points.exists():
        raise SystemExit(f"no points at {args.points}: run benchmarks/imitation_gap.py --out {args.points.parent}")
    points = read_points(args.points)

    def label(p: dict, extra: str) -> str:
        seeds = f"{p['seeds']} seed" + "s" * (p["seeds"] > 1)
        tasks = f"{len(p['tasks'])} tasks"  # a model trained on a subset is another series
        return " ".join(part for part in (p["agent"], p["setting"], extra, tasks, seeds) if part)

    draw(points, "trajectories", lambda p: label(p, f"{p['steps']} steps"), args.out / "agent_scaling_data.png",
         "training trajectories per task", data_line=True, least=1)
    draw(points, "steps", lambda p: label(p, f"{p['trajectories']} trajectories"),
         args.out / "agent_scaling_steps.png", "training steps", data_line=False, least=2)


if __name__ == "__main__":
    main()
