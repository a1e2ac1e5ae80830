"""GST's reference baselines: the text-only answer prior and the seeded random ranking, on a toy
visual dialog and on hand-made rounds."""

import numpy as np
import pytest
from toy_dialogs import toy_world

from ela.models.metrics import sparse_metrics
from ela.workers.gst.baselines import AnswerPrior, RandomRanking, words

COLORS = ["red", "green", "blue", "yellow", "white", "black"]


def _dense_every_round(dialogs: list[dict]) -> dict:
    """Relevance 1 for the true answer of every round (the toy has no partial answers)."""
    return {d["image_id"]: [{"round_id": t + 1, "relevance": [float(o == r["answer"]) for o in r["options"]]}
                            for t, r in enumerate(d["rounds"])] for d in dialogs}  # fmt: skip


def _qa(question: str, answer: str) -> dict:
    return {"question": question, "answer": answer}


def test_answer_prior_backs_off_from_the_question_to_its_template():
    colors = [_qa("what color is the mug?", "red")] * 3 + [_qa("what color is the bowl?", "blue")]
    train = [{"rounds": colors}, {"rounds": [_qa("how many mugs are there?", "two")] * 4}]
    prior = AnswerPrior(train)
    # an object never asked about still finds the question's type through "what color is the"
    p = {a: prior.probability("What color is the CUP?", a) for a in ("red", "blue", "two", "seven")}
    assert p["red"] > p["blue"] > p["two"] > p["seven"] > 0
    # the seen question itself: its own answers first
    bowl = "what color is the bowl?"
    assert prior.probability(bowl, "blue") > prior.probability(bowl, "red")
    # normalized over a closed set of answers when the question is unseen: the overall frequencies
    total = sum(prior.probability("why?", a) for a in ("red", "blue", "two")) + prior.probability("why?", "x")
    assert total == pytest.approx(1.0)
    assert words("What's  the COLOUR?") == ("what's", "the", "colour")
    with pytest.raises(ValueError, match="no rounds"):
        AnswerPrior([{"rounds": []}])


def test_answer_prior_ranks_the_answer_types_of_the_question_first_without_the_image():
    _, train = toy_world(40, seed=0, colors=COLORS, n_options=100)
    _, val = toy_world(8, seed=5, colors=COLORS, n_options=100)
    dense = _dense_every_round(val)
    prior = AnswerPrior(train).evaluate(val, dense)
    chance = RandomRanking(seed=0).evaluate(val, dense)
    units = prior["units"]
    n = sum(len(d["rounds"]) for d in val)
    assert len(units["rank"]) == n and all(v is not None for v in units["ndcg"])
    # the six colour answers followed "what color is the ..." in training, the 94 fillers never did
    assert max(units["rank"]) <= len(COLORS) and prior["r@10"] == 1.0
    assert prior["mrr"] > chance["mrr"] + 0.2 and prior["ndcg"] > chance["ndcg"]
    assert units["image_id"] == chance["units"]["image_id"] and units["round"] == chance["units"]["round"]
    assert units["round"][:3] == [1, 2, 3]  # 1-based, like VisDial's round_id


def test_random_ranking_is_seeded_and_at_chance():
    _, val = toy_world(30, seed=3, colors=COLORS, n_options=100)
    scores, gt, where = RandomRanking(seed=1).option_scores(val)
    again, _, _ = RandomRanking(seed=1).option_scores(val)
    other, _, _ = RandomRanking(seed=2).option_scores(val)
    assert scores.shape == (90, 100) and np.array_equal(scores, again) and not np.array_equal(scores, other)
    assert where[:4] == [(0, 0), (0, 1), (0, 2), (1, 0)]
    metrics = RandomRanking(seed=1).evaluate(val)
    assert metrics["mean"] == pytest.approx(50.5, abs=8.0)  # 100 options: chance mean rank 50.5
    assert metrics == {**sparse_metrics(scores, gt), "units": metrics["units"]}
    assert "ndcg" not in metrics and set(metrics["units"]["ndcg"]) == {None}  # no dense annotation given
