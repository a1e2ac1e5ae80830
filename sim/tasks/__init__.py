"""The task registry (CLIP-RT's Common and Novel tasks, PAPER.md Sec. 5.4): one small file per task.

`TASKS` maps a name to its Task class; `make_task(name)` builds one and names the known tasks on a
typo. Each task: `scene_spec(rng)`, `setup(scene, arm)`, `instruction(graph)`, `success(scene)`,
`max_steps`, and a scripted language teleoperator `teleop(scene, arm) -> Action`.
"""

from __future__ import annotations

from ela.sim.tasks.base import Task
from ela.sim.tasks.close_laptop import CloseLaptop
from ela.sim.tasks.flip import Flip
from ela.sim.tasks.hide_under_cup import HideUnderCup
from ela.sim.tasks.knock_over import KnockOver
from ela.sim.tasks.move_onto import MoveOnto
from ela.sim.tasks.open_drawer import OpenDrawer
from ela.sim.tasks.open_trash_can import OpenTrashCan
from ela.sim.tasks.pick_up import PickUp
from ela.sim.tasks.place_on import PlaceOn
from ela.sim.tasks.point_to import PointTo
from ela.sim.tasks.pour_into_bowl import PourIntoBowl
from ela.sim.tasks.push_to import PushTo
from ela.sim.tasks.slide_to import SlideTo
from ela.sim.tasks.stamp_next_to import StampNextTo

TASKS: dict[str, type[Task]] = {
    cls.name: cls
    for cls in [
        PointTo,
        PickUp,
        PushTo,
        PlaceOn,
        MoveOnto,
        SlideTo,
        KnockOver,
        Flip,
        HideUnderCup,
        PourIntoBowl,
        StampNextTo,
        CloseLaptop,
        OpenDrawer,
        OpenTrashCan,
    ]
}


def make_task(name: str) -> Task:
    """A new instance of the task `name`; an unknown name lists the known ones."""
    if name not in TASKS:
        raise KeyError(f"unknown task {name!r}; known tasks: {', '.join(sorted(TASKS))}")
    return TASKS[name]()


__all__ = ["TASKS", "Task", "make_task"]
