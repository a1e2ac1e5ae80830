"""Open the trash can (Sec. 5.4.2, 7): point the closed gripper forward under the lid's tab and lift."""

from __future__ import annotations

import numpy as np

from ela.sim.cliprt.std import StdConstraints
from ela.sim.tasks import base
from ela.sim.world.arm import HOME_ROT, rpy_delta_matrix
from ela.sim.world.scene import ObjectSpec, SceneSpec

SIDE_ROT = rpy_delta_matrix(0.0, -90.0, 0.0) @ HOME_ROT  # pointing forward, fingers side by side
PAD_HALF = 0.012  # m, half the pads' thickness, vertical when pointing forward
APPROACH = 0.08  # m, the tab is approached from this far in front (-x)
OPEN = 0.45  # openness (of 100 deg) that counts as open


class OpenTrashCan(base.Task):
    name = "open_trash_can"
    family = "novel"
    max_steps = 50
    fixtures = ("trash_can",)
    # the gripper goes in under the tab from in front and below (forward first would press the lid shut)
    std = StdConstraints(approach_waypoints=True)

    def scene_spec(self, rng) -> SceneSpec:
        others = [
            ObjectSpec(str(c), size="small")
            for c in rng.choice(["apple", "mug", "block", "can"], 2, replace=False)
        ]
        objects = base.layout(rng, others, area=((0.45, 0.68), (-0.1, 0.27)))
        return SceneSpec(objects, fixtures=list(self.fixtures), seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        return "open the trash can"

    def success(self, scene) -> bool:
        """open: the lid stands open 45 % of its travel or more."""
        return scene.fixture("trash_can").openness(scene) > OPEN

    def teleop(self, scene, arm):
        if arm.gripper_target > 0.5:
            return self.close_gripper()
        tab = scene.model.geom("trash_can/tab").id
        t = scene.data.geom_xpos[tab]
        tab_bottom = t[2] - np.abs(scene.data.geom_xmat[tab].reshape(3, 3)[2]) @ scene.model.geom_size[tab]
        turn = self.orient(arm, arm.mount_pose()[1] @ SIDE_ROT)
        if turn is not None:
            return turn
        tcp = arm.ee_pose()[0]
        under = (t[0] - 0.022 < tcp[0] < t[0] + 0.002) and abs(
            tcp[1] - t[1]
        ) < 0.02  # fingertips under the tab
        if under and tcp[2] < tab_bottom:
            return self.say("z", 0.1)  # lift the lid by its tab
        goal = np.array([t[0] - 0.012, t[1], tab_bottom - PAD_HALF - 0.006])
        below = abs(tcp[1] - goal[1]) < base.LEVEL_TOL and goal[2] - 0.03 < tcp[2] < goal[2] + base.POS_TOL
        if below and tcp[0] < goal[0] + base.POS_TOL:  # in front of and just below the tab: go in
            return self.step_toward("x", goal[0] - tcp[0]) or self.say("z", 0.05)
        tips_clear = tcp[0] + 0.015 < t[0] - 0.015  # the fingertips are in front of the tab's edge
        if abs(tcp[1] - goal[1]) < base.LEVEL_TOL and tips_clear and goal[2] < tcp[2] < goal[2] + 0.1:
            return self.step_toward("z", goal[2] - tcp[2])  # the tab slipped off: drop below it again
        return self.move_to(arm, goal - [APPROACH, 0.0, 0.0]) or self.say("x", -0.01)
