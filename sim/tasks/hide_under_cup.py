"""Hide (Sec. 5.4.2, 9): grasp the cup, turn it upside down and put it over the object to hide it."""

from __future__ import annotations

from ela.sim.tasks import base
from ela.sim.tasks.flip import Flip
from ela.sim.world.scene import ObjectSpec, SceneSpec

HIDDEN = ("eraser", "battery", "dice")  # small and flat enough to go under an upturned cup


class HideUnderCup(Flip):
    name = "hide_under_cup"
    family = "novel"
    max_steps = 45

    def scene_spec(self, rng) -> SceneSpec:
        cup = ObjectSpec("cup", size="medium")
        hidden = ObjectSpec(str(rng.choice(HIDDEN)), size="small", yaw=float(rng.uniform(-30, 30)))
        other = ObjectSpec(str(rng.choice(["apple", "sponge", "block"])), size="small")
        objects = base.layout(rng, [cup, hidden, other], area=((0.42, 0.68), (-0.25, 0.25)), gap=0.07)
        return SceneSpec(objects, seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        n = base.names(graph)
        return f"hide the {n[1]} with the {n[0]}"

    def success(self, scene) -> bool:
        """hidden: the cup is upside down right over the object (centres within 2.5 cm), let go of."""
        over = base.horizontal_distance(base.object_centre(scene, 0), base.object_centre(scene, 1)) < 0.025
        return base.object_up(scene, 0)[2] < -0.8 and over and not base.held(scene, 0)

    def put_down_xy(self, scene, arm):
        c, tcp, cup = base.object_centre(scene, 1), arm.ee_pose()[0], base.object_centre(scene, 0)
        return c[:2] + (tcp[:2] - cup[:2])  # put the cup's centre, not the TCP, over the object

    def put_down_z(self, scene) -> float:
        return base.object_top(scene, 1) + 0.004
