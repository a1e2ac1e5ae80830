"""Point (Sec. 5.4.1, 1): bring the gripper right above the named object, without touching it."""

from __future__ import annotations

from ela.sim.tasks import base
from ela.sim.world.scene import ObjectSpec, SceneSpec

CATEGORIES = ("mug", "apple", "banana", "block", "can", "ball", "phone", "toy_car", "bowl")
HOVER = (0.02, 0.10)  # m, fingertips between these heights above the object's top count as pointing


class PointTo(base.Task):
    name = "point_to"
    max_steps = 20

    def scene_spec(self, rng) -> SceneSpec:
        cats = rng.choice(CATEGORIES, size=3, replace=False)
        objects = base.layout(
            rng, [ObjectSpec(str(c), size=str(rng.choice(["small", "medium"]))) for c in cats]
        )
        return SceneSpec(objects, seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        return f"point to the {base.names(graph)[0]}"

    def success(self, scene) -> bool:
        """pointing: the TCP is within 3 cm of the object horizontally, hovering 2-10 cm above its top."""
        tcp = scene.data.site_xpos[scene.model.site("arm/tcp").id]
        above = tcp[2] - base.PAD_DROP - base.object_top(scene, 0)
        close = base.horizontal_distance(tcp, base.object_centre(scene, 0)) < 0.03
        return close and HOVER[0] <= above <= HOVER[1]

    def teleop(self, scene, arm):
        c = base.object_centre(scene, 0)
        target = (c[0], c[1], base.object_top(scene, 0) + base.PAD_DROP + 0.05)
        return self.move_to(arm, target) or self.say("z", -0.01)
