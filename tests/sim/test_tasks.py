"""Every registered task: seeded scenes, instructions with names, and a scripted teleoperator that
succeeds in at least 18 of 20 seeds (physics only, no rendering)."""

import numpy as np
import pytest

from ela.sim.tasks import TASKS, make_task
from ela.sim.tasks.episode import build_task_scene, names_graph, run_teleop

SEEDS = range(20)
COMMON = {"point_to", "pick_up", "push_to", "place_on", "move_onto", "knock_over", "slide_to", "flip"}
NOVEL = {"open_drawer", "close_laptop", "open_trash_can", "stamp_next_to", "hide_under_cup", "pour_into_bowl"}


def test_registry_has_the_papers_sets():
    assert set(TASKS) >= COMMON | NOVEL
    assert {n for n, t in TASKS.items() if t.family == "novel"} >= NOVEL
    with pytest.raises(KeyError, match="known tasks: .*pick_up"):
        make_task("pick_upp")


@pytest.mark.parametrize("name", sorted(TASKS))
def test_scene_is_seeded_and_instruction_names_objects(name):
    task = make_task(name)
    a = task.scene_spec(np.random.default_rng(7))
    b = task.scene_spec(np.random.default_rng(7))
    c = task.scene_spec(np.random.default_rng(8))
    assert a == b and a != c
    scene, arm = build_task_scene(task, 7)
    text = task.instruction(names_graph(scene))
    graph_names = [o.name for o in scene.objects]
    assert text and (any(n in text for n in graph_names) or task.fixtures)
    assert not task.success(scene), "a task must not start solved"
    scene.close()


@pytest.mark.parametrize("name", sorted(TASKS))
def test_scripted_teleoperator_succeeds(name):
    task = make_task(name)
    episodes = [run_teleop(task, seed) for seed in SEEDS]
    wins = sum(ep.success for ep in episodes)
    failed = [ep.seed for ep in episodes if not ep.success]
    assert wins >= 18, f"{name}: {wins}/20 succeeded; failed seeds {failed}"
    for ep in episodes:
        assert all(0 <= i < 50 for i in ep.supervisions) and ep.steps <= task.max_steps
    # coarse steps first, then fine ones: along one axis and direction, the steps do not grow
    pairs = shrinking = 0
    for ep in episodes:
        acts = [task.vocab[i] for i in ep.supervisions]
        for a, b in zip(acts, acts[1:], strict=False):
            if not a.is_gripper and a.axis == b.axis and a.amount * b.amount > 0:
                pairs += 1
                shrinking += abs(b.amount) <= abs(a.amount)
    assert pairs == 0 or shrinking / pairs >= 0.9, f"{name}: only {shrinking}/{pairs} same-axis steps shrink"
