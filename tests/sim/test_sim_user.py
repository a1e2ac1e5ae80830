"""The simulated user and questioner on real MuJoCo scene graphs: truthful answers to free-form
questions about categories, colours, sizes and positions, "which one?" when it cannot tell."""

from __future__ import annotations

import random

import pytest

from ela.sim.prograsp.sim_user import (
    POSITION_PHRASES,
    SimQuestioner,
    SimUser,
    answer_kind,
    describe,
    label,
    parse_mention,
    resolve,
)
from ela.sim.world.scene import ObjectSpec, SceneSpec, build_scene, random_scene_spec


def _graph(spec: SceneSpec) -> dict:
    scene = build_scene(spec, with_arm=False, image_size=96)
    try:
        return scene.graph()
    finally:
        scene.close()


@pytest.fixture(scope="module")
def cans_graph() -> dict:
    """Two cans (red, blue) far apart, a bottle, a green cup, an apple and a book."""
    objects = [
        ObjectSpec("can", "red", "medium", (0.50, 0.20), 0.0),
        ObjectSpec("can", "blue", "medium", (0.50, -0.20), 0.0),
        ObjectSpec("bottle", "green", "medium", (0.62, 0.0), 0.0),
        ObjectSpec("cup", "yellow", "small", (0.40, 0.02), 0.0),
        ObjectSpec("apple", "red", "small", (0.66, 0.20), 0.0),
        ObjectSpec("book", "white", "medium", (0.64, -0.18), 30.0),
    ]
    return _graph(SceneSpec(objects=objects, seed=7))


@pytest.fixture(scope="module")
def random_graphs() -> list[dict]:
    return [_graph(random_scene_spec(seed, n_objects=(4, 7))) for seed in range(6)]


def _ids(graph: dict, text: str) -> list[int]:
    return [o["id"] for o in resolve(parse_mention(text), graph)]


def test_parse_reads_categories_colours_positions_and_the_verb_can():
    m = parse_mention("Can I get you the red can on the left?")
    assert m.categories == ("can",) and m.colors == ("red",) and m.position == "left"
    assert parse_mention("Do you want the orange?").categories == ("orange",)
    m = parse_mention("How about the orange one?")
    assert m.categories == () and m.colors == ("orange",)
    assert parse_mention("the orange toy car in the middle").categories == ("toy_car",)
    assert parse_mention("Do you need the pencils?").categories == ("pencil",)
    assert parse_mention("Shall I bring you the tissue box?").categories == ("tissue_box",)
    assert parse_mention("Do you want the big grey mouse?").size == "large"
    assert parse_mention("Can you help?").empty


def test_hand_written_questions_get_truthful_answers(cans_graph):
    red_can, blue_can, bottle = 0, 1, 2
    user = SimUser(red_can, cans_graph, random.Random(0))
    assert user.is_about_target("Do you want the red can?") is True
    assert user.is_about_target("Would you like the blue can?") is False
    assert user.is_about_target("Can I get you the bottle?") is False  # "Can" is the verb here
    assert user.is_about_target("Do you want the can?") is None  # two cans: which one?
    assert user.is_about_target("Is it the red one?") is None  # the red can or the red apple
    assert user.is_about_target("Do you want the pizza?") is None  # nothing in the scene
    assert user.is_about_target("Do you want the cup or the bottle?") is False  # neither is the target
    assert answer_kind(user.answer("Do you want the red can?")) == "yes"
    assert answer_kind(user.answer("Do you want the can?")) == "which"
    assert answer_kind(user.answer("Should I get the bottle?")) == "no"
    other = SimUser(bottle, cans_graph, random.Random(0))
    assert other.is_about_target("Do you want the cup or the bottle?") is None
    assert other.is_about_target("How about the green one?") is True
    # the position word picks the can that the scene graph puts left of the other one
    rels = {(r["subject"], r["relation"], r["object"]) for r in cans_graph["relations"]}
    left = red_can if (red_can, "left of", blue_can) in rels else blue_can
    assert (left, "left of", red_can + blue_can - left) in rels
    assert _ids(cans_graph, "How about the can on the left?") == [left]
    assert _ids(cans_graph, "the can on the right") == [red_can + blue_can - left]
    assert SimUser(left, cans_graph, 1).is_about_target("How about the can on the left?") is True


def test_landmarks_narrow_the_reference(cans_graph):
    """ "next to", "left of", "in front of", ... a uniquely named landmark pick one of several cans."""
    red_can, blue_can, bottle = 0, 1, 2
    assert parse_mention("Can I get you the can next to the apple?").landmark.categories == ("apple",)
    assert _ids(cans_graph, "Can I get you the can next to the apple?") == [red_can]  # 16 cm vs 43 cm
    assert _ids(cans_graph, "the can beside the book") == [blue_can]
    assert len(_ids(cans_graph, "the can next to the bottle")) == 2  # both 23 cm away: ambiguous
    rels = {(r["subject"], r["relation"], r["object"]) for r in cans_graph["relations"]}
    for relation in ("left of", "right of", "in front of", "behind"):
        expected = [c for c in (red_can, blue_can) if (c, relation, bottle) in rels]
        got = _ids(cans_graph, f"Do you want the can {relation} the bottle?")
        assert got == (expected if expected else [red_can, blue_can]), relation
    user = SimUser(red_can, cans_graph, 0)
    assert user.is_about_target("How about the can next to the apple?") is True
    assert user.is_about_target("How about the can beside the book?") is False
    assert user.is_about_target("the can next to the pizza") is None  # no landmark: two cans


def test_no_answers_that_name_the_target_name_it_uniquely(cans_graph):
    user = SimUser(1, cans_graph, random.Random(3))
    hints = 0
    for _ in range(60):
        reply = user.reply("Do you want the red can?")
        assert reply.about_target is False and answer_kind(reply.text) == "no"
        if reply.names_target:
            hints += 1
            assert _ids(cans_graph, reply.text) == [1], reply.text
    assert 10 < hints < 50  # hint_prob 0.5: some answers name the blue can, some only say no


def _assert_fits(graph: dict, obj: dict, question: str) -> None:
    """Independent check that ``obj`` fits every attribute ``question`` names."""
    m = parse_mention(question)
    assert not m.categories or obj["category"] in m.categories, question
    assert not m.colors or obj["color"] in m.colors, question
    assert m.size is None or obj["size"] == m.size, question


def _random_question(graph: dict, rng: random.Random) -> str:
    """A question built from random attributes, some of the scene, some not."""
    obj = rng.choice(graph["objects"])
    parts = []
    if rng.random() < 0.5:
        parts.append(rng.choice([obj["color"], "purple", "silver"]))
    if rng.random() < 0.2:
        parts.append(obj["size"])
    parts.append(label(rng.choice([obj["category"], "banana", "kettle"])) if rng.random() < 0.8 else "one")
    if rng.random() < 0.4:
        parts.append(rng.choice(list(POSITION_PHRASES.values())))
    elif rng.random() < 0.4:
        relation = rng.choice(["next to", "left of", "behind", "in front of", "on"])
        parts.append(f"{relation} the {label(rng.choice(graph['objects'])['category'])}")
    return rng.choice(["Do you want the {}?", "How about the {}?", "Is it the {}?"]).format(" ".join(parts))


def test_truthful_over_many_generated_questions(random_graphs):
    """Yes exactly when the question is about the target, no when it is about something else, and
    "which one?" when the user cannot tell, over questioner and random questions on six scenes."""
    rng = random.Random(11)
    counts = {"yes": 0, "no": 0, "which": 0}
    for graph in random_graphs:
        for target in graph["objects"]:
            user = SimUser(target, graph, random.Random(rng.random()))
            questioner = SimQuestioner(graph, random.Random(rng.random()), verb="play with")
            for _ in range(12):
                question, asked = questioner.ask([o["id"] for o in graph["objects"]])
                about = user.is_about_target(question)
                if describe(graph["objects"][asked], graph, random.Random(0)) is not None:
                    assert about is (asked == target["id"]), question
                kind = answer_kind(user.answer(question))
                assert kind == {True: "yes", False: "no", None: "which"}[about], (question, kind)
                counts[kind] += 1
            for _ in range(12):
                question = _random_question(graph, rng)
                about = user.is_about_target(question)
                if about is True:
                    _assert_fits(graph, target, question)
                if about is False:
                    assert target["id"] not in _ids(graph, question)
                kind = answer_kind(user.answer(question))
                assert kind == {True: "yes", False: "no", None: "which"}[about], (question, kind)
                counts[kind] += 1
    assert min(counts.values()) > 20, counts


def test_descriptions_pick_out_their_object(random_graphs, cans_graph):
    rng = random.Random(5)
    described = 0
    for graph in [*random_graphs, cans_graph]:
        for obj in graph["objects"]:
            for _ in range(5):
                desc = describe(obj, graph, rng)
                if desc is not None:
                    described += 1
                    assert _ids(graph, f"the {desc}") == [obj["id"]], desc
                    m = parse_mention(desc)
                    if m.landmark is not None and m.relation != "near":
                        (lm,) = resolve(m.landmark, graph)
                        assert {"subject": obj["id"], "relation": m.relation, "object": lm["id"]} in graph[
                            "relations"
                        ], desc
    assert described > 100


def test_answers_vary_and_repeat_by_seed(cans_graph):
    questions = ["Do you want the red can?", "How about the bottle?", "Is it the can?", "Do you want a lamp?"]
    runs = []
    for _ in range(2):
        user = SimUser(0, cans_graph, random.Random(42))
        runs.append([user.answer(q) for q in questions * 10])
    assert runs[0] == runs[1]
    assert len(set(runs[0])) >= 12
    other = SimUser(0, cans_graph, random.Random(43))
    assert [other.answer(q) for q in questions * 10] != runs[0]


def test_unknown_target_is_an_error(cans_graph):
    with pytest.raises(KeyError, match="target object 99"):
        SimUser(99, cans_graph, 0)
