"""How many threads torch may use in this process."""

from __future__ import annotations

import os


def limit_threads(count: int) -> None:
    """Torch intra-op threads for this process (several evaluation workers must not oversubscribe)."""
    import torch

    torch.set_num_threads(max(1, count))
    os.environ["OMP_NUM_THREADS"] = str(max(1, count))
