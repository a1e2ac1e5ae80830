"""The robot's speaker (workers/prograsp/speaker.py) and the category belief it and A-int read
(workers/prograsp/interpret.py): which sampled question about a region the robot asks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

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
            v[hash(t) % D] = 1.0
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


def test_the_speaker_prefers_colour_and_position_where_its_clip_doubts_the_category() -> None:
    belief = CategoryBelief(_embed, logit_scale=20.0)
    questions = ["do you want the red phone?", "do you want the red one?", "how about the remote?"]
    feat = {"crops": torch.from_numpy(_crops("remote", "cup", sure=0.9))}
    speaker = Speaker(_embed, belief, truth_weight=1.0)
    logp = speaker.category_log_probs(feat)
    scores = speaker.scores(feat, 0, questions, logp)  # about proposal 0, a remote
    assert scores[1] == 0.0 and scores[0] < np.log(0.01)  # "phone" for a remote costs what it is worth
    assert scores[2] > np.log(0.99)  # naming what the crop is costs nothing
    unsure = {"crops": torch.from_numpy(_crops("remote", "cup", sure=0.0))}
    scores = speaker.scores(unsure, 0, questions, speaker.category_log_probs(unsure))
    assert int(np.argmax(scores)) == 1  # a CLIP that cannot tell: the colour, not the noun
    flat = Speaker(_embed, belief, truth_weight=0.0).scores(feat, 0, questions, logp)
    assert flat.tolist() == [0.0, 0.0, 0.0]  # no listener and no belief: nothing to choose by


def test_the_listener_is_a_distribution_over_the_images_proposals() -> None:
    torch.manual_seed(0)
    texts = ["do you want the red phone?", "how about the remote?"]
    text = dict(zip(texts, _embed(texts), strict=True))
    belief = CategoryBelief(_embed, logit_scale=20.0)
    tok = WordTokenizer.build(texts)
    model = AnswerScorer(AnswerScorerConfig(feature_dim=D, vocab_size=len(tok), hidden=16, truth=True)).eval()
    n = 3
    feat = {"crops": torch.from_numpy(_crops("remote", "cup", "phone")), "geometry": torch.rand(n, GEOMETRY),
            "colour": torch.rand(n, COLOUR)}  # fmt: skip
    speaker = Speaker(lambda ts: [text[t] for t in ts], belief, 1.0, model, AnswerReader(tok, text, belief))
    listener = np.stack([speaker.listener(feat, k, texts) for k in range(n)])  # [proposal, question]
    assert listener.shape == (n, 2) and np.allclose(np.exp(listener).sum(axis=0), 1.0, atol=1e-5)
    scores = speaker.scores(feat, 2, texts, speaker.category_log_probs(feat))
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
    plain = AnswerScorer(AnswerScorerConfig(feature_dim=8, vocab_size=6, hidden=16))
    assert not plain.cfg.truth  # a checkpoint saved before the belief loads without it
    with pytest.raises(RuntimeError):
        plain.refer(plain.encode_regions(*(torch.zeros(1, 3, k) for k in (8, GEOMETRY, COLOUR, RANK))),
                    text, ids, match)  # fmt: skip
