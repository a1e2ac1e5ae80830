"""Pick (Sec. 5.4.1, 4): find the object and grasp it; success = it is held 5 cm above the table."""

from __future__ import annotations

from ela.sim.tasks import base
from ela.sim.world.scene import ObjectSpec, SceneSpec

TARGETS = ("block", "dice", "cup", "stamp", "can", "apple")  # graspable from above by the gripper
DISTRACTORS = ("plate", "book", "ball", "sponge", "mug", "orange")


class PickUp(base.Task):
    name = "pick_up"
    max_steps = 30

    def scene_spec(self, rng) -> SceneSpec:
        target = ObjectSpec(str(rng.choice(TARGETS)), size=str(rng.choice(["small", "medium"])))
        others = [ObjectSpec(str(c), size="small") for c in rng.choice(DISTRACTORS, size=2, replace=False)]
        objects = base.layout(rng, [target, *others])
        return SceneSpec(objects, seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        return f"pick up the {base.names(graph)[0]}"

    def success(self, scene) -> bool:
        """lifted: the object's lowest point is 5 cm or more above the table and both fingers hold it."""
        return base.object_bottom(scene, 0) > 0.05 and base.held(scene, 0)

    def teleop(self, scene, arm):
        return self.pick(scene, arm, 0, lift_z=0.2) or self.say("z", 0.05)
