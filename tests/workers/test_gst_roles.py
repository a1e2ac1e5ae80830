"""GST's plain roles on a toy visual dialog whose answers are written in the image regions."""

import numpy as np
import pytest
import torch
from toy_dialogs import toy_world

from ela.models.dialog import DialogModel
from ela.models.gst.data import dialog_examples
from ela.models.text import WordTokenizer
from ela.workers.gst.learner import DialogLearner, DialogTrainConfig, heldout_loss, split_holdout
from ela.workers.gst.roles import (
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
        d_model=48, n_heads=2, enc_layers=1, dec_layers=1, epochs=40, batch_size=32, lr=3e-3, holdout=0.0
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
    assert [row["epoch"] for row in history] == list(range(1, teacher["epochs_run"] + 1))
    assert history[-1]["loss"] < 0.3 * history[0]["loss"] and history[0]["loss"] <= teacher["first_loss"]


def test_learner_stops_on_the_held_out_loss_and_keeps_the_best_epoch(tmp_path):
    regions, dialogs = toy_world(48, seed=0, colors=COLORS, n_options=N_OPTIONS)
    tok = WordTokenizer.build([d["caption"] for d in dialogs] + [t for d in dialogs for r in d["rounds"]
                              for t in (r["question"], *r["options"])])  # fmt: skip
    cfg = DialogTrainConfig(d_model=48, n_heads=2, enc_layers=1, dec_layers=1, epochs=40, batch_size=32,
                            lr=3e-3, holdout=0.1, patience=2)  # fmt: skip
    teacher = DialogLearner(cfg, tok).train("teacher", dialogs, regions, str(tmp_path / "t.pt"))
    val = [row["val_loss"] for row in teacher["history"]]
    assert teacher["best_epoch"] == 1 + val.index(min(val)) and teacher["val_loss"] == min(val)
    # it ran until `patience` epochs brought nothing better, or to the last epoch
    assert teacher["epochs_run"] == 40 or teacher["epochs_run"] - teacher["best_epoch"] == cfg.patience
    # the checkpoint holds the best epoch's weights: its held-out loss is that epoch's
    fit, held = split_holdout(dialogs, cfg.holdout, cfg.seed)
    assert (
        len(held) == 5 and len(fit) == 43 and not {d["image_id"] for d in held} & {d["image_id"] for d in fit}
    )
    model, _, _ = DialogModel.from_checkpoint(str(tmp_path / "t.pt"))
    examples = [e for d in held for e in dialog_examples(tok, d, "teacher")]
    assert heldout_loss(model, examples, regions, 32) == pytest.approx(teacher["val_loss"], rel=1e-5)
    assert teacher["heldout_examples"] == len(examples)


@pytest.mark.parametrize("epochs", [1, 2, 3, 10, 20])  # one batch per epoch: schedules of 1 to 20 steps
def test_learner_trains_on_schedules_of_one_to_twenty_steps(tmp_path, epochs):
    # OneCycleLR's 10% warm-up ends on step 0 at 10 steps and divides by zero there; the learner's
    # warm-up is at least two steps and ends before the last (a sweep arm of exactly 10 steps failed so)
    regions, dialogs = toy_world(24, seed=1, colors=COLORS, n_options=N_OPTIONS)
    texts = [t for d in dialogs for r in d["rounds"] for t in (r["question"], *r["options"])]
    tok = WordTokenizer.build(texts + [d["caption"] for d in dialogs])
    cfg = DialogTrainConfig(d_model=16, n_heads=2, enc_layers=1, dec_layers=1, epochs=epochs,
                            batch_size=1000, holdout=0.0)  # fmt: skip
    metrics = DialogLearner(cfg, tok).train("teacher", dialogs, regions, str(tmp_path / "t.pt"))
    assert metrics["epochs_run"] == epochs and np.isfinite(metrics["loss"])


def test_warm_start_begins_where_the_initial_checkpoint_ended(trained, tmp_path):
    out, tok, regions, dialogs, teacher, _ = trained
    cfg = DialogTrainConfig(
        d_model=48, n_heads=2, enc_layers=1, dec_layers=1, epochs=1, batch_size=32, lr=1e-4
    )
    warm = DialogLearner(cfg, tok).train("student", dialogs, regions, str(tmp_path / "s.pt"),
                                         init=str(out / "teacher.pt"))  # fmt: skip
    cold = DialogLearner(cfg, tok).train("student", dialogs, regions, str(tmp_path / "c.pt"))
    assert warm["first_loss"] < 0.3 * cold["first_loss"]
    assert warm["first_loss"] < 2 * teacher["loss"]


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
    # 7 gold dialogs x 3 rounds (one of the 8 is held out), plus the kept silver rounds (2 of 3 per dialog)
    assert metrics["examples"] == 21 + 16 and metrics["heldout_examples"] == 3


def test_questioner_asks_again_what_fails_the_form_test(trained):
    out, _, regions, dialogs, _, _ = trained
    images = [{"image_id": d["image_id"], "caption": d["caption"], "rounds": []} for d in dialogs[:6]]
    trusting = Questioner(str(out / "questioner.pt"), well_formed=lambda q: True, reask=3)
    trusting.ask(images, regions, torch.Generator().manual_seed(0))
    assert trusting.stats == {"asked": 6, "reasked": 0, "malformed": 0}
    never = Questioner(str(out / "questioner.pt"), well_formed=lambda q: False, reask=2)
    never.ask(images, regions, torch.Generator().manual_seed(0))
    assert never.stats == {"asked": 6, "reasked": 12, "malformed": 6}
    # a form the trained questioner never writes is re-asked until its word appears or tries run out
    picky = Questioner(str(out / "questioner.pt"), well_formed=lambda q: "color" in q, reask=5)
    asked = picky.ask(images, regions, torch.Generator().manual_seed(0))
    assert picky.stats["malformed"] == sum("color" not in q for q in asked)
