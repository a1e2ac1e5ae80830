"""Push (Sec. 5.4.1, 5): put the closed gripper behind object 0 and push it until it meets object 1."""

from __future__ import annotations

import numpy as np

from ela.sim.tasks import base
from ela.sim.world.scene import ObjectSpec, SceneSpec

PUSHED = ("block", "dice", "box")
PUSH_Z = 0.025  # m, TCP height while pushing (fingertips 1 cm above the table)
BEHIND = 0.03  # m, from the pushed object's side to the TCP when the push starts


class PushTo(base.Task):
    name = "push_to"
    max_steps = 30

    def scene_spec(self, rng) -> SceneSpec:
        a = ObjectSpec(str(rng.choice(PUSHED)), size="medium", yaw=float(rng.uniform(-20, 20)))
        b = ObjectSpec("block", size="medium", yaw=float(rng.uniform(-20, 20)))
        d = float(rng.uniform(0.14, 0.22)) * float(rng.choice([-1, 1]))
        if rng.random() < 0.5:  # push sideways (along y)
            y0 = -d / 2 + float(rng.uniform(-0.03, 0.03))
            a.pos, b.pos = (float(rng.uniform(0.42, 0.62)), y0), None
            b.pos = (a.pos[0] + float(rng.uniform(-0.01, 0.01)), y0 + d)
        else:  # push forward (along +x)
            a.pos = (float(rng.uniform(0.38, 0.44)), float(rng.uniform(-0.2, 0.2)))
            b.pos = (a.pos[0] + abs(d), a.pos[1] + float(rng.uniform(-0.01, 0.01)))
        other = ObjectSpec(str(rng.choice(["apple", "cup", "sponge"])), size="small")
        objects = base.layout(rng, [a, b, other], gap=0.04)
        return SceneSpec(objects, seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        n = base.names(graph)
        return f"push the {n[0]} to the {n[1]}"

    def reach(self, scene) -> float:
        """Centre distance (m) at which the two objects touch, plus 3 cm."""
        r = [max(np.abs(base.object_extents(scene, i)[1][:2])) for i in (0, 1)]
        return r[0] + r[1] + 0.03

    def success(self, scene) -> bool:
        """met: the pushed object's centre is within touching distance (+3 cm) of the goal object."""
        a, b = base.object_centre(scene, 0), base.object_centre(scene, 1)
        return base.horizontal_distance(a, b) < self.reach(scene)

    def teleop(self, scene, arm):
        if arm.gripper_target > 0.5:
            return self.close_gripper()
        a, b = base.object_centre(scene, 0), base.object_centre(scene, 1)
        k = int(np.argmax(np.abs(b[:2] - a[:2])))  # push along the dominant axis
        u = np.zeros(3)
        u[k] = np.sign(b[k] - a[k])
        half = max(np.abs(base.object_extents(scene, 0)[1][:2]))
        start = a - u * (half + BEHIND)
        start[2] = PUSH_Z
        tcp = arm.ee_pose()[0]
        lateral = 1 - k
        aligned = abs(tcp[lateral] - a[lateral]) < 0.012 and tcp[2] < PUSH_Z + 0.01
        behind = np.dot(a - tcp, u) > half
        if aligned and behind:
            remaining = np.dot(b - a, u) - self.reach(scene) + 0.02
            return self.step_toward("xy"[k], u[k] * max(remaining, 0.01))
        top = base.object_top(scene, 0)
        return self.move_to(arm, start, safe_z=top + 0.05) or self.say("xy"[k], u[k] * 0.01)
