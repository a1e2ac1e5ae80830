"""Pour (Sec. 5.4.2, 1): carry the cup over the bowl and roll the arm until the cup is upturned above
it. Success is read from the pose: the held cup's mouth points down over the bowl."""

from __future__ import annotations

from ela.sim.tasks import base
from ela.sim.world.scene import ObjectSpec, SceneSpec

POUR_ROLL = 135.0  # deg of clockwise roll that empties the cup
CLEAR = 0.06  # m, the cup's lowest point stays this far above the bowl's rim


class PourIntoBowl(base.Task):
    name = "pour_into_bowl"
    family = "novel"
    max_steps = 40

    def scene_spec(self, rng) -> SceneSpec:
        cup = ObjectSpec("cup", size=str(rng.choice(["small", "medium"])))
        bowl = ObjectSpec("bowl", color=str(rng.choice(["silver", "white", "blue", "red"])), size="medium")
        other = ObjectSpec(str(rng.choice(["apple", "sponge", "block"])), size="small")
        objects = base.layout(rng, [cup, bowl, other], gap=0.06)
        return SceneSpec(objects, seed=int(rng.integers(1 << 31)))

    def instruction(self, graph: dict) -> str:
        n = base.names(graph)
        return f"pour the {n[0]} into the {n[1]}"

    def over_bowl(self, scene) -> bool:
        radius = abs(base.object_extents(scene, 1)[1][0])
        d = base.horizontal_distance(base.object_centre(scene, 0), base.object_centre(scene, 1))
        return d < radius * 0.7 and base.object_bottom(scene, 0) > base.object_top(scene, 1)

    def success(self, scene) -> bool:
        """poured: the held cup is tilted past 110 deg, right above the bowl."""
        return base.held(scene, 0) and base.object_up(scene, 0)[2] < -0.35 and self.over_bowl(scene)

    def teleop(self, scene, arm):
        if not base.holding(scene, arm, 0):
            lift = base.object_top(scene, 1) + 0.16
            return self.pick(scene, arm, 0, lift_z=lift) or self.say("z", 0.01)
        tcp, cup, bowl = arm.ee_pose()[0], base.object_centre(scene, 0), base.object_centre(scene, 1)
        xy = bowl[:2] + (tcp[:2] - cup[:2])
        clear = base.object_top(scene, 1) + CLEAR + 0.04
        target = (xy[0], xy[1], tcp[2] - base.object_bottom(scene, 0) + clear)
        return (
            self.move_to(arm, target, safe_z=target[2])
            or self.rotate_to(arm, "roll", POUR_ROLL)
            or self.say("roll", 5.0)
        )
