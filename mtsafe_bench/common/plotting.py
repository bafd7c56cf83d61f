"""Matplotlib, headless, and atomic figure files (shared by the dataset cards and the leaderboard)."""

from __future__ import annotations

from pathlib import Path

from mtsafe_bench.common.files import atomic_write


def pyplot():
    """`matplotlib.pyplot` on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> Path:
    atomic_write(path, lambda handle: fig.savefig(handle, format="png", dpi=110, bbox_inches="tight"))
    pyplot().close(fig)
    return path
