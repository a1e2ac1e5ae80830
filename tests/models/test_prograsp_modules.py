"""PROGrasp's module math: crops, geometry, region tokens, VG's scorer and loss, A-int's likelihood."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ela.models.dialog import DialogModel, DialogModelConfig
from ela.models.prograsp.modules import (
    COLOUR,
    COLOUR_BINS,
    GEOMETRY,
    MATCH,
    GroundingConfig,
    GroundingScorer,
    answer_log_likelihood,
    box_geometry,
    colour_descriptor,
    crop_boxes,
    dialog_ids,
    grounding_loss,
    masked_log_softmax,
    match_features,
    pad,
    pool_patches,
    region_tokens,
    target_ids,
    turn_ids,
    utterance_match,
)
from ela.models.text import WordTokenizer


def test_crops_follow_the_boxes_with_a_margin_and_stay_inside() -> None:
    image = np.arange(100 * 120 * 3, dtype=np.uint8).reshape(100, 120, 3)
    inner, edge, tiny = crop_boxes(image, [(10, 20, 30, 60), (-5, 90, 130, 100), (50, 50, 50.5, 50.5)], 0.1)
    assert inner.shape == (48, 24, 3)  # 20 x 40 grown by 2 and 4 px on each side
    assert np.array_equal(inner, image[16:64, 8:32])
    assert edge.shape == (11, 120, 3)  # y from 89 (1 px margin), x clipped to the image
    assert tiny.shape[:2] == (2, 2)  # never empty


def test_geometry_is_fractions_of_the_image_side() -> None:
    geo = box_geometry([(0, 32, 64, 128)], 128)
    assert geo.shape == (1, GEOMETRY)
    assert np.allclose(geo[0], [0, 0.25, 0.5, 1.0, 0.25, 0.625, 0.5, 0.75])


def test_pooled_patches_average_their_cells() -> None:
    patches = np.random.default_rng(0).normal(size=(2, 64, 5)).astype(np.float32)
    pooled = pool_patches(patches, 4)
    assert pooled.shape == (2, 16, 5)
    grid = patches.reshape(2, 8, 8, 5)
    assert np.allclose(pooled[1, 0], grid[1, :2, :2].mean(axis=(0, 1)), atol=1e-6)
    with pytest.raises(ValueError, match="square grid"):
        pool_patches(patches[:, :60], 4)


def test_region_tokens_stack_image_crop_geometry_colour_and_patches() -> None:
    d = 32
    colour = np.linspace(0, 1, COLOUR)
    tokens = region_tokens(np.ones(d), np.full(d, 2.0), np.arange(GEOMETRY), colour, np.full((4, d), 3.0))
    assert tokens.shape == (4 + 4, d) and tokens.dtype == np.float32
    assert tokens[0, 0] == 1 and tokens[1, 0] == 2 and tokens[4:].min() == 3
    assert np.array_equal(tokens[2, :GEOMETRY], np.arange(GEOMETRY)) and not tokens[2, GEOMETRY:].any()
    assert np.allclose(tokens[3, :COLOUR], colour) and not tokens[3, COLOUR:].any()
    with pytest.raises(ValueError, match="at least 30"):
        region_tokens(np.ones(16), np.ones(16), np.arange(GEOMETRY), colour, np.ones((4, 16)))
    match = np.array([0.5, 0.25, 0.75, 1.0])
    with_match = region_tokens(np.ones(d), np.full(d, 2.0), np.arange(GEOMETRY), colour, np.full((4, d), 3.0),
                               match)  # fmt: skip
    assert with_match.shape == (5 + 4, d)
    assert np.array_equal(with_match[:4], tokens[:4]) and np.array_equal(with_match[5:], tokens[4:])
    assert np.allclose(with_match[4, :MATCH], match) and not with_match[4, MATCH:].any()


def test_match_features_score_a_question_against_every_proposal() -> None:
    crops = np.array([[1.0, 0.0], [0.6, 0.8], [0.0, 1.0]])  # unit rows
    text = np.array([0.8, 0.6])
    m = match_features(crops, text, scale=10.0)
    cos = np.array([0.8, 0.96, 0.6])
    assert m.shape == (3, MATCH)
    assert np.allclose(m[:, 0], cos)
    assert np.allclose(m[:, 1], [0.8 - 0.96, 0.96 - 0.8, 0.6 - 0.96])  # margin over the best other
    share = np.exp(10 * cos) / np.exp(10 * cos).sum()
    assert np.allclose(m[:, 2], share, atol=1e-6)
    assert m[:, 3].tolist() == [0.0, 1.0, 0.0]
    lone = match_features(crops[:1], text)
    assert np.allclose(lone, [[0.8, 0.0, 1.0, 1.0]])
    with pytest.raises(ValueError, match="text \\[D\\]"):
        match_features(crops, np.ones(3))


def test_the_colour_descriptor_reads_the_centre_of_the_box() -> None:
    image = np.zeros((40, 40, 3), dtype=np.uint8)
    image[10:30, 10:30] = (255, 0, 0)  # a red square on black; the box's margin is black
    colour = colour_descriptor(image, (5, 5, 35, 35), shrink=0.25)  # centre 12.5..27.5: all red
    assert colour.shape == (COLOUR,)
    assert np.allclose(colour[:3], [1, 0, 0]) and colour[3:].sum() == pytest.approx(1.0)
    red_bin = (2 * COLOUR_BINS + 0) * COLOUR_BINS + 0
    assert colour[3 + red_bin] == pytest.approx(1.0)


def test_text_ids_join_utterances_with_sep_and_wrap_targets() -> None:
    tok = WordTokenizer.build(["i am thirsty", "do you want the can?", "yes"])
    ids = dialog_ids(tok, ["I am thirsty", "yes"])
    assert ids.count(tok.sep_id) == 1 and tok.decode(ids[-1:]) == "yes"
    assert target_ids(tok, "yes") == [tok.bos_id, tok.encode("yes")[0], tok.eos_id]
    words, turns = turn_ids(tok, ["I am thirsty", "yes"])
    assert turns == [0, 0, 0, 1] and len(words) == 4


def test_grounding_loss_is_cross_entropy_to_the_uniform_label() -> None:
    logits = torch.tensor([[0.0, 0.0, 0.0, 5.0]])
    mask = torch.tensor([[True, True, True, False]])  # the 4th proposal is padding
    targets = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    assert torch.isinf(masked_log_softmax(logits, mask)[0, 3])
    assert float(grounding_loss(logits, mask, targets)) == pytest.approx(np.log(3.0))
    best = torch.tensor([[10.0, 10.0, -10.0, 0.0]])  # all the mass on R_n, spread evenly: log 2
    assert float(grounding_loss(best, mask, targets)) == pytest.approx(np.log(2.0), abs=1e-6)


def test_the_grounding_scorer_learns_which_proposal_a_word_names() -> None:
    """Word k of the dialog names the proposal whose crop feature has its k-th unit set."""
    torch.manual_seed(0)
    torch.set_num_threads(1)  # a tiny model: threads only contend on a loaded machine
    gen = np.random.default_rng(0)
    d, vocab, n = 8, 6 + 8, 4
    model = GroundingScorer(GroundingConfig(d, vocab, hidden=32, dropout=0.0))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)

    def batch(size: int):
        crops = torch.zeros(size, n, d)
        want = torch.zeros(size, n)
        words = torch.zeros(size, 1, dtype=torch.long)
        for b in range(size):
            units = gen.permutation(d)[:n]
            crops[b, np.arange(n), units] = 1.0
            k = int(gen.integers(n))
            want[b, k], words[b, 0] = 1.0, 6 + units[k]
        return crops, words, want

    for _ in range(150):
        crops, words, want = batch(32)
        logits = model(
            crops,
            torch.zeros(32, n, GEOMETRY),
            torch.zeros(32, n, COLOUR),
            torch.zeros(32, d),
            words,
            torch.zeros_like(words),
        )
        loss = grounding_loss(logits, torch.ones(32, n, dtype=torch.bool), want)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    crops, words, want = batch(200)
    with torch.no_grad():
        logits = model(
            crops,
            torch.zeros(200, n, GEOMETRY),
            torch.zeros(200, n, COLOUR),
            torch.zeros(200, d),
            words,
            torch.zeros_like(words),
        )
    assert float((logits.argmax(-1) == want.argmax(-1)).float().mean()) > 0.9


def test_utterance_match_centres_each_utterance_over_the_proposals() -> None:
    crops = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    texts = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])  # ℓ, q1, a1
    m = utterance_match(crops, texts, max_turns=2, scale=10.0)
    assert m.shape == (3, 2)
    assert np.allclose(m[:, 0], 10 * (np.array([1.0, 0.0, 0.6]) - 1.6 / 3))
    assert np.allclose(m[:, 1], 10 * (np.array([0.0, 1.0, 0.8]) - 0.6))  # a1 shares the last column
    assert np.allclose(utterance_match(crops, texts[:1], max_turns=4)[:, 1:], 0.0)  # no utterance: 0


def test_a_scorer_built_for_the_utterance_match_needs_it() -> None:
    torch.manual_seed(0)
    model = GroundingScorer(GroundingConfig(8, 10, hidden=16, max_turns=3, utterance_match=True)).eval()
    x = (torch.randn(1, 3, 8), torch.randn(1, 3, GEOMETRY), torch.randn(1, 3, COLOUR), torch.randn(1, 8),
         pad([[6, 7]]), pad([[0, 0]]))  # fmt: skip
    match = torch.zeros(1, 3, 3)
    base = model(*x, match)
    match[0, 1, 0] = 5.0  # the second proposal fits the instruction best
    assert base.shape == (1, 3) and not torch.allclose(model(*x, match)[0, 1], base[0, 1])
    with pytest.raises(ValueError, match="expects the utterance match"):
        model(*x)
    plain = GroundingScorer(GroundingConfig(8, 10, hidden=16)).eval()
    with pytest.raises(ValueError, match="built without"):
        plain(*x, match)


def test_grounding_checkpoint_round_trips(tmp_path) -> None:
    tok = WordTokenizer.build(["red can"])
    model = GroundingScorer(GroundingConfig(8, len(tok), hidden=16)).eval()
    model.save(tmp_path / "vg.pt", tok)
    loaded, tok2, _ = GroundingScorer.from_checkpoint(tmp_path / "vg.pt")
    x = (torch.randn(1, 3, 8), torch.randn(1, 3, GEOMETRY), torch.randn(1, 3, COLOUR), torch.randn(1, 8),
         pad([[6, 7]]), pad([[0, 0]]))  # fmt: skip
    assert torch.allclose(model(*x), loaded(*x)) and tok2.vocab == tok.vocab
    torch.save({"state_dict": {}}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=r"bad\.pt' is not an ela checkpoint"):
        GroundingScorer.from_checkpoint(tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=r"vg\.pt' holds a 'grounding' model, expected 'dialog'"):
        DialogModel.from_checkpoint(tmp_path / "vg.pt")


def test_answer_likelihood_is_the_summed_token_log_likelihood_per_candidate() -> None:
    torch.manual_seed(0)
    model = DialogModel(DialogModelConfig(vocab_size=20, region_dim=8, d_model=16, n_heads=2,
                                          enc_layers=1, dec_layers=1)).eval()  # fmt: skip
    regions = torch.randn(3, 5, 8)
    context, answer = torch.tensor([7, 8, 9]), torch.tensor([1, 10, 11, 2])
    got = answer_log_likelihood(model, regions, context, answer)
    assert got.shape == (3,) and bool((got < 0).all())
    for r in range(3):
        memory = model.encode(regions[r : r + 1], context[None])
        with torch.no_grad():
            expect = model.token_logprobs(memory, answer[None]).sum()
        assert float(got[r]) == pytest.approx(float(expect), abs=1e-5)
    assert not torch.allclose(got[0], got[1])  # the region matters
