"""Place (Sec. 5.4.1, 3): the episode starts with the object in the gripper; put it on the box."""

from __future__ import annotations

import numpy as np

from ela.sim.tasks import base
from ela.sim.world.scene import ObjectSpec, SceneSpec

HELD = ("block", "cup", "dice", "stamp")  # light enough to hold firmly from the top
TARGETS = ("box",)


class PlaceOn(base.Task):
    name = "place_on"
    max_steps = 30
    held_categories = HELD
    target_categories = TARGETS
    verb = "place"
    starts_held = True  # the paper's Place starts with the object grasped
    margin = 0.015  # m, the object's centre must be this far inside the target's edge

    def scene_spec(self, rng) -> SceneSpec:
        obj = ObjectSpec(str(rng.choice(self.held_categories)), size=str(rng.choice(["small", "medium"])))
        target = ObjectSpec(
            str(rng.choice(self.target_categories)), size=str(rng.choice(["small", "medium"]))
        )
        other = ObjectSpec(str(rng.choice(["apple", "sponge", "ball"])), size="small")
        objects = base.layout(rng, [obj, target, other], gap=0.05)
        return SceneSpec(objects, seed=int(rng.integers(1 << 31)))

    def setup(self, scene, arm) -> None:
        arm.home()
        for _ in range(30 if self.starts_held else 0):  # grasp it (not part of the episode)
            act = self.pick(scene, arm, 0, lift_z=base.object_top(scene, 1) + 0.1)
            if act is None:
                break
            arm.apply(act.delta)

    def instruction(self, graph: dict) -> str:
        n = base.names(graph)
        return f"{self.verb} the {n[0]} on the {n[1]}"

    def on_target(self, scene) -> bool:
        """The object rests on the target: its lowest point at or above the target's top (-1 cm) and
        its centre inside the target's outline by `margin`."""
        half = np.abs(base.object_extents(scene, 1)[1][:2]).min()
        inside = base.horizontal_distance(base.object_centre(scene, 0), base.object_centre(scene, 1))
        return inside < half - self.margin and base.object_bottom(scene, 0) > base.object_top(scene, 1) - 0.01

    def success(self, scene) -> bool:
        """placed: the object is on the target and the gripper has let go of it."""
        return self.on_target(scene) and not base.held(scene, 0)

    def teleop(self, scene, arm):
        if base.holding(scene, arm, 0):
            top = base.object_top(scene, 1)
            c = base.object_centre(scene, 1)
            return self.carry_to(scene, arm, 0, c[:2], top + 0.005, top + 0.04) or self.open_gripper()
        if arm.gripper_target < 0.5:
            return self.open_gripper()
        if self.on_target(scene):
            return self.say("z", 0.05)
        return self.pick(scene, arm, 0, lift_z=0.0) or self.say("z", 0.01)
