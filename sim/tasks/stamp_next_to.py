"""Stamp (Sec. 5.4.2, 8): grasp the stamp, carry it next to the named object and press it onto the
table there."""

from __future__ import annotations

import numpy as np

from ela.sim.tasks import base
from ela.sim.world.scene import ObjectSpec, SceneSpec

NEXT_TO = (0.06, 0.14)  # m, centre distance from the landmark that counts as "next to"
OFFSET = 0.09  # m, where the teleoperator aims, beside the landmark along y
LANDMARKS = ("star", "block", "apple", "mug")


class StampNextTo(base.Task):
    name = "stamp_next_to"
    family = "novel"
    max_steps = 40

    def scene_spec(self, rng) -> SceneSpec:
        stamp = ObjectSpec("stamp", size="medium", yaw=float(rng.uniform(-30, 30)))
        mark = ObjectSpec(str(rng.choice(LANDMARKS)), size="medium")
        mark.pos = (float(rng.uniform(0.42, 0.64)), float(rng.uniform(-0.1, 0.1)))
        while True:  # the stamp starts well away from where it should go
            stamp.pos = (float(rng.uniform(0.40, 0.66)), float(rng.uniform(-0.26, 0.26)))
            if np.hypot(stamp.pos[0] - mark.pos[0], stamp.pos[1] - mark.pos[1]) > 0.18:
                break
        return SceneSpec(base.layout(rng, [stamp, mark]), seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        return f"stamp next to the {base.names(graph)[1]}"

    def success(self, scene) -> bool:
        """stamped: the held stamp stands upright, pressed on the table 6-14 cm from the landmark."""
        d = base.horizontal_distance(base.object_centre(scene, 0), base.object_centre(scene, 1))
        pressed = base.object_bottom(scene, 0) < 0.005 and base.object_up(scene, 0)[2] > 0.95
        return base.held(scene, 0) and pressed and NEXT_TO[0] <= d <= NEXT_TO[1]

    def teleop(self, scene, arm):
        if not base.holding(scene, arm, 0):
            return self.pick(scene, arm, 0, lift_z=base.object_top(scene, 1) + 0.12) or self.say("z", 0.01)
        stamp, mark, tcp = base.object_centre(scene, 0), base.object_centre(scene, 1), arm.ee_pose()[0]
        side = 1.0 if stamp[1] >= mark[1] else -1.0
        goal = mark[:2] + np.array([0.0, side * OFFSET]) + (tcp[:2] - stamp[:2])
        clear = base.object_top(scene, 1) + 0.03
        return self.carry_to(scene, arm, 0, goal, -0.004, clear) or self.say("z", -0.01)
