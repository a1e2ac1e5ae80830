"""Slide (Sec. 5.4.1, 8): grasp the object and slide it along the table until it is by the other one."""

from __future__ import annotations

import numpy as np

from ela.sim.tasks import base
from ela.sim.world.scene import ObjectSpec, SceneSpec

SLID = ("dice", "toy_car", "block")
GOALS = ("rubber_duck", "eraser", "block", "mug")


class SlideTo(base.Task):
    name = "slide_to"
    max_steps = 40

    def scene_spec(self, rng) -> SceneSpec:
        a = ObjectSpec(str(rng.choice(SLID)), size="medium", yaw=float(rng.uniform(-15, 15)))
        b = ObjectSpec(str(rng.choice(GOALS)), size="medium")
        d = float(rng.uniform(0.15, 0.24)) * float(rng.choice([-1, 1]))
        if rng.random() < 0.5:
            a.pos = (float(rng.uniform(0.42, 0.62)), -d / 2)
            b.pos = (a.pos[0] + float(rng.uniform(-0.02, 0.02)), d / 2)
        else:
            a.pos = (float(rng.uniform(0.38, 0.44)), float(rng.uniform(-0.2, 0.2)))
            b.pos = (a.pos[0] + abs(d), a.pos[1] + float(rng.uniform(-0.02, 0.02)))
        other = ObjectSpec(str(rng.choice(["apple", "cup", "sponge"])), size="small")
        return SceneSpec(base.layout(rng, [a, b, other], gap=0.04), seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        n = base.names(graph)
        return f"slide the {n[0]} to the {n[1]}"

    def near(self, scene) -> float:
        r = [max(np.abs(base.object_extents(scene, i)[1][:2])) for i in (0, 1)]
        return r[0] + r[1] + 0.05

    def success(self, scene) -> bool:
        """slid: the object is on the table within 5 cm of touching the goal, and let go of."""
        a, b = base.object_centre(scene, 0), base.object_centre(scene, 1)
        on_table = base.object_bottom(scene, 0) < 0.01
        return base.horizontal_distance(a, b) < self.near(scene) and on_table and not base.held(scene, 0)

    def teleop(self, scene, arm):
        if base.holding(scene, arm, 0):
            a, b = base.object_centre(scene, 0), base.object_centre(scene, 1)
            k = int(np.argmax(np.abs(b[:2] - a[:2])))
            remaining = abs(b[k] - a[k]) - self.near(scene) + 0.025  # m still to slide, along the table
            if remaining < base.POS_TOL:
                return self.open_gripper()
            return self.step_toward("xy"[k], np.sign(b[k] - a[k]) * remaining) or self.open_gripper()
        if arm.gripper_target < 0.5:
            return self.open_gripper()
        return self.pick(scene, arm, 0, lift_z=0.0) or self.say("z", 0.01)
