"""The discriminative A-int (models/prograsp/interpret.py): rank features, the relative match, and a
scorer that learns to read a yes, a no and a which-one on a synthetic task it cannot solve without
the answer."""

from __future__ import annotations

import numpy as np
import torch

from ela.models.prograsp.interpret import (
    RANK,
    AnswerScorer,
    AnswerScorerConfig,
    answer_loss,
    rank_features,
)
from ela.models.prograsp.modules import COLOUR, box_geometry, masked_log_softmax, relative_match


def test_rank_features_place_each_proposal_among_the_others() -> None:
    boxes = [(50, 10, 70, 30), (0, 60, 20, 90), (100, 40, 120, 50)]  # centres x 60, 10, 110; y 20, 75, 45
    r = rank_features(box_geometry(boxes, 128))
    assert r.shape == (3, RANK) and r.dtype == np.float32
    assert r[:, 0].tolist() == [0.5, 0.0, 1.0] and r[:, 1].tolist() == [0.0, 1.0, 0.5]
    assert r[:, 2].tolist() == [0, 1, 0] and r[:, 3].tolist() == [0, 0, 1]  # leftmost, rightmost
    assert r[:, 4].tolist() == [0, 1, 0] and r[:, 5].tolist() == [1, 0, 0]  # lowest (nearest), highest
    lone = rank_features(box_geometry([(0, 0, 5, 5)], 128))
    assert lone[0, :2].tolist() == [0.5, 0.5] and lone[0, 2:].sum() == 0


def test_relative_match_is_the_scaled_cosine_about_the_images_mean() -> None:
    crops = np.eye(3, dtype=np.float32)
    text = np.array([1.0, 0.0, 0.0], dtype=np.float32)
    assert np.allclose(relative_match(crops, text, scale=3.0), [2.0, -1.0, -1.0])


def _task(rng: np.random.Generator, n: int) -> tuple[list, torch.Tensor]:
    """Images of 3 proposals with one colour each (red, green, blue in a random order); the question
    names one colour, the answer is yes / no / which from a user who wants the target."""
    words = {"pad": 0, "red": 1, "green": 2, "blue": 3, "yes": 4, "no": 5, "which": 6, "the": 7}
    items, targets = [], []
    for _ in range(n):
        order = rng.permutation(3)
        colour = torch.zeros(3, COLOUR)
        colour[torch.arange(3), torch.from_numpy(order)] = 1.0
        asked, target = int(rng.integers(3)), int(rng.integers(3))
        kind = "which" if rng.random() < 0.2 else ("yes" if asked == target else "no")
        q = [words["the"], words[("red", "green", "blue")[order[asked]]]]
        items.append((colour, q, [words[kind]]))
        targets.append(target)
    return items, torch.tensor(targets)


def _inputs(items, d: int = 8) -> tuple:
    b = len(items)
    crops, geo, rank = torch.zeros(b, 3, d), torch.zeros(b, 3, 8), torch.zeros(b, 3, RANK)
    colour = torch.stack([c for c, _, _ in items])
    text = torch.zeros(b, d)
    q_ids = torch.tensor([q for _, q, _ in items])
    a_ids = torch.tensor([a for _, _, a in items])
    zeros = torch.zeros(b, 3)
    return crops, geo, colour, rank, text, q_ids, zeros, text, a_ids, zeros


def test_the_scorer_learns_what_a_yes_a_no_and_a_which_one_say_about_each_proposal() -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    model = AnswerScorer(AnswerScorerConfig(feature_dim=8, vocab_size=8, hidden=32, dropout=0.0))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    mask = torch.ones(64, 3, dtype=torch.bool)
    for _ in range(400):
        items, target = _task(rng, 64)
        loss = answer_loss(model(*_inputs(items)), mask, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    items, target = _task(np.random.default_rng(1), 600)
    everything = torch.ones(600, 3, dtype=torch.bool)
    with torch.no_grad():
        logits = model(*_inputs(items))
    p = masked_log_softmax(logits, everything).exp()
    kinds = np.array([a[0] for _, _, a in items])
    asked = np.array([int(torch.argmax(c[:, q[1] - 1])) for c, q, _ in items])  # the proposal of the colour
    yes, no, which = kinds == 4, kinds == 5, kinds == 6
    assert p[yes, asked[yes]].mean() > 0.9  # a yes: the proposal the question named
    assert p[no, asked[no]].mean() < 0.1  # a no: anything but it
    assert abs(p[which].max(-1).values.mean() - 1 / 3) < 0.1  # a which-one: nothing learned
    assert (
        float(answer_loss(logits, everything, target)) < 0.8
    )  # below ln 3 = 1.10, a scorer that learned nothing


def test_round_grounding_sums_the_instruction_and_each_real_round_only() -> None:
    from ela.models.prograsp.interpret import RoundGrounding

    torch.manual_seed(0)
    model = RoundGrounding(AnswerScorerConfig(feature_dim=8, vocab_size=8, hidden=16, dropout=0.0)).eval()
    b, n, u = 2, 3, 2
    regions = (torch.randn(b, n, 8), torch.rand(b, n, 8), torch.rand(b, n, COLOUR), torch.rand(b, n, RANK))
    instruction = (torch.randn(b, 8), torch.tensor([[1, 2], [3, 0]]), torch.randn(b, n))
    rounds = (torch.randn(b, u, 8), torch.randint(1, 8, (b, u, 3)), torch.randn(b, u, n),
              torch.randn(b, u, 8), torch.randint(1, 8, (b, u, 2)), torch.randn(b, u, n))  # fmt: skip
    with torch.no_grad():
        enc = model.encode_regions(*regions)
        alone = model.refer(enc, *instruction)
        first = model.read(enc, *(x[:, 0] for x in rounds))
        one = model.forward_dialog(regions, instruction, rounds, torch.tensor([[True, False], [True, False]]))
        none = model.forward_dialog(regions, instruction, rounds, torch.zeros(b, u, dtype=torch.bool))
    assert torch.allclose(none, alone) and torch.allclose(one, alone + first, atol=1e-6)
