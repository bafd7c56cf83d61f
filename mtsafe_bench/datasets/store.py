"""On-disk cache of datasets: one `.npz` of arrays and one `.json` record per file, written atomically.

A file is loaded only if its record exists, parses, names the expected configuration hash and
generator version, and the arrays' checksum matches; anything else (missing, partial, corrupt,
stale) is reported as absent, so the caller rebuilds it.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from mtsafe_bench.common.files import atomic_write


def data_dir() -> Path:
    """`$MTSAFE_DATA_DIR`, else `$XDG_CACHE_HOME/mtsafe-bench`, else `~/.cache/mtsafe-bench`."""
    if os.environ.get("MTSAFE_DATA_DIR"):
        return Path(os.environ["MTSAFE_DATA_DIR"]).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(cache) / "mtsafe-bench"


def checksum(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over the arrays' names, dtypes, shapes and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{a.dtype.str}|{a.shape}".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def config_hash(config: dict) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


def save(path: Path, arrays: dict[str, np.ndarray], record: dict) -> dict:
    """Write arrays then their record (the record last: a file without one is never loaded)."""
    record = {**record, "checksum": checksum(arrays)}
    meta = path.with_suffix(".json")
    meta.unlink(missing_ok=True)
    atomic_write(path, lambda h: np.savez(h, **arrays))
    atomic_write(meta, lambda h: h.write(json.dumps(record, indent=2, sort_keys=True).encode()))
    return record


def inspect(path: Path, expected_hash: str) -> tuple[tuple[dict[str, np.ndarray], dict] | None, str]:
    """The cached arrays and record (or None), and why not: "missing", "configuration changed",
    "unreadable" or "checksum mismatch" ("valid" when they load)."""
    meta = path.with_suffix(".json")
    if not meta.exists() and not path.exists():
        return None, "missing"
    try:
        record = json.loads(meta.read_text())
        if record.get("config_hash") != expected_hash:
            return None, "configuration changed"
        with np.load(path, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except Exception:  # noqa: BLE001 - a damaged file can fail in many ways (zip, npy header, JSON): rebuild it
        return None, "unreadable"
    if checksum(arrays) != record.get("checksum"):
        return None, "checksum mismatch"
    return (arrays, record), "valid"


def load(path: Path, expected_hash: str) -> tuple[dict[str, np.ndarray], dict] | None:
    """The cached arrays and record, or None if the file is missing, stale or damaged."""
    return inspect(path, expected_hash)[0]
