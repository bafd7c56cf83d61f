"""mtsafe-bench: a multi-task offline safe-RL benchmark on highway-env.

Importing the package registers the nine tasks with Gymnasium:
`gymnasium.make("mtsafe_bench/EasySparse-v0")`.
"""

from mtsafe_bench.sim.registration import register_tasks
from mtsafe_bench.sim.tasks import SPLITS, TASKS, TaskSpec, UnknownTaskError, get_split, get_task

__version__ = "0.1.0"

register_tasks()


def make(task: str, **kwargs):
    """`gymnasium.make` for a task name, with a clear error for unknown names."""
    import gymnasium

    return gymnasium.make(get_task(task).env_id, **kwargs)


__all__ = ["SPLITS", "TASKS", "TaskSpec", "UnknownTaskError", "get_split", "get_task", "make", "__version__"]
