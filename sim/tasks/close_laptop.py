"""Close the laptop (Sec. 5.4.2, 6): press the half-open lid down from above with the closed gripper."""

from __future__ import annotations

from ela.sim.cliprt.std import StdConstraints
from ela.sim.tasks import base
from ela.sim.world.scene import ObjectSpec, SceneSpec

START_OPENNESS = (0.25, 0.45)  # fraction of the hinge's travel (110 deg) the lid starts at
PRESS_BACK = 0.115  # m, the press point lies this far in front of the hinge
TRAVEL_Z = 0.21  # m, TCP height for travelling to the press point (above the lid, within reach)
CLOSED = 0.08  # openness below which the laptop counts as closed


class CloseLaptop(base.Task):
    name = "close_laptop"
    family = "novel"
    max_steps = 30
    fixtures = ("laptop",)
    # down to TRAVEL_Z first (the press point is out of reach higher up), then across, then straight down
    std = StdConstraints(approach_waypoints=True, departure_waypoints=True)

    def __init__(self) -> None:
        super().__init__()
        self.start_openness = 0.4  # drawn by scene_spec for the episode

    def scene_spec(self, rng) -> SceneSpec:
        self.start_openness = float(rng.uniform(*START_OPENNESS))
        others = [
            ObjectSpec(str(c), size="small")
            for c in rng.choice(["apple", "mug", "block", "book"], 2, replace=False)
        ]
        objects = base.layout(rng, others, area=((0.36, 0.62), (-0.27, 0.05)))
        return SceneSpec(objects, fixtures=list(self.fixtures), seed=int(rng.integers(1 << 31)))

    def setup(self, scene, arm) -> None:
        arm.home()
        scene.fixture("laptop").set_openness(scene, self.start_openness)

    def instruction(self, graph: dict) -> str:
        return "close the laptop"

    def success(self, scene) -> bool:
        """closed: the lid's hinge is within 8 % of its travel from shut."""
        return scene.fixture("laptop").openness(scene) < CLOSED

    def teleop(self, scene, arm):
        if arm.gripper_target > 0.5:
            return self.close_gripper()
        lid = scene.model.body("laptop/lid").id
        hinge = scene.data.xpos[lid]  # the lid body's origin is on the hinge axis
        target = (hinge[0] - PRESS_BACK, hinge[1], hinge[2] + 0.02)
        tcp = arm.ee_pose()[0]
        if base.horizontal_distance(tcp, target) > 0.015 and abs(tcp[2] - TRAVEL_Z) > base.POS_TOL:
            return self.step_toward("z", TRAVEL_Z - tcp[2])
        return self.move_to(arm, target) or self.say("z", -0.01)
