"""The three tasks of the paper, one module each (docs/design.md §4)."""

from __future__ import annotations

from dppt.sim.tasks.base import (
    DISTRACTOR_FAMILIES,
    PLACEMENTS,
    Observation,
    Outcome,
    Scene,
    Task,
)
from dppt.sim.tasks.grasp import Grasp
from dppt.sim.tasks.reach import Reach, discretise
from dppt.sim.tasks.throw import Throw

TASKS: dict[str, type[Task]] = {"reach": Reach, "grasp": Grasp, "throw": Throw}


def make_task(name: str, world: str | None = None, **kwargs) -> Task:
    """Build a task by name (``reach``, ``grasp``, ``throw``) in a world (``sim``, ``robot``)."""
    if name not in TASKS:
        raise ValueError(f"task must be one of {tuple(TASKS)}, got {name!r}")
    return TASKS[name](world, **kwargs)


__all__ = ["DISTRACTOR_FAMILIES", "PLACEMENTS", "TASKS", "Grasp", "Observation", "Outcome",
           "Reach", "Scene", "Task", "Throw", "discretise", "make_task"]
