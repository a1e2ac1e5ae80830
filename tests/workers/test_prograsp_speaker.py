"""The robot's speaker (workers/prograsp/speaker.py) and the category belief it and A-int read
(workers/prograsp/interpret.py): which sampled question about a region the robot asks."""

from __future__ import annotations

import zlib
from dataclasses import asdict

import numpy as np
import pytest
import torch

from ela.models.checkpoint import Checkpoint
from ela.models.prograsp.interpret import RANK, AnswerScorer, AnswerScorerConfig
from ela.models.prograsp.modules import COLOUR, GEOMETRY
from ela.models.text import WordTokenizer
from ela.sim.world.captions import category_prompt
from ela.sim.world.objects import CATEGORIES
from ela.workers.prograsp.interpret import AnswerReader, CategoryBelief
from ela.workers.prograsp.speaker import Speaker

CATS = list(CATEGORIES)
D = len(CATS)  # one text dimension per category: the prompt of category i is the unit vector e_i


def _embed(texts: list[str]) -> list[np.ndarray]:
    """A stand-in text tower: each category's prompt is its own axis, any other text a fixed mix."""
    prompts = {category_prompt(c): i for i, c in enumerate(CATS)}
    out = []
    for t in texts:
        v = np.zeros(D, dtype=np.float32)
        if t in prompts:
            v[prompts[t]] = 1.0
        else:
            v[zlib.crc32(t.encode()) % D] = 1.0
        out.append(v)
    return out


def _crops(*categories: str, sure: float = 1.0) -> np.ndarray:
    """Crop embeddings on the category axes: ``sure`` 1 points at the category, less mixes in the rest."""
    rows = np.full((len(categories), D), (1.0 - sure) / D, dtype=np.float32)
    for i, c in enumerate(categories):
        rows[i, CATS.index(c)] += sure
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def test_the_belief_sums_the_log_probability_of_each_category_a_text_names() -> None:
    belief = CategoryBelief(_embed, logit_scale=20.0)
    crops = _crops("apple", "banana")
    logp = belief.log_probs(crops)
    assert logp.shape == (2, D) and np.allclose(np.exp(logp).sum(axis=1), 1.0, atol=1e-5)
    apple = belief.truth(crops, "do you want the red apple?")
    assert apple[0] > np.log(0.5) and apple[1] < np.log(0.01)  # the apple crop is an apple, the banana not
    assert belief.truth(crops, "the red one on the left").tolist() == [0.0, 0.0]  # names no category
    landmark = belief.truth(crops, "the apple next to the banana")  # the landmark is not what r is
    assert np.allclose(landmark, logp[:, CATS.index("apple")])
    assert belief.named("is it the game controller?") == [CATS.index("game_controller")]


def _speaker(belief: CategoryBelief, weight: float = 1.0) -> Speaker:
    """A speaker over a fresh A-int (the listener) for images of category-axis crops."""
    torch.manual_seed(0)
    tok = WordTokenizer.build(["do you want the red phone?", "do you want the red one?", "the remote"])
    model = AnswerScorer(AnswerScorerConfig(feature_dim=D, vocab_size=len(tok), hidden=16, truth=True)).eval()
    cache: dict[str, np.ndarray] = {}

    def embed(texts: list[str]) -> list[np.ndarray]:
        cache.update(zip(texts, _embed(texts), strict=True))
        return [cache[t] for t in texts]

    return Speaker(model, AnswerReader(tok, cache, belief), belief, weight, embed)


def _feat(*categories: str, sure: float = 1.0) -> dict:
    n = len(categories)
    return {"crops": torch.from_numpy(_crops(*categories, sure=sure)),
            "geometry": torch.rand(n, GEOMETRY, generator=torch.Generator().manual_seed(1)),
            "colour": torch.zeros(n, COLOUR)}  # fmt: skip


def test_the_speaker_prefers_colour_and_position_where_its_clip_doubts_the_category(monkeypatch) -> None:
    belief = CategoryBelief(_embed, logit_scale=20.0)
    questions = ["do you want the red phone?", "do you want the red one?", "how about the remote?"]
    speaker = _speaker(belief)
    # a listener that finds "the remote" sharper than "the red one" (two red objects) and the phone vague
    listened = np.log([0.4, 0.5, 0.9])
    monkeypatch.setattr(speaker, "listener", lambda feat, k, qs: listened[: len(qs)])
    sure = _feat("remote", "cup", sure=0.9)  # about proposal 0, a remote the CLIP recognizes
    scores = speaker.scores(sure, 0, questions, belief.log_probs(sure["crops"].numpy()))
    assert int(np.argmax(scores)) == 2  # naming what the robot sees beats the colour
    assert scores[0] < listened[0] + np.log(0.01)  # "phone" for a remote costs what it is worth
    assert scores[1] == listened[1]  # a question that names no category pays nothing
    unsure = _feat("remote", "cup", sure=0.0)  # a CLIP that cannot tell the remote from 57 others
    scores = speaker.scores(unsure, 0, questions, belief.log_probs(unsure["crops"].numpy()))
    assert int(np.argmax(scores)) == 1  # the colour, not the noun
    flat = _speaker(belief, weight=0.0)
    monkeypatch.setattr(flat, "listener", lambda feat, k, qs: listened[: len(qs)])
    assert flat.scores(
        unsure, 0, questions, belief.log_probs(unsure["crops"].numpy())
    ).tolist() == pytest.approx(listened.tolist())  # weight 0: the listener alone


def test_the_listener_reads_the_question_against_every_proposal_of_the_image() -> None:
    belief = CategoryBelief(_embed, logit_scale=20.0)
    speaker = _speaker(belief)
    feat = _feat("remote", "cup", "phone")
    texts = ["do you want the red phone?", "how about the remote?"]
    listener = np.stack([speaker.listener(feat, k, texts) for k in range(3)])  # [proposal, question]
    assert listener.shape == (3, 2) and np.allclose(np.exp(listener).sum(axis=0), 1.0, atol=1e-5)
    # the same question about the same proposal reads the same wherever it sits in the batch
    assert np.allclose(speaker.listener(feat, 2, texts[::-1])[::-1], listener[2], atol=1e-6)
    scores = speaker.scores(feat, 2, texts, belief.log_probs(feat["crops"].numpy()))
    assert np.allclose(scores, listener[2] + [belief.truth(feat["crops"].numpy(), t)[2] for t in texts])


def test_an_aint_with_the_belief_reads_its_second_channel() -> None:
    torch.manual_seed(0)
    model = AnswerScorer(AnswerScorerConfig(feature_dim=8, vocab_size=6, hidden=16, dropout=0.0, truth=True))
    regions = model.encode_regions(torch.randn(1, 3, 8), torch.rand(1, 3, GEOMETRY), torch.rand(1, 3, COLOUR),
                                   torch.rand(1, 3, RANK))  # fmt: skip
    text, ids, match = torch.randn(1, 8), torch.tensor([[1, 2]]), torch.zeros(1, 3, 2)
    with torch.no_grad():
        base = model.refer(regions, text, ids, match)
        match[0, 1, 1] = -5.0  # the CLIP doubts that proposal 1 is what the utterance names
        doubted = model.refer(regions, text, ids, match)
    assert torch.equal(base[0, [0, 2]], doubted[0, [0, 2]]) and not torch.equal(base[0, 1], doubted[0, 1])


def test_an_aint_checkpoint_from_before_the_belief_loads_and_reads_one_channel(tmp_path) -> None:
    torch.manual_seed(0)
    tok = WordTokenizer.build(["do you want the red phone?", "no"])
    model = AnswerScorer(
        AnswerScorerConfig(feature_dim=8, vocab_size=len(tok), hidden=16, dropout=0.0)
    ).eval()
    path = tmp_path / "aint.pt"
    cfg = asdict(model.cfg)
    cfg.pop("truth")  # what a checkpoint written before the belief holds
    Checkpoint(AnswerScorer.kind, model.state_dict(), {"model": cfg}, tok.vocab, {"role": "aint"}).save(path)
    old, _, _ = AnswerScorer.from_checkpoint(str(path))
    assert not old.cfg.truth
    regions = (
        torch.randn(1, 3, 8),
        torch.rand(1, 3, GEOMETRY),
        torch.rand(1, 3, COLOUR),
        torch.rand(1, 3, RANK),
    )
    text, ids, match = torch.randn(1, 8), torch.tensor([[1, 2]]), torch.randn(1, 3)
    with torch.no_grad():
        assert torch.equal(old.refer(old.encode_regions(*regions), text, ids, match),
                           model.refer(model.encode_regions(*regions), text, ids, match))  # fmt: skip
