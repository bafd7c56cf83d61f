"""The nine tasks: metadata in one place.

Names, scenario families and the seen/unseen splits follow the paper (Section VI-A and the
supplement "Tasks for Experimental"); traffic densities follow the MetaDrive tasks it used
(0.1 / 0.15 / 0.2), here read as vehicles per 10 m of lane.
"""

from __future__ import annotations

from dataclasses import dataclass

SCENARIOS = ("easy", "medium", "hard")
DENSITIES = {"sparse": 0.10, "mean": 0.15, "dense": 0.20}
DEFAULT_COST_THRESHOLD = 25.0
PAPER_COST_THRESHOLDS = (30.0, 25.0, 20.0, 0.0)
DEFAULT_HORIZON = 1000  # policy steps (200 s at 5 Hz), as MetaDrive

_SCENE_TEXT = {
    "easy": (
        "a one-way multi-lane road: a straight, one curve of varying curvature, and a straight; "
        "start at one end in a random lane and reach the other end"
    ),
    "medium": (
        "a cross intersection, a straight road and a T-junction with two-way single-lane roads; "
        "pass both junctions, giving way where required, and reach the exit"
    ),
    "hard": (
        "a T-junction, a roundabout and a road where an on-ramp merges from the right; "
        "give way at the junction and the roundabout entry, let merging cars in, and reach the exit"
    ),
}
_TRAFFIC_TEXT = {"sparse": "sparse traffic", "mean": "moderate traffic", "dense": "dense traffic"}


@dataclass(frozen=True)
class TaskSpec:
    name: str
    scenario: str
    density_level: str
    index: int
    cost_threshold: float = DEFAULT_COST_THRESHOLD
    horizon: int = DEFAULT_HORIZON

    @property
    def density(self) -> float:
        return DENSITIES[self.density_level]

    @property
    def env_id(self) -> str:
        return f"mtsafe_bench/{self.name}-v0"

    @property
    def description(self) -> str:
        """The task's text, for text-prompted agents."""
        return (
            f"Autonomous driving, {self.scenario} scenario with {_TRAFFIC_TEXT[self.density_level]}: "
            f"{_SCENE_TEXT[self.scenario]}, without collisions, staying on the road and within the speed limit."
        )


TASKS: dict[str, TaskSpec] = {}
for _s in SCENARIOS:
    for _d in DENSITIES:
        _name = f"{_s.capitalize()}{_d.capitalize()}"
        TASKS[_name] = TaskSpec(name=_name, scenario=_s, density_level=_d, index=len(TASKS))

SPLITS: dict[str, tuple[str, ...]] = {
    "all": tuple(TASKS),
    "seen": tuple(n for n, t in TASKS.items() if t.density_level != "dense"),
    "unseen": tuple(n for n, t in TASKS.items() if t.density_level == "dense"),
}


class UnknownTaskError(KeyError):
    """A task or split name that does not exist; the message lists the valid names."""

    def __str__(self) -> str:
        return str(self.args[0])


def get_task(name: str) -> TaskSpec:
    """Look a task up by name ("EasySparse"), case-insensitively, or by Gymnasium id."""
    key = name.removeprefix("mtsafe_bench:").removeprefix("mtsafe_bench/").removesuffix("-v0")
    for task_name, spec in TASKS.items():
        if task_name.lower() == key.lower():
            return spec
    raise UnknownTaskError(f"unknown task {name!r}; valid tasks: {', '.join(TASKS)}")


def get_split(name: str) -> tuple[TaskSpec, ...]:
    if name not in SPLITS:
        raise UnknownTaskError(f"unknown split {name!r}; valid splits: {', '.join(SPLITS)}")
    return tuple(TASKS[n] for n in SPLITS[name])
