"""GST's attacks: FGSM follows eq. 3.4, the token attack masks and recovers, the coreference attack
substitutes synonyms for the question's objects."""

import pytest
import torch

from ela.models.dialog import DialogModel, DialogModelConfig
from ela.models.gst.mlm import random_token_attack, train_mlm
from ela.models.text import WordTokenizer
from ela.workers.gst.robustness import (
    RobustnessEvaluator,
    coreference_attack,
    load_synonyms,
    robustness_report,
)


def _setup(tmp_path):
    options = [f"it is {c}" for c in ("red", "blue", "green")] + [f"option {k}" for k in range(97)]
    dialogs = [{"image_id": i, "caption": "a red mug on a table", "rounds": [
        {"question": "is there a mug?", "answer": "yes", "options": options, "gt_index": 0},
        {"question": "what color is it?", "answer": "it is red", "options": options, "gt_index": 0}]}
        for i in range(4)]  # fmt: skip
    texts = [o for o in options] + ["a red mug on a table", "is there a mug?", "what color is it?", "yes"]
    tok = WordTokenizer.build(texts + ["the object cup beaker"])
    torch.manual_seed(0)
    model = DialogModel(DialogModelConfig(vocab_size=len(tok), region_dim=6, d_model=32, n_heads=2))
    model.save(tmp_path / "m.pt", tok)
    dense = {i: {"round_id": 2, "relevance": [1.0, 0.5] + [0.0] * 98} for i in range(4)}
    regions = {i: torch.randn(3, 6) for i in range(4)}
    return RobustnessEvaluator(str(tmp_path / "m.pt"), dialogs, dense, regions, batch=2), tok, texts


def test_fgsm_moves_every_region_by_epsilon_along_the_relevance_weighted_gradient(tmp_path):
    ev, _, _ = _setup(tmp_path)
    d, t = ev.items[0]
    image = torch.stack([ev.regions[d["image_id"]]])
    context = torch.tensor([ev._context(d, t, None)])
    from ela.models.gst.data import pad, target_ids

    options = pad([target_ids(ev.tok, o, 25) for o in d["rounds"][t]["options"]]).unsqueeze(0)
    rel = ev.relevance[:1]
    out = ev.fgsm(image, context, options, rel, 0.05)
    delta = out - image
    assert torch.allclose(delta.abs()[delta != 0], torch.tensor(0.05))
    # direction: a small step along the sign raises the relevance-weighted NLL
    nll = lambda im: -(rel * ev.model.score_options(im, context, options)).sum()  # noqa: E731
    assert nll(image + 1e-3 * delta.sign()) > nll(image)
    assert abs(ev.ndcg() - ev.ndcg(eps=0.0)) < 1e-12
    report = robustness_report(
        ev, lambda: train_mlm(["a red mug"], ev.tok, steps=2), load_synonyms(), [0.1], [0.3], 2
    )
    assert set(report) == {"clean", "fgsm_0.1", "tokens_0.3", "tokens_0.3_std", "coreference", "units"}
    assert all(0.0 <= v <= 1.0 for k, v in report.items() if not k.endswith("std") and k != "units")
    # per round, for pairing two models' drops: one dense round (round 2) of each of the 4 dialogs
    units = report["units"]
    assert units["image_id"] == [0, 1, 2, 3] and units["round"] == [2, 2, 2, 2]
    assert sum(units["clean"]) / 4 == pytest.approx(report["clean"])
    assert sum(units["fgsm_0.1"]) / 4 == pytest.approx(report["fgsm_0.1"])


def test_every_dense_round_of_a_dialog_is_attacked(tmp_path):
    ev, _, _ = _setup(tmp_path)
    both = {i: [{"round_id": r, "relevance": [1.0, 0.5] + [0.0] * 98} for r in (1, 2)] for i in range(4)}
    ev2 = RobustnessEvaluator(str(tmp_path / "m.pt"), [d for d, _ in ev.items], both, ev.regions, batch=3)
    assert ev2.units == {"image_id": [0, 0, 1, 1, 2, 2, 3, 3], "round": [1, 2] * 4}
    per_round = ev2.ndcg_rounds()
    assert per_round.shape == (8,) and per_round[1::2] == pytest.approx(ev.ndcg_rounds())


def test_random_token_attack_masks_at_the_rate_and_recovers_with_the_mlm(tmp_path):
    _, tok, texts = _setup(tmp_path)
    mlm = train_mlm(texts, tok, steps=200, batch=32, seed=0)
    ids = [*tok.encode("a red mug on a table"), tok.sep_id, *tok.encode("is there a mug? yes")]
    same = random_token_attack(ids, 0.0, mlm, tok, torch.Generator().manual_seed(0))
    assert same == ids
    out = random_token_attack(ids, 1.0, mlm, tok, torch.Generator().manual_seed(0))
    assert len(out) == len(ids) and tok.mask_id not in out
    assert out[ids.index(tok.sep_id)] == tok.sep_id  # [SEP] is never attacked
    # with one word masked in a sentence it learned, the MLM recovers it
    sentence = tok.encode("what color is it?")
    masked = torch.tensor([[sentence[0], tok.mask_id, *sentence[2:]]])
    assert mlm(masked)[0, 1].argmax().item() == sentence[1]


def test_coreference_attack_substitutes_the_questions_objects_and_pronouns():
    syn = load_synonyms()
    caption, rounds = coreference_attack(
        "a red mug and a bowl", [{"question": "is the mug big?", "answer": "yes it is"}],
        "what is next to the mug?", syn)  # fmt: skip
    assert caption == f"a red {syn['mug'][0]} and a bowl"
    assert rounds[0]["question"] == f"is the {syn['mug'][0]} big?"
    assert rounds[0]["answer"] == f"yes {syn['it'][0]} is"
