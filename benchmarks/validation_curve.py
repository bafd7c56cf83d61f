"""A curve over validation evaluations of one model's snapshots (or of any labelled settings): a
table and a figure of failure, arrival and standing rates (Wilson intervals) and mean cost per
difficulty.

    python benchmarks/validation_curve.py 3000=/tmp/s3000.jsonl 6000=/tmp/final.jsonl \
        [--xlabel "training steps"] [--out docs/figures/cdcp_validation_steps.png]

Each file is `benchmarks/validate.py --out`'s; the labels are numbers (the x axis). Only the
episodes every file holds are counted, so each point stands on the same episodes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from validate import MEASURES, by_difficulty, load  # noqa: E402

from mtsafe_bench.common.stats import episode_interval, rate_text, wilson_interval  # noqa: E402

RATES = {"failed": "failure rate", "arrived": "arrival rate", "stood": "standing until the horizon"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("points", nargs="+", metavar="X=FILE")
    parser.add_argument("--xlabel", default="training steps")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    curves = {float(x): load(Path(path)) for x, path in (item.split("=", 1) for item in args.points)}
    shared = sorted(set.intersection(*(set(records) for records in curves.values())))
    groups = by_difficulty(shared)
    table = {}
    for x, records in sorted(curves.items()):
        for group, keys in groups.items():
            rows = [records[k] for k in keys]
            counts = {m: int(sum(MEASURES[m](r) for r in rows)) for m in RATES}
            cost = np.array([r["cost"] for r in rows])
            table[x, group] = (counts, len(rows), cost.mean(), episode_interval(cost[None, None, :]))
            print(f"{x:8g} {group:6s} " + " ".join(f"{m} {rate_text(counts[m], len(rows))}" for m in RATES)
                  + f"  cost {cost.mean():.1f}  reward {np.mean([r['reward'] for r in rows]):.1f}")
    if args.out is None:
        return
    xs = sorted(curves)
    fig, axes = plt.subplots(1, len(RATES) + 1, figsize=(16, 4))
    for group in groups:
        for ax, measure in zip(axes, RATES, strict=False):
            values = [table[x, group] for x in xs]
            rates = [v[0][measure] / v[1] for v in values]
            bounds = [wilson_interval(v[0][measure], v[1]) for v in values]
            ax.errorbar(xs, rates, yerr=[[r - b[0] for r, b in zip(rates, bounds, strict=True)],
                                         [b[1] - r for r, b in zip(rates, bounds, strict=True)]],
                        marker="o", capsize=3, label=group)
            ax.set_title(RATES[measure])
        costs = [table[x, group][2] for x in xs]
        intervals = [table[x, group][3] for x in xs]
        axes[-1].errorbar(xs, costs, yerr=[[c - i[0] for c, i in zip(costs, intervals, strict=True)],
                                           [i[1] - c for c, i in zip(costs, intervals, strict=True)]],
                          marker="o", capsize=3, label=group)
        axes[-1].set_title("mean cost")
    for ax in axes:
        ax.set_xlabel(args.xlabel)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
