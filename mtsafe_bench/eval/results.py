"""Evaluation results: one JSON line per finished episode, appended the moment it finishes.

Each line goes out in a single `write` on a file opened for appending, then `fsync`: a crash can
at worst leave a torn last line, which `read_results` skips (with a warning) and the resumed run
recomputes. No episode is written twice (`append_result`'s `key`), and every record names the model
that played it (`model_id`). A finished record is rewritten only to move it out of the way, when its
model is gone and another was trained in its place (`set_aside`): it goes to `superseded/`, never away.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import subprocess
import warnings
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from mtsafe_bench.common.files import atomic_write

try:
    import fcntl
except ImportError:  # not on Windows: writers there are not locked against each other
    fcntl = None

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


@functools.cache
def cpu_model() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo, else `platform`): training and evaluation times,
    and torch's rounding, depend on it, so the job log records it."""
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def model_id(path: Path) -> str:
    """A short hash of a trained model's bytes (a file, or a folder's files in name order). Records
    carry it because a model trained again is another model: torch's kernels, and so its weights,
    differ between CPUs, so a run resumed elsewhere must not report old episodes as the new model's."""
    path = Path(path)
    digest = hashlib.sha256()
    for part in sorted(path.rglob("*")) if path.is_dir() else [path]:
        if part.is_file():
            digest.update(part.relative_to(path).as_posix().encode() if part != path else b"")
            with part.open("rb") as handle:
                for block in iter(lambda: handle.read(1 << 20), b""):
                    digest.update(block)
    return digest.hexdigest()[:16]


def _locked(path: Path) -> int:
    """An open descriptor of `path` (made if missing) under an exclusive lock, and still the file
    that `path` names: a writer that waited while `set_aside` replaced the file opens the new one."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX)  # released when the file is closed
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)


def append_result(path: Path, record: dict[str, Any], key: Sequence[str] | None = None) -> bool:
    """Append one finished episode, durably. After a torn last line (a killed writer) the record
    starts on a fresh line, so the torn one costs only itself.

    With `key` (the fields that name one episode in this file), the record is written only if the
    file holds no record with the same values, checked under an exclusive lock on the file: a
    results file never holds two lines for one episode, whoever writes it. Returns whether it wrote."""
    path.parent.mkdir(parents=True, exist_ok=True)
    line = (json.dumps(record, sort_keys=True) + "\n").encode()
    fd = _locked(path)
    try:
        if key is not None and record_key(record, key) in _keys_in(fd, path, tuple(key)):
            return False
        size = os.fstat(fd).st_size
        if size and os.pread(fd, 1, size - 1) != b"\n":
            line = b"\n" + line
        os.write(fd, line)
        os.fsync(fd)
        if key is not None:
            _keys_in(fd, path, tuple(key))  # this record's key joins the set
        return True
    finally:
        os.close(fd)


def set_aside(path: Path, stale: Callable[[dict[str, Any]], bool], archive: Path) -> int:
    """Move the records of `path` for which `stale` holds to the end of `archive`, keeping every
    other line (torn ones included) byte for byte. The archive is written first, then `path` is
    replaced under its lock: a crash in between leaves a record in both places, never in neither.
    Returns how many records moved."""
    if not Path(path).exists():
        return 0
    fd = _locked(path)
    try:
        size = os.fstat(fd).st_size
        lines = os.pread(fd, size, 0).splitlines(keepends=True)
        moved, kept = [], []
        for line in lines:
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                record = None
            if isinstance(record, dict) and stale(record):
                moved.append(record)
            else:
                kept.append(line)
        if not moved:
            return 0
        for record in moved:
            append_result(archive, record)
        atomic_write(Path(path), lambda handle: handle.write(b"".join(kept)))
        return len(moved)
    finally:
        os.close(fd)


def record_key(record: dict[str, Any], fields: Sequence[str]) -> tuple:
    """The values of `fields` in a record, comparable across writers (a threshold 25 is 25.0)."""
    values = (record.get(f) for f in fields)
    return tuple(json.dumps(float(v) if f == "threshold" and v is not None else v, sort_keys=True)
                 for f, v in zip(fields, values, strict=True))


_SEEN: dict[tuple[str, tuple[str, ...]], tuple[int, int, set[tuple]]] = {}  # (path, fields): (inode, offset, keys)


def _keys_in(fd: int, path: Path, fields: tuple[str, ...]) -> set[tuple]:
    """The keys of the records in the open file `fd`, read incrementally: only the bytes written
    since the last call (by any process) are parsed. A torn last line is read again next time."""
    inode = os.fstat(fd).st_ino
    inode_seen, offset, keys = _SEEN.get((str(path), fields), (inode, 0, set()))
    if inode_seen != inode or offset > os.fstat(fd).st_size:  # replaced or truncated: start over
        offset, keys = 0, set()
    tail = os.pread(fd, os.fstat(fd).st_size - offset, offset)
    complete = tail[:tail.rfind(b"\n") + 1]
    for raw in complete.splitlines():
        try:
            keys.add(record_key(json.loads(raw), fields))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue  # a torn or corrupt line names no episode
    _SEEN[(str(path), fields)] = (inode, offset + len(complete), keys)
    return keys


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
