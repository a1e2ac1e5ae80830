"""Knock over (Sec. 5.4.1, 7): grasp the cup, tilt it on its side and let go so that it falls over."""

from __future__ import annotations

from ela.sim.tasks import base
from ela.sim.world.scene import ObjectSpec, SceneSpec

LIFT_Z = 0.12  # m, TCP height at which the cup is tilted
TILT = -90.0  # deg of pitch before letting go ("tilt arm up": the fingers, open sideways, point forward)


class KnockOver(base.Task):
    name = "knock_over"
    max_steps = 30

    def scene_spec(self, rng) -> SceneSpec:
        cup = ObjectSpec("cup", size=str(rng.choice(["small", "medium"])))
        others = [
            ObjectSpec(str(c), size="small")
            for c in rng.choice(["apple", "block", "sponge", "dice"], 2, replace=False)
        ]
        return SceneSpec(base.layout(rng, [cup, *others], gap=0.06), seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        return f"knock over the {base.names(graph)[0]}"

    def success(self, scene) -> bool:
        """knocked over: the object's axis is tilted more than 60 deg, it lies on the table, let go of."""
        lying = base.object_up(scene, 0)[2] < 0.5 and base.object_bottom(scene, 0) < 0.01
        return lying and not base.held(scene, 0)

    def teleop(self, scene, arm):
        if base.holding(scene, arm, 0):
            if arm.ee_pose()[0][2] < LIFT_Z - base.POS_TOL:
                return self.step_toward("z", LIFT_Z - arm.ee_pose()[0][2])
            return self.rotate_to(arm, "pitch", TILT) or self.open_gripper()
        if arm.gripper_target < 0.5:
            return self.open_gripper()
        if base.object_up(scene, 0)[2] < 0.5:  # already down: step away
            return self.say("z", 0.05)
        return self.pick(scene, arm, 0, lift_z=LIFT_Z) or self.say("z", 0.01)
