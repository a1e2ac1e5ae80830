"""GST's plain roles on a toy visual dialog whose answers are written in the image regions."""

import numpy as np
import pytest
from toy_dialogs import toy_world

from ela.models.text import WordTokenizer
from ela.workers.gst.roles import (
    DialogLearner,
    DialogTrainConfig,
    PerplexityFilter,
    Questioner,
    Teacher,
    VisDialEvaluator,
    generate_dialogs,
    merge_units,
)

COLORS = ["red", "green", "blue", "yellow", "white", "black"]
N_OPTIONS = 100  # answer options per round, as in VisDial


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("gst")
    regions, dialogs = toy_world(48, seed=0, colors=COLORS, n_options=N_OPTIONS)
    texts = [d["caption"] for d in dialogs] + [t for d in dialogs for r in d["rounds"] for t in r["options"]]
    texts += [r["question"] for d in dialogs for r in d["rounds"]]
    tok = WordTokenizer.build(texts)
    cfg = DialogTrainConfig(
        d_model=48, n_heads=2, enc_layers=1, dec_layers=1, epochs=40, batch_size=32, lr=3e-3
    )
    learner = DialogLearner(cfg, tok)
    teacher = learner.train("teacher", dialogs, regions, str(out / "teacher.pt"))
    questioner = learner.train("questioner", dialogs, regions, str(out / "questioner.pt"))
    return out, tok, regions, dialogs, teacher, questioner


def test_learner_lowers_the_loss_and_writes_a_checkpoint(trained):
    out, _, _, _, teacher, questioner = trained
    assert teacher["loss"] < 0.3 * teacher["first_loss"]
    assert questioner["loss"] < 0.3 * questioner["first_loss"]
    assert (out / "teacher.pt").exists() and (out / "questioner.pt").exists()
    history = teacher["history"]  # one mean loss per epoch, for the driver's train/loss curve
    assert [row["epoch"] for row in history] == list(range(1, 41))
    assert history[-1]["loss"] < 0.3 * history[0]["loss"] and history[0]["loss"] <= teacher["first_loss"]


def test_evaluator_ranks_the_true_option_first_on_held_out_images(trained):
    out, _, _, _, _, _ = trained
    regions, dialogs = toy_world(6, seed=99, colors=COLORS, n_options=N_OPTIONS)
    relevance = {d["image_id"]: {"round_id": 1, "relevance": [float(o == d["rounds"][0]["answer"])
                                                              for o in d["rounds"][0]["options"]]}
                 for d in dialogs}  # fmt: skip
    metrics = VisDialEvaluator(str(out / "teacher.pt")).evaluate(dialogs, regions, relevance)
    assert metrics["r@1"] > 0.8 and metrics["mean"] < 2.0
    assert metrics["ndcg"] > 0.8


def test_evaluator_returns_per_round_units_keyed_by_image_and_round(trained):
    out, _, _, _, _, _ = trained
    regions, dialogs = toy_world(6, seed=99, colors=COLORS, n_options=N_OPTIONS)
    every = {d["image_id"]: [{"round_id": t + 1, "relevance": [float(o == r["answer"]) for o in r["options"]]}
                             for t, r in enumerate(d["rounds"])] for d in dialogs}  # fmt: skip
    evaluator = VisDialEvaluator(str(out / "teacher.pt"))
    metrics = evaluator.evaluate(dialogs, regions, every)
    units = metrics["units"]
    keys = list(zip(units["image_id"], units["round"], strict=True))
    assert keys == [(d["image_id"], t) for d in dialogs for t in (1, 2, 3)]  # rounds 1-based
    assert np.mean([1 / r for r in units["rank"]]) == pytest.approx(metrics["mrr"])
    assert np.mean([r <= 1 for r in units["rank"]]) == pytest.approx(metrics["r@1"])
    assert np.mean(units["ndcg"]) == pytest.approx(metrics["ndcg"])
    # VisDial's one annotated round per dialog: NDCG on those rounds only, the same values there
    second = {i: rounds[1] for i, rounds in every.items()}
    one = evaluator.evaluate(dialogs, regions, second)["units"]
    assert [v is not None for v in one["ndcg"]] == [t == 2 for _, t in keys]
    assert [v for v in one["ndcg"] if v is not None] == pytest.approx(units["ndcg"][1::3])
    # the same rounds in another dialog order: the same value on each (image_id, round)
    shuffled = evaluator.evaluate(dialogs[::-1], regions, every)["units"]
    by_key = dict(
        zip(zip(shuffled["image_id"], shuffled["round"], strict=True), shuffled["rank"], strict=True)
    )
    assert [by_key[k] for k in keys] == units["rank"]
    # scored in two parts (the job spreads a split over its actors), merged: the same metrics
    merged = merge_units([evaluator.evaluate(dialogs[i::2], regions, every)["units"] for i in (0, 1)])
    assert {k: v for k, v in merged.items() if k != "units"} == pytest.approx(
        {k: v for k, v in metrics.items() if k != "units"}
    )


def test_generated_dialogs_carry_perplexity_and_the_filter_keeps_confident_answers(trained):
    out, _, regions, _, _, _ = trained
    images = [{"image_id": i, "caption": "a table with things"} for i in range(4)]
    q, t = Questioner(str(out / "questioner.pt")), Teacher(str(out / "teacher.pt"))
    silver = generate_dialogs(q, t, images, regions, rounds=3, seed=1)
    assert [len(d["rounds"]) for d in silver] == [3] * 4
    again = generate_dialogs(q, t, images, regions, rounds=3, seed=1)
    assert silver == again  # the same seed gives the same silver data
    for d in silver:
        for r in d["rounds"]:
            assert r["ppl"] >= 1.0
    correct = sum(r["answer"].startswith("it is") for d in silver for r in d["rounds"])
    assert correct >= 6  # the teacher answers in the gold style
    flt = PerplexityFilter(tau=3.0)
    kept = flt.apply(silver)
    assert flt.stats["total"] == 12
    assert all(r["kept"] == (r["ppl"] < 3.0) for d in kept for r in d["rounds"])
    off = PerplexityFilter(enabled=False)
    off.apply(silver)
    assert off.stats["kept_fraction"] == 1.0


def test_student_trains_on_gold_plus_filtered_silver_with_mcr(trained, tmp_path):
    _, tok, regions, dialogs, _, _ = trained
    silver = [{**d, "silver": True, "rounds": [{**r, "kept": i % 2 == 0} for i, r in enumerate(d["rounds"])]}
              for d in dialogs[:8]]  # fmt: skip
    cfg = DialogTrainConfig(d_model=32, n_heads=2, enc_layers=1, dec_layers=1, epochs=1, batch_size=32)
    metrics = DialogLearner(cfg, tok).train(
        "student", dialogs[:8], regions, str(tmp_path / "s.pt"), silver=silver
    )
    # 8 gold dialogs x 3 rounds, plus the kept silver rounds (2 of 3 per dialog)
    assert metrics["examples"] == 24 + 16
