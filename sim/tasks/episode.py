"""Run a task's scripted teleoperator in a scene without rendering (fast checks, data collection)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ela.sim.tasks.base import Task
from ela.sim.world.arm import Arm
from ela.sim.world.scene import build_scene


@dataclass
class TeleopEpisode:
    """The outcome of one scripted episode."""

    task: str  # task name
    seed: int  # the seed the scene was drawn with
    instruction: str  # what the teleoperator was asked to do
    success: bool  # the task's predicate at the end
    supervisions: list[int] = field(default_factory=list)  # vocabulary ids, in order
    steps: int = 0  # supervisions given


def build_task_scene(task: Task, seed: int, image_size: int = 128):
    """(scene, arm) for `task` drawn with `seed`, in the task's initial state."""
    spec = task.scene_spec(np.random.default_rng(seed))
    scene = build_scene(spec, with_arm=True, image_size=image_size)
    arm = Arm(scene.model, scene.data, prefix="arm/")
    task.setup(scene, arm)
    return scene, arm


def names_graph(scene) -> dict:
    """The part of the scene graph that instructions use (ids, names, categories, colours), read
    without rendering; `scene.graph()` gives the full graph."""
    objs = [
        {"id": o.id, "name": o.name, "category": o.category, "color": o.color, "size": o.size}
        for o in scene.objects
    ]
    return {"objects": objs, "fixtures": [{"name": f.name, "kind": f.kind} for f in scene.fixtures]}


def run_teleop(task: Task, seed: int) -> TeleopEpisode:
    """Let the scripted teleoperator drive `task` (seeded) until success or `task.max_steps`."""
    scene, arm = build_task_scene(task, seed)
    ep = TeleopEpisode(task.name, seed, task.instruction(names_graph(scene)), False)
    while ep.steps < task.max_steps and not task.success(scene):
        action = task.teleop(scene, arm)
        arm.apply(action.delta)
        ep.supervisions.append(action.id)
        ep.steps += 1
    ep.success = task.success(scene)
    scene.close()
    return ep
