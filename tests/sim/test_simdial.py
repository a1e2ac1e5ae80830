import random

import pytest

from ela.sim.gst.simdial import (
    Fact,
    SimQuestioner,
    answer_options,
    dense_annotation,
    dense_annotations,
    judge,
    make_dialog,
    phrase,
    plural,
    relevance,
)

CATEGORIES = ["mug", "bowl", "apple", "bottle", "book", "toy_car", "box", "phone"]


def _graph(hidden_mug: bool = False) -> dict:
    objects = [
        {"id": 0, "name": "red mug", "category": "mug", "color": "red", "size": "small",
         "position": [0.5, 0.2, 0.8], "visible": 0.05 if hidden_mug else 0.9},
        {"id": 1, "name": "blue bowl", "category": "bowl", "color": "blue", "size": "large",
         "position": [0.5, -0.1, 0.8], "visible": 1.0},
        {"id": 2, "name": "green apple", "category": "apple", "color": "green", "size": "small",
         "position": [0.6, -0.2, 0.8], "visible": 1.0},
        {"id": 3, "name": "yellow apple", "category": "apple", "color": "yellow", "size": "medium",
         "position": [0.4, 0.0, 0.8], "visible": 1.0},
    ]  # fmt: skip
    relations = [
        {"subject": 0, "relation": "left of", "object": 1},
        {"subject": 1, "relation": "right of", "object": 0},
        {"subject": 1, "relation": "left of", "object": 2},
        {"subject": 2, "relation": "right of", "object": 1},
        {"subject": 0, "relation": "left of", "object": 2},
        {"subject": 2, "relation": "right of", "object": 0},
    ]
    return {"seed": 0, "table": {"color": "white", "texture": "wood"}, "lighting": "dim",
            "objects": objects, "relations": relations}  # fmt: skip


def test_answers_are_true_to_the_scene():
    graph = _graph()
    q = SimQuestioner(graph, CATEGORIES, random.Random(0))
    assert q._q_table()[1] == Fact("table", "white")
    assert q._q_light()[1] == Fact("light", "dim")
    q.focus = graph["objects"][1]
    # the nearest object left of the bowl is the red mug
    assert q._neighbour(graph["objects"][1], "left of") == Fact("object", "red mug")
    assert q._neighbour(graph["objects"][0], "left of") == Fact("object", "nothing")
    counts = [q._q_count() for _ in range(40)]
    assert ("how many apples are there?", Fact("count", "2")) in counts or (
        "how many apples can you see?", Fact("count", "2")) in counts  # fmt: skip
    for question, fact in counts:
        if "objects" in question or "things" in question:
            assert fact == Fact("count", "4")


def test_hidden_objects_are_not_guessed():
    q = SimQuestioner(_graph(hidden_mug=True), CATEGORIES, random.Random(1))
    assert q._color_of(q.objects[0]) == Fact("unknown", "unknown")
    assert "can't" in phrase(Fact("unknown", "unknown"), random.Random(0)) or judge(
        Fact("unknown", "unknown"), phrase(Fact("unknown", "unknown"), random.Random(0))
    )


def test_dialog_has_ten_rounds_with_100_options_and_the_gold_among_them():
    dialog, truths, facts = make_dialog(_graph(), 7, "a white table with a red mug", CATEGORIES, seed=3)
    assert len(dialog.rounds) == 10 and len(truths) == 10
    for rnd, truth, opts in zip(dialog.rounds, truths, facts, strict=True):
        assert len(rnd.options) == 100 and len(set(rnd.options)) == 100
        assert rnd.options[rnd.gt_index] == rnd.answer
        assert opts[rnd.gt_index] == truth
        assert judge(truth, rnd.answer), (rnd.question, rnd.answer)
        # many options are plausible for the question type
        assert sum(f.kind == truth.kind for f in opts) >= 20 or truth.kind in (
            "yesno",
            "unknown",
            "size",
            "light",
        )


def test_same_seed_same_dialog():
    a = make_dialog(_graph(), 1, "c", CATEGORIES, seed=11)[0]
    b = make_dialog(_graph(), 1, "c", CATEGORIES, seed=11)[0]
    c = make_dialog(_graph(), 1, "c", CATEGORIES, seed=12)[0]
    assert a == b and a != c


def test_dense_relevance_scores_equivalent_partial_and_wrong():
    truth = Fact("count", "2")
    assert relevance(truth, Fact("count", "2")) == 1.0
    assert relevance(truth, Fact("count", "3")) == 0.5
    assert relevance(truth, Fact("count", "5")) == 0.0
    assert relevance(Fact("object", "red mug"), Fact("object", "red bowl")) == 0.5
    assert relevance(Fact("yesno", "yes"), Fact("yesno", "no")) == 0.0
    rng = random.Random(0)
    options, gt, facts = answer_options(truth, "two of them", _graph(), CATEGORIES, rng)
    dense = dense_annotation(3, 4, truth, facts)
    assert dense.round_id == 5 and dense.relevance[gt] == 1.0
    # every other phrasing of "2" is equivalent: relevance 1 too
    for text, value in zip(options, dense.relevance, strict=True):
        if text in ("2", "two", "there are two", "i see 2"):
            assert value == 1.0


def test_every_round_of_a_dialog_gets_dense_relevance():
    dialog, truths, facts = make_dialog(_graph(), 7, "a table", CATEGORIES, seed=3, rounds=10)
    dense = dense_annotations(7, truths, facts)
    assert [a.round_id for a in dense] == list(range(1, 11)) and {a.image_id for a in dense} == {7}
    for rnd, a in zip(dialog.rounds, dense, strict=True):
        assert len(a.relevance) == 100 and a.relevance[rnd.gt_index] == 1.0


@pytest.mark.parametrize(
    ("truth", "answer", "expected"),
    [
        (Fact("yesno", "yes"), "yes, there is", True),
        (Fact("yesno", "yes"), "no it is not", False),
        (Fact("yesno", "no"), "i don't think so", True),
        (Fact("count", "2"), "two of them", True),
        (Fact("count", "2"), "there are three", False),
        (Fact("color", "red"), "it's red", True),
        (Fact("color", "red"), "blue", False),
        (Fact("object", "red mug"), "i see a red mug", True),
        (Fact("object", "nothing"), "a blue bowl", False),
        (Fact("size", "large"), "it's big", True),
    ],
)
def test_judge(truth, answer, expected):
    assert judge(truth, answer) is expected


def test_plural():
    assert [plural(c) for c in ("mug", "box", "toy_car", "dice", "strawberry")] == [
        "mugs", "boxes", "toy cars", "dice", "strawberries"]  # fmt: skip


def test_truth_of_recovers_the_questioners_facts():
    """Every question the simulated questioner asks about uniquely named things is judged to the
    same truth by parsing the question alone (the basis of the automated human evaluation)."""
    from ela.sim.gst.simdial import truth_of

    graph = _graph()
    judged = 0
    for seed in range(40):
        q = SimQuestioner(graph, CATEGORIES, random.Random(seed))
        for _ in range(10):
            q.focus = None  # no pronoun follow-ups: those need the dialog
            question, fact = q.ask()
            parsed = truth_of(question, graph, CATEGORIES)
            if parsed is not None:
                judged += 1
                assert parsed == fact, question
    assert judged > 250
    assert truth_of("what colour is the apple?", graph, CATEGORIES) is None  # two apples: ambiguous
    assert truth_of("tell me a story", graph, CATEGORIES) is None


def test_every_gold_question_has_a_form_and_malformed_ones_have_none():
    from ela.sim.gst.question_forms import question_kind
    from ela.sim.world.objects import CATEGORIES as WORLD

    categories = tuple(sorted(WORLD))
    for seed in range(40):
        dialog, truths, _ = make_dialog(_graph(), seed, "a table", list(categories), seed=seed, rounds=10)
        for r in dialog.rounds:
            assert question_kind(r.question, categories) is not None, r.question
    for q in ("what is to it?", "and its colour it?", "what is to to the right right of the donut?",
              "how many toy are there?", "is the room?", "what is the elephant thing?"):  # fmt: skip
        assert question_kind(q, categories) is None, q
    assert question_kind("How many  mugs are there ?", categories) == "count"
    assert question_kind("is the mug behind the plate?", categories) == "relation"
