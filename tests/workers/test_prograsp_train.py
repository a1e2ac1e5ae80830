"""PROGrasp's features, module training and the evaluator on a tiny IM-Dial-sim with real rendering."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from ela.models.clip.model import ClipConfig, create_clip, encode_images, save_checkpoint
from ela.models.decoding import ngrams
from ela.models.dialog import DialogModel
from ela.models.metrics import iou
from ela.models.prograsp.interpret import AnswerScorer, RoundGrounding
from ela.models.prograsp.modules import GroundingScorer, crop_boxes, pool_patches
from ela.models.text import WordTokenizer
from ela.platform.imdial import read_split
from ela.platform.store import RunStore
from ela.sim.prograsp.imdial_sim import generate_imdial_sim, read_scenes
from ela.sim.prograsp.practice import PracticeConfig
from ela.sim.prograsp.sim_user import SimUser, answer_kind
from ela.workers.prograsp.evaluator import EvalConfig, PrograspEvaluator, PrograspModules, grounding_check
from ela.workers.prograsp.features import (
    ProposalConfig,
    encode_split,
    load_features,
    match_box,
    proposal_features,
)
from ela.workers.prograsp.train import (
    ModuleTrainConfig,
    counterfactual_rounds,
    dialog_examples,
    dialog_texts,
    simulated_questions,
    train_module,
)

TINY = ModuleTrainConfig(vg_epochs=3, dialog_epochs=2, aint_epochs=2, d_model=32, n_heads=2, enc_layers=1,
                         dec_layers=1, practice=PracticeConfig(dialogs=2))  # fmt: skip


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> dict:
    """IM-Dial-sim (train 8, val 3), a random tiny CLIP, both splits' features, the three modules."""
    root = tmp_path_factory.mktemp("prograsp")
    torch.set_num_threads(1)
    paths = generate_imdial_sim(root / "imdial", {"train": 8, "val": 3}, seed=3)
    torch.manual_seed(0)
    model, _, _ = create_clip(ClipConfig())
    clip = str(save_checkpoint(model, ClipConfig(), root / "clip.pt"))
    feats = {s: root / f"{s}.pt" for s in paths}
    stats = {s: encode_split(paths[s], clip, feats[s]) for s in paths}
    ckpts, metrics = {}, {}
    # aint_gen: the paper's answer likelihood; vg: the VG that reads each round, vg_bag: the default
    variants = {
        "aint_gen": replace(TINY, aint_discriminative=False),
        "vg": replace(TINY, vg_rounds=True),
    }
    for module in ("vg", "qgen", "aint", "aint_gen", "vg_bag"):
        ckpts[module] = str(root / f"{module}.pt")
        metrics[module] = train_module(module.split("_")[0], variants.get(module, TINY), str(paths["train"]),
                                       str(feats["train"]), clip, ckpts[module])  # fmt: skip
    return {"root": root, "paths": paths, "clip": clip, "feats": feats, "stats": stats, "ckpts": ckpts,
            "metrics": metrics}  # fmt: skip


def test_features_hold_every_object_box_as_a_proposal(data) -> None:
    _, records = read_split(data["paths"]["val"])
    scenes = read_scenes(data["paths"]["val"])
    feats = load_features(data["feats"]["val"])
    assert data["stats"]["val"]["records"] == 3 and set(feats) == {r.id for r in records}
    for r in records:
        f = feats[r.id]
        n = len([o for o in scenes[r.id]["graph"]["objects"] if o.get("box")])
        assert (
            f["boxes"].shape == (n, 4) and f["crops"].shape == (n, 128) and f["patches"].shape == (n, 16, 128)
        )
        assert f["image"].shape == (128,) and f["geometry"].shape == (n, 8) and f["colour"].shape == (n, 30)
        assert np.allclose(np.linalg.norm(f["crops"].numpy(), axis=1), 1.0, atol=1e-4)  # CLIP global tokens
        # the target and every candidate are proposals (IoU 1 with one of them)
        for box in [r.target, *r.candidates]:
            assert float(iou(f["boxes"][match_box(f, box)].numpy(), np.asarray(box))) == pytest.approx(1.0)
        target_obj = scenes[r.id]["target_id"]
        assert int(f["object_ids"][match_box(f, r.target)]) == target_obj


def test_proposal_features_are_one_forward_pass_over_the_resized_crops() -> None:
    from PIL import Image

    torch.manual_seed(1)
    model, _, _ = create_clip(ClipConfig())
    image = np.random.default_rng(2).integers(0, 256, (128, 128, 3), dtype=np.uint8)
    boxes = [(10.0, 12.0, 60.0, 50.0), (30.0, 40.0, 120.0, 110.0), (0.0, 0.0, 20.0, 24.0)]
    feat = proposal_features(model, image, boxes, ProposalConfig())  # the crops in one forward pass
    crops = np.stack([np.asarray(Image.fromarray(c).resize((128, 128), Image.BILINEAR))
                      for c in crop_boxes(image, boxes, ProposalConfig().crop_margin)])  # fmt: skip
    want = encode_images(model, crops, patches=True)
    assert torch.equal(feat["crops"], torch.from_numpy(want["global"]))
    assert torch.equal(feat["patches"], torch.from_numpy(pool_patches(want["patch"], 4)))
    assert torch.equal(feat["image"], torch.from_numpy(encode_images(model, image[None])["global"][0]))
    assert feat["boxes"].shape == (3, 4) and feat["geometry"].shape == (3, 8)


def test_examples_follow_eqs_4_3_and_4_4(data) -> None:
    _, records = read_split(data["paths"]["train"])
    feats = load_features(data["feats"]["train"])
    tok = WordTokenizer.build(dialog_texts(records))
    n_rounds = sum(len(r.rounds) for r in records)
    qgen = dialog_examples("qgen", records, feats, tok)
    aint = dialog_examples("aint", records, feats, tok)
    assert len(qgen) == len(aint) == n_rounds > 0
    first = next(r for r in records if r.rounds)
    rid, k, context, target, question = next(e for e in qgen if e[0] == first.id)
    assert question is None
    assert k == match_box(feats[rid], first.rounds[0].region)  # Q-gen asks about r_n^q
    assert tok.decode(context) == tok.decode(tok.encode(first.instruction))  # D≤0 = ℓ
    assert tok.decode(target[1:]) == tok.decode(tok.encode(first.rounds[0].question))
    rid, k, context, target, question = next(e for e in aint if e[0] == first.id)
    assert k == match_box(feats[rid], first.target)  # A-int reads the target r*
    assert question == first.rounds[0].question
    assert tok.decode(target[1:]) == tok.decode(tok.encode(first.rounds[0].answer))
    extra = counterfactual_rounds(records, feats, read_scenes(data["paths"]["train"]), seed=0)
    n_other = sum(len(r.rounds) * (len(r.candidates) - 1) for r in records)
    assert len(extra) == n_other > 0
    rid, k, question, answer = extra[0]
    record = next(r for r in records if r.id == rid)
    assert k != match_box(feats[rid], record.target) and question in [q.question for q in record.rounds]
    # a question about the counterfactual target itself is answered yes; one about another object, no
    for rid, k, question, answer in extra:
        record = next(r for r in records if r.id == rid)
        qa = next(q for q in record.rounds if q.question == question)
        if qa.region is not None and match_box(feats[rid], qa.region) == k and answer_kind(answer) != "which":
            assert answer_kind(answer) == "yes"
    assert len(dialog_examples("aint", records, feats, tok, extra)) == n_rounds + n_other


def test_simulated_questions_ask_about_every_proposal_so_its_user_understands(data) -> None:
    _, records = read_split(data["paths"]["train"])
    feats = load_features(data["feats"]["train"])
    scenes = read_scenes(data["paths"]["train"])
    asked = simulated_questions(records, feats, scenes, per_object=2, seed=0)
    assert len(asked) == 2 * sum(feats[r.id]["boxes"].shape[0] for r in records)
    assert asked == simulated_questions(records, feats, scenes, per_object=2, seed=0)  # seeded
    understood = 0
    for rid, k, history, question in asked:
        record = next(r for r in records if r.id == rid)
        assert history == [record.instruction] and question.endswith("?")
        obj = int(feats[rid]["object_ids"][k])
        kind = answer_kind(SimUser(obj, scenes[rid]["graph"], 0).answer(question))
        assert kind in ("yes", "which")  # about r: the user who wants r never says no
        understood += kind == "yes"
    assert understood >= 0.8 * len(asked)  # only objects no description picks out get a bare noun
    tok = WordTokenizer.build(dialog_texts(records) + [q for *_, q in asked])
    qgen = dialog_examples("qgen", records, feats, tok, asked)
    assert len(qgen) == len(asked) + sum(len(r.rounds) for r in records)
    rid, k, context, target, question = qgen[0]
    assert tok.decode(target[1:]) == tok.decode(tok.encode(asked[0][3])) and question is None


def test_trained_checkpoints_rebuild_their_modules(data) -> None:
    epochs_of = {"vg": TINY.vg_epochs, "qgen": TINY.dialog_epochs, "aint": TINY.aint_epochs,
                 "aint_gen": TINY.dialog_epochs, "vg_bag": TINY.vg_epochs}  # fmt: skip
    for module in epochs_of:
        m = data["metrics"][module]
        assert m["examples"] > 0 and np.isfinite(m["final_loss"]) and m["vocab"] > 6
        epochs = epochs_of[module]  # one mean loss per epoch
        assert [row["epoch"] for row in m["history"]] == list(range(1, epochs + 1))
        assert all(np.isfinite(row["loss"]) for row in m["history"])
    vg, tok, _ = GroundingScorer.from_checkpoint(data["ckpts"]["vg_bag"])
    assert vg.cfg.feature_dim == 128 and len(tok) == data["metrics"]["vg_bag"]["vocab"]
    assert vg.cfg.utterance_match  # VG reads each utterance's CLIP match to the proposals
    vg, tok, ckpt = RoundGrounding.from_checkpoint(data["ckpts"]["vg"])
    assert vg.cfg.feature_dim == 128 and ckpt["role"] == "vg" and ckpt["objective"] == "rounds"
    assert data["metrics"]["vg"]["heldout_examples"] > 0 and 0 <= data["metrics"]["vg"]["heldout_acc"] <= 1
    qgen, _, ckpt = DialogModel.from_checkpoint(data["ckpts"]["qgen"])
    assert ckpt["role"] == "qgen" and qgen.cfg.region_dim == 128 and not ckpt["match"]
    _, _, ckpt = DialogModel.from_checkpoint(data["ckpts"]["aint_gen"])
    assert ckpt["role"] == "aint" and ckpt["match"]  # A-int reads the question-to-proposal match token
    _, _, ckpt = AnswerScorer.from_checkpoint(data["ckpts"]["aint"])
    assert ckpt["role"] == "aint" and ckpt["objective"] == "discriminative"
    m = data["metrics"]["aint"]  # held-out scenes choose the epoch; accuracy and chance are reported
    assert m["heldout_examples"] > 0 and 0 <= m["heldout_acc"] <= 1 and 0 < m["heldout_chance"] < 1
    assert 1 <= m["best_epoch"] <= TINY.aint_epochs and all("val_loss" in row for row in m["history"])
    assert data["metrics"]["qgen"]["examples"] > sum(
        len(r.rounds) for r in read_split(data["paths"]["train"])[1]
    )
    with pytest.raises(ValueError, match="not one of"):
        train_module("og", TINY, "x", "y", "z", "w")


def test_the_evaluator_traces_algorithm_1_and_skips_a_done_shard(data, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ELA_HOME", str(tmp_path))
    store = RunStore("prograsp0test")
    c = data["ckpts"]
    ev = PrograspEvaluator(store, data["clip"], c["vg"], c["qgen"], c["aint"], EvalConfig(rounds=3))
    _, records = read_split(data["paths"]["val"])
    ids = [r.id for r in records]
    out = ev.evaluate_shard("val", 0, str(data["paths"]["val"]), str(data["feats"]["val"]), ids)
    assert out["records"] == 3
    rows = store.read_jsonl("eval/val", 0)
    assert [r["id"] for r in rows] == ids
    for row, record in zip(rows, records, strict=True):
        assert len(row["rounds"]) == 3 and row["gdh"] is not None  # val has dialogs
        sizes = [len(rnd["candidates"]) for rnd in row["rounds"]]
        assert sizes == sorted(sizes) and sizes[0] >= 1  # R only grows
        for rnd in row["rounds"]:
            n = len(rnd["candidates"])
            assert len(rnd["log_p_answer"]) == len(rnd["log_p_region"]) == n and 0 <= rnd["random"] < n
            assert all(v <= 0 for v in rnd["log_p_region"]) and rnd["question"] and rnd["answer"]
        assert row["target"] == list(record.target)
        boxes = load_features(data["feats"]["val"])[record.id]["boxes"].tolist()
        assert row["random_proposal"] in boxes  # the random-proposal baseline: any box of the image
    # the same seed gives the same dialogs; a finished shard is not redone
    again = ev.evaluate_record(records[0], read_scenes(data["paths"]["val"])[ids[0]],
                               load_features(data["feats"]["val"])[ids[0]])  # fmt: skip
    assert again == rows[0]
    assert (
        ev.evaluate_shard("val", 0, str(data["paths"]["val"]), str(data["feats"]["val"]), ids)["records"] == 0
    )
    assert Path(store.shard_path("eval/val", 0)).exists()


def test_the_speaker_asks_its_best_of_k_samples_and_one_sample_is_the_papers(data) -> None:
    from ela.models.decoding import sample
    from ela.models.prograsp.modules import dialog_ids, pad
    from ela.workers.prograsp.evaluator import FALLBACK_QUESTION
    from ela.workers.prograsp.features import proposal_tokens

    c = data["ckpts"]
    _, records = read_split(data["paths"]["val"])
    feat = load_features(data["feats"]["val"])[records[0].id]
    box = tuple(float(v) for v in feat["boxes"][0].tolist())
    one = PrograspModules(data["clip"], c["vg"], c["qgen"], c["aint"], EvalConfig(question_samples=1))
    many = PrograspModules(data["clip"], c["vg"], c["qgen"], c["aint"], EvalConfig(question_samples=6))
    assert many.aint.cfg.truth and many.reader.belief is not None  # A-int trained with the belief
    logp = many.belief.log_probs(feat["crops"].numpy())

    def rows_of(m, history, k, banned, generator):
        memory = m.qgen.encode(proposal_tokens(feat, 0)[None], pad([dialog_ids(m.q_tok, history)]))
        return sample(m.qgen, memory.repeat(k), m.q_tok.bos_id, m.q_tok.eos_id, m.cfg.sampling, [banned] * k,
                      generator)  # fmt: skip

    # two rounds by hand from the same generator: the speaker's argmax, then the next round's samples
    # blocked by the 4-grams of the question asked (only the chosen one)
    history, g = [records[0].instruction], torch.Generator().manual_seed(5)
    asked = []
    for _ in range(2):
        banned = set().union(*(ngrams(q, 4) for q in asked))
        rows = rows_of(many, history, 6, banned, g)
        texts = [many.q_tok.decode(ids) or FALLBACK_QUESTION for ids in rows]
        scores = many.speaker.scores(feat, 0, texts, logp)
        empty = np.array([not ids for ids in rows])
        if not empty.all():
            scores[empty] = -np.inf  # an empty sample only when every sample is empty
        best = int(np.argmax(scores))
        asked.append(rows[best])
        history = [*history, texts[best], "no"]
    qgen = many.question_fn(feat, torch.Generator().manual_seed(5))
    first = qgen([records[0].instruction], box)
    assert [first, qgen([records[0].instruction, first, "no"], box)] == [history[1], history[3]]
    assert not ngrams(asked[1], 4) & ngrams(asked[0], 4)
    plain = rows_of(one, [records[0].instruction], 1, set(), torch.Generator().manual_seed(5))[0]
    assert one.question_fn(feat, torch.Generator().manual_seed(5))([records[0].instruction], box) == (
        one.q_tok.decode(plain) or FALLBACK_QUESTION
    )


def test_evaluator_shards_of_another_seed_go_to_their_own_stage(data, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ELA_HOME", str(tmp_path))
    store = RunStore("prograsp1test")
    c = data["ckpts"]
    ev = PrograspEvaluator(store, data["clip"], c["vg"], c["qgen"], c["aint"], EvalConfig(rounds=1, seed=1),
                           stage="eval/seed1")  # fmt: skip
    ids = [r.id for r in read_split(data["paths"]["val"])[1]][:1]
    ev.evaluate_shard("val", 0, str(data["paths"]["val"]), str(data["feats"]["val"]), ids)
    assert store.is_done("eval/seed1/val", 0) and not store.is_done("eval/val", 0)


def test_the_offline_check_scores_each_gold_round_beside_chance(data) -> None:
    c = data["ckpts"]
    modules = PrograspModules(data["clip"], c["vg"], c["qgen"], c["aint"], EvalConfig())
    _, records = read_split(data["paths"]["val"])
    feats = load_features(data["feats"]["val"])
    out = grounding_check(modules, records, feats)
    assert out["ids"] == [f"{r.id}#{n}" for r in records for n in range(1, len(r.rounds) + 1)]
    paper = PrograspModules(data["clip"], c["vg_bag"], c["qgen"], c["aint_gen"], EvalConfig())
    generative = grounding_check(paper, records, feats)  # the paper's A-int and the bag-of-words VG
    assert generative["ids"] == out["ids"] and set(generative["aint"]["hit"]) <= {0, 1}
    # the discriminative A-int's hit is its argmax over the record's candidates for the gold answer
    first, feat = records[0], feats[records[0].id]
    boxes = [tuple(b) for b in feat["boxes"].tolist()]
    cands = sorted({match_box(feat, b) for b in [*first.candidates, first.target]})
    qa = first.rounds[0]
    scores = modules.answer_fn(feat)(qa.question, qa.answer, [boxes[i] for i in cands])
    assert out["aint"]["hit"][0] == int(cands[int(np.argmax(scores))] == match_box(feat, first.target))
    for module in ("vg", "aint"):
        assert len(out[module]["hit"]) == len(out[module]["chance"]) == len(out["ids"]) > 0
        assert set(out[module]["hit"]) <= {0, 1}
    unit = 0
    for r in records:  # chance: one of the image's proposals (VG), one of the record's candidates (A-int)
        n_candidates = len({match_box(feats[r.id], b) for b in [*r.candidates, r.target]})
        for _ in r.rounds:
            assert out["vg"]["chance"][unit] == 1 / feats[r.id]["boxes"].shape[0]
            assert out["aint"]["chance"][unit] == 1 / n_candidates
            unit += 1
    # VG's hit is its argmax over the proposals under the gold dialog of that round
    first = records[0]
    history = [first.instruction, first.rounds[0].question, first.rounds[0].answer]
    top = int(np.argmax(modules.vg_log_probs(feats[first.id], history)))
    assert out["vg"]["hit"][0] == int(top == match_box(feats[first.id], first.target))


def test_aint_examples_answer_each_question_for_every_proposal_as_the_target(data) -> None:
    from ela.workers.prograsp.interpret import answer_examples

    _, records = read_split(data["paths"]["train"])
    feats = load_features(data["feats"]["train"])
    scenes = read_scenes(data["paths"]["train"])
    out = answer_examples(records, feats, scenes, seed=0)
    questions = {(r.id, qa.question) for r in records for qa in r.rounds}
    assert len(out) == sum(feats[rid]["boxes"].shape[0] for rid, _ in questions)
    for rid, question, answer, k in out:  # the answer of the user who wants proposal k, distractors too
        obj = int(feats[rid]["object_ids"][k])
        truth = SimUser(obj, scenes[rid]["graph"], 0).is_about_target(question)
        assert answer_kind(answer) == {True: "yes", False: "no", None: "which"}[truth]
