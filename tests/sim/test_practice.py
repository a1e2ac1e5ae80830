"""Practice dialogs (sim/prograsp/practice.py) on real IM-Dial-sim scene graphs: T rounds whatever the
answers, region labels that keep the target and only rule out what an answer rules out, asks about
distractors and vague questions that the user asks back on, and colour or position descriptions."""

from __future__ import annotations

import random

import pytest

from ela.platform.imdial import read_split
from ela.sim.prograsp.imdial_sim import generate_imdial_sim, read_scenes
from ela.sim.prograsp.practice import PracticeConfig, practice_dialog, practice_records
from ela.sim.prograsp.sim_user import SimUser, answer_kind, describe, parse_mention


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> list[tuple]:
    """(record, scene metadata) of a graphs-only train split."""
    path = generate_imdial_sim(tmp_path_factory.mktemp("practice"), {"train": 12}, seed=5,
                               render_images=False)["train"]  # fmt: skip
    metas = read_scenes(path)
    return [(r, metas[r.id]) for r in read_split(path)[1]]


def test_practice_dialogs_run_T_rounds_with_labels_the_answers_allow(scenes) -> None:
    kinds = []
    for record, meta in scenes:
        graph, cands = meta["graph"], meta["candidate_ids"]
        box = {o["id"]: tuple(o["box"]) for o in graph["objects"] if o["box"]}
        for k, target in enumerate(cands):
            rng = random.Random(f"{record.id}:{k}")
            rounds, labels, asked = practice_dialog(graph, cands, target, rng, cfg=PracticeConfig())
            assert len(rounds) == len(asked) == 3 and len(labels) == 4  # no early stop
            assert labels[0] == [box[i] for i in cands]
            for n, (qa, ids) in enumerate(zip(rounds, asked, strict=True)):
                kind = answer_kind(qa.answer)
                kinds.append(kind)
                assert box[target] in labels[n + 1] and set(labels[n + 1]) <= set(labels[n])
                assert qa.region == box[ids]
                if kind == "which":  # asking back rules nothing out
                    assert labels[n + 1] == labels[n]
                # the answer is the one the user who wants the target gives
                truth = SimUser(target, graph, 0).is_about_target(qa.question)
                assert kind == {True: "yes", False: "no", None: "which"}[truth]
    share = {k: kinds.count(k) / len(kinds) for k in ("yes", "no", "which")}
    assert share["which"] > 0.05 and share["yes"] > 0.1 and share["no"] > 0.2, share  # like the evaluation's


def test_distractors_and_vague_questions_come_with_their_chances(scenes) -> None:
    record, meta = scenes[0]
    graph, cands = meta["graph"], meta["candidate_ids"]
    others = {o["id"] for o in graph["objects"] if o["box"]} - set(cands)
    never = PracticeConfig(distractor=0.0, vague=0.0)
    always = PracticeConfig(distractor=1.0, vague=1.0)
    asked_never = [
        i for s in range(20) for i in practice_dialog(graph, cands, cands[0], random.Random(s), cfg=never)[2]
    ]
    asked_always = [
        i for s in range(20) for i in practice_dialog(graph, cands, cands[0], random.Random(s), cfg=always)[2]
    ]
    assert set(asked_never) <= set(cands) and set(asked_always) & others
    by_id = {o["id"]: o for o in graph["objects"]}
    present = {o["category"] for o in graph["objects"]}
    named = []
    for s in range(10):  # a vague question names its object by the bare noun, or a category not there
        rounds, _, asked = practice_dialog(graph, cands, cands[0], random.Random(s), cfg=always)
        for qa, obj in zip(rounds, asked, strict=True):
            mention = parse_mention(qa.question)
            assert not mention.colors and not mention.position and len(mention.categories) == 1
            assert mention.categories[0] == by_id[obj]["category"] or mention.categories[0] not in present
            named.append(mention.categories[0] in present)
    assert 0 < sum(named) < len(named)


def test_practice_records_share_the_scene_and_draw_targets_from_the_candidates(scenes) -> None:
    record, meta = scenes[1]
    out = practice_records(record, meta, PracticeConfig(dialogs=5), seed=2)
    assert len(out) == 5 and {r.id for r in out} == {record.id} and {r.image for r in out} == {record.image}
    assert all(r.target in record.candidates and len(r.rounds) == 3 for r in out)
    assert out == practice_records(record, meta, PracticeConfig(dialogs=5), seed=2)  # seeded
    assert practice_records(record, meta, PracticeConfig(dialogs=0)) == []


def test_perceivable_descriptions_say_a_colour_or_a_position_where_one_picks_the_object_out(scenes) -> None:
    found = 0
    for _, meta in scenes:
        graph = meta["graph"]
        for obj in graph["objects"]:
            plain = {describe(obj, graph, random.Random(s)) for s in range(30)}
            seen = {describe(obj, graph, random.Random(s), perceivable=1.0) for s in range(30)}
            said = [d for d in plain if d and (parse_mention(d).colors or parse_mention(d).position)]
            if said:  # some description by colour or position picks it out: only those are chosen
                found += 1
                for d in seen:
                    m = parse_mention(d)
                    assert (m.colors or m.position) and m.landmark is None, d
    assert found > 10


def test_vague_questions_name_only_the_vocabulary_they_are_given(scenes) -> None:
    from ela.sim.prograsp.intentions import load_intentions

    table = load_intentions()
    seen = table.seen_categories()
    named = set()
    for record, meta in scenes:
        for s in range(10):
            rng = random.Random(f"{record.id}:{s}")
            cands = meta["candidate_ids"]
            rounds, _, _ = practice_dialog(meta["graph"], cands, cands[0], rng, cfg=PracticeConfig(vague=1.0),
                                           vocabulary=seen)  # fmt: skip
            named |= {c for qa in rounds for c in parse_mention(qa.question).categories}
    assert named and named <= set(seen) and not named & table.held_out  # test-unseen's nouns stay out
