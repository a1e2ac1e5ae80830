"""Flip (Sec. 5.4.1, 6): grasp the cup from the side, lift it, turn it upside down by rolling the
gripper, and set it down rim first."""

from __future__ import annotations

import numpy as np

from ela.sim.tasks import base
from ela.sim.world.arm import HOME_ROT, rpy_delta_matrix
from ela.sim.world.scene import ObjectSpec, SceneSpec

LIFT_Z = 0.16  # m, TCP height at which the cup is turned over
APPROACH = 0.10  # m, the side grasp starts this far behind (-x of) the cup's centre
SIDE_ROT = rpy_delta_matrix(0.0, -90.0, 0.0) @ HOME_ROT  # "tilt arm up 90 degrees": pointing forward


class Flip(base.Task):
    name = "flip"
    max_steps = 40

    def scene_spec(self, rng) -> SceneSpec:
        cup = ObjectSpec("cup", size=str(rng.choice(["small", "medium"])))
        others = [
            ObjectSpec(str(c), size="small")
            for c in rng.choice(["apple", "block", "sponge", "dice"], 2, replace=False)
        ]
        objects = base.layout(rng, [cup, *others], area=((0.42, 0.68), (-0.25, 0.25)), gap=0.07)
        return SceneSpec(objects, seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        return f"flip the {base.names(graph)[0]}"

    def success(self, scene) -> bool:
        """flipped: the cup stands upside down on the table and the gripper has let go of it."""
        upside_down = base.object_up(scene, 0)[2] < -0.8 and base.object_bottom(scene, 0) < 0.01
        return upside_down and not base.held(scene, 0)

    def put_down_xy(self, scene, arm) -> np.ndarray:
        """Where the turned cup goes down (m): right where it is."""
        return arm.ee_pose()[0][:2]

    def put_down_z(self, scene) -> float:
        """Height (m) of the cup's rim when it is let go."""
        return 0.004

    def teleop(self, scene, arm):
        cup = 0
        if base.holding(scene, arm, cup):
            tcp = arm.ee_pose()[0]
            if base.object_up(scene, cup)[2] > -0.8:  # not turned yet
                if tcp[2] < LIFT_Z - base.POS_TOL:
                    return self.step_toward("z", LIFT_Z - tcp[2])
                return self.say("roll", 90.0)
            xy = self.put_down_xy(scene, arm)
            return self.carry_to(scene, arm, cup, xy, self.put_down_z(scene), 0.08) or self.open_gripper()
        if arm.gripper_target < 0.5:
            return self.open_gripper()
        if base.object_up(scene, cup)[2] < -0.8:  # turned and let go: back off
            return self.say("x", -0.05)
        return self.side_grasp(scene, arm, cup)

    def side_grasp(self, scene, arm, obj: int):
        """Point the gripper forward, come from behind the object at its mid height, close."""
        tcp = arm.ee_pose()[0]
        c = base.object_centre(scene, obj)
        top = base.object_top(scene, obj)
        turn = self.orient(arm, arm.mount_pose()[1] @ SIDE_ROT)
        if turn is not None:
            if tcp[2] < top + 0.08:
                return self.step_toward("z", top + 0.1 - tcp[2])
            return turn
        behind = tcp[0] < c[0] - 0.06
        level = abs(tcp[1] - c[1]) < base.LEVEL_TOL and abs(tcp[2] - c[2]) < base.LEVEL_TOL
        if not (behind and level) and not (level and tcp[0] < c[0] + base.POS_TOL):
            return self.move_to(arm, (c[0] - APPROACH, c[1], c[2]), safe_z=top + 0.06)
        return self.step_toward("x", c[0] - tcp[0]) or self.close_gripper()
