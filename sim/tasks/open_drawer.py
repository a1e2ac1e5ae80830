"""Open the drawer (Sec. 5.4.2, 3, the cabinet): point the gripper forward with the fingers opening up
and down, grasp the handle and pull it towards the robot."""

from __future__ import annotations

from ela.sim.cliprt.std import StdConstraints
from ela.sim.tasks import base
from ela.sim.world.arm import HOME_ROT, rpy_delta_matrix
from ela.sim.world.scene import ObjectSpec, SceneSpec

# "tilt arm up 90 degrees" then "roll arm 90 degrees clockwise": pointing forward, fingers vertical
HANDLE_ROT = rpy_delta_matrix(90.0, 0.0, 0.0) @ rpy_delta_matrix(0.0, -90.0, 0.0) @ HOME_ROT
APPROACH = 0.08  # m, the grasp starts this far in front (-x) of the handle
OPEN = 0.6  # openness (of 15 cm travel) that counts as open


class OpenDrawer(base.Task):
    name = "open_drawer"
    family = "novel"
    max_steps = 30
    fixtures = ("drawer",)
    # the handle is entered straight from in front (a descent above it lands on the cabinet), and the
    # held pull follows the slide
    std = StdConstraints(approach_waypoints=True, hold_replays=True)

    def scene_spec(self, rng) -> SceneSpec:
        others = [
            ObjectSpec(str(c), size="small")
            for c in rng.choice(["apple", "mug", "block", "can"], 2, replace=False)
        ]
        objects = base.layout(rng, others, area=((0.36, 0.60), (-0.05, 0.27)))
        return SceneSpec(objects, fixtures=list(self.fixtures), seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        return "open the drawer"

    def success(self, scene) -> bool:
        """open: the drawer is pulled out 60 % of its travel or more."""
        return scene.fixture("drawer").openness(scene) > OPEN

    def teleop(self, scene, arm):
        handle_geom = scene.model.geom("drawer/handle").id
        h = scene.data.geom_xpos[handle_geom]
        tcp = arm.ee_pose()[0]
        if base.contacts(scene, base.pad_ids(scene, arm), [handle_geom]) and arm.gripper_target < 0.5:
            return self.say("x", -0.05)  # pull
        if arm.gripper_target < 0.5:
            return self.open_gripper()
        turn = self.orient(arm, arm.mount_pose()[1] @ HANDLE_ROT)
        if turn is not None:
            return turn
        level = abs(tcp[1] - h[1]) < base.LEVEL_TOL and abs(tcp[2] - h[2]) < base.LEVEL_TOL
        if not (level and tcp[0] < h[0] + base.POS_TOL):
            return self.move_to(arm, (h[0] - APPROACH, h[1], h[2]), safe_z=0.2)
        return self.step_toward("x", h[0] - 0.004 - tcp[0]) or self.close_gripper()
