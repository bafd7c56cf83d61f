"""Evaluation results: one JSON line per finished episode, appended the moment it finishes.

Each line goes out in a single `write` on a file opened for appending, then `fsync`: a crash can
at worst leave a torn last line, which `read_results` skips (with a warning) and the resumed run
recomputes. Nothing finished is ever rewritten.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

EPISODE_KEY = ("task", "threshold", "seed", "episode")


@functools.cache
def code_version() -> str:
    """The package version, plus the git commit when running from a checkout (`+dirty` if edited)."""
    from mtsafe_bench import __version__

    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return __version__
    return f"{__version__}+{commit}{'.dirty' if dirty else ''}"


def append_result(path: Path, record: dict[str, Any]) -> None:
    """Append one finished episode, durably. After a torn last line (a killed writer) the record
    starts on a fresh line, so the torn one costs only itself."""
    path.parent.mkdir(parents=True, exist_ok=True)
    line = (json.dumps(record, sort_keys=True) + "\n").encode()
    fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        size = os.fstat(fd).st_size
        if size and os.pread(fd, 1, size - 1) != b"\n":
            line = b"\n" + line
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def read_results(paths: Path | Iterable[Path]) -> list[dict[str, Any]]:
    """All complete records of the given files (or of every `*.jsonl` under a folder)."""
    if isinstance(paths, Path | str):
        root = Path(paths)
        paths = sorted(root.rglob("*.jsonl")) if root.is_dir() else [root]
    records = []
    for path in paths:
        if not Path(path).exists():
            continue
        for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
            if not line.strip():
                continue
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                warnings.warn(f"{path}:{number}: skipping a torn or corrupt result line (it will be rerun)",
                              stacklevel=2)
    return records


def episode_key(record: dict[str, Any]) -> tuple:
    return tuple(float(record[k]) if k == "threshold" else record[k] for k in EPISODE_KEY)


def finished_episodes(path: Path) -> set[tuple]:
    """Keys (task, threshold, seed, episode) of the episodes already in a results file."""
    return {episode_key(r) for r in read_results(path)}
