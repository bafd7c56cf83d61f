"""The compiled kernels' cache, kept in step with their sources.

numba checks a cached kernel against its own file only (its modification time and size): after an
edit of a kernel in one file (or a `git pull` that changes it), the cached kernels of the other
files that call it would load the old machine code, and a simulation would silently run code that
is no longer in the checkout. So the cache beside the kernels (`__pycache__`, numba's default for a
writable checkout or venv) is stamped with a digest of every source file here and emptied when it
changes. A read-only install, whose kernels numba caches in its user-wide folder, is not guarded:
there the sources change only with a reinstall.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

STAMP = "kernels.sha256"


def sources_digest(folder: Path) -> str:
    """A digest of the names and bytes of the Python files in `folder`."""
    digest = hashlib.sha256()
    for path in sorted(folder.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def drop_stale_kernels(folder: Path) -> bool:
    """Empty `folder/__pycache__` of numba's cache files (`*.nbi`, `*.nbc`) unless its stamp holds
    the digest of `folder`'s sources, then stamp it. Returns whether anything was dropped."""
    cache, digest = folder / "__pycache__", sources_digest(folder)
    try:
        if (cache / STAMP).read_text() == digest:
            return False
    except OSError:
        pass
    try:
        stale = [*cache.glob("*.nbi"), *cache.glob("*.nbc")]
        for path in stale:
            path.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        (cache / STAMP).write_text(digest)
    except OSError:  # a read-only folder: numba caches elsewhere
        return False
    return bool(stale)
