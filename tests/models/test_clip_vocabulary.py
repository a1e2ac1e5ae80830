"""Training the token embedding over the caption vocabulary: the dense table's weights, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ela.models.clip.model import ClipConfig, create_clip, encode_texts, load_clip, save_checkpoint
from ela.models.clip.train import ClipTrainer, TrainConfig
from ela.models.clip.vocabulary import VocabularySubset, train_caption_vocabulary

CAPTIONS = [f"a {c} {o} left of the gripper" for c in ("red", "blue", "green") for o in ("mug", "ball")]


def _trained(vocabulary: bool, steps: int = 6):
    """An ela-tiny at 32 px trained ``steps`` steps on six captions, with or without the subset."""
    torch.manual_seed(0)
    model, _, tokenizer = create_clip(ClipConfig(image_size=32))
    tokens = tokenizer(CAPTIONS * 2)
    images = np.random.default_rng(0).integers(0, 256, (12, 32, 32, 3), dtype=np.uint8)
    cfg = TrainConfig(batch_size=6, warmup_steps=2, threads=1)
    trainer = ClipTrainer(model, cfg, total_steps=steps, vocabulary=tokens if vocabulary else None)
    ids = np.arange(12) % 6
    for step in range(steps):
        rows = np.arange(6) + 6 * (step % 2)
        trainer.train_step(images[rows], tokens[rows], ids[rows])
    return model, tokenizer, trainer


def test_the_caption_vocabulary_trains_to_the_dense_tables_weights_bit_for_bit():
    dense, tokenizer, plain = _trained(vocabulary=False)
    subset, _, trainer = _trained(vocabulary=True)
    assert plain.trained_rows == 0
    assert isinstance(subset.token_embedding, VocabularySubset)
    assert trainer.trained_rows == len(torch.unique(tokenizer(CAPTIONS)))  # with SOT, EOT and padding
    a, b = dense.state_dict(), subset.state_dict()
    assert list(a) == list(b)  # the subset's state dict is the plain model's: the full table
    assert b["token_embedding.weight"].shape == (49408, 128)
    assert all(torch.equal(a[k], b[k]) for k in a)
    torch.manual_seed(0)
    start = create_clip(ClipConfig(image_size=32))[0].token_embedding.weight
    moved = torch.nonzero((a["token_embedding.weight"] != start).any(1)).flatten()
    # the dense table moved the captions' rows and no other (padding, read after EOT, gets no gradient)
    assert set(moved.tolist()) == set(torch.unique(tokenizer(CAPTIONS)).tolist()) - {0}
    dense.eval(), subset.eval()
    texts = ["a red mug", "a purple teapot behind the kettle"]  # the second has tokens no caption has
    assert np.array_equal(encode_texts(dense, tokenizer, texts), encode_texts(subset, tokenizer, texts))


def test_a_subset_model_saves_and_loads_as_an_ordinary_open_clip_model(tmp_path):
    subset, tokenizer, _ = _trained(vocabulary=True, steps=2)
    subset.eval()
    path = save_checkpoint(subset, ClipConfig(image_size=32), tmp_path / "clip.pt")
    loaded, _, _, _ = load_clip(path)
    assert type(loaded.token_embedding) is torch.nn.Embedding
    assert np.array_equal(
        encode_texts(loaded, tokenizer, CAPTIONS), encode_texts(subset, tokenizer, CAPTIONS)
    )
    # and a full table loads back into the subset: its trained rows and frozen rows alike
    table = torch.randn(49408, 128)
    subset.load_state_dict({**subset.state_dict(), "token_embedding.weight": table})
    assert torch.equal(subset.token_embedding.merged(), table)


def test_a_table_of_the_wrong_shape_is_refused_naming_the_key():
    subset, _, _ = _trained(vocabulary=True, steps=1)
    state = {**subset.state_dict(), "token_embedding.weight": torch.zeros(10, 128)}
    with pytest.raises(RuntimeError, match=r"token_embedding\.weight.*\(49408, 128\).*\(10, 128\)"):
        subset.load_state_dict(state)


def test_a_frozen_or_shared_token_embedding_is_left_dense():
    torch.manual_seed(0)
    model, _, tokenizer = create_clip(ClipConfig(image_size=32))
    model.token_embedding.weight.requires_grad_(False)
    assert train_caption_vocabulary(model, tokenizer(CAPTIONS)) == 0
    assert type(model.token_embedding) is torch.nn.Embedding
    model, _, _ = create_clip(ClipConfig(image_size=32))
    # a tied output head (open_clip's tie_lm_head) reads the whole table: no row may be left out
    model.lm_head = torch.nn.Linear(128, 49408, bias=False)
    model.lm_head.weight = model.token_embedding.weight
    assert train_caption_vocabulary(model, tokenizer(CAPTIONS)) == 0
    assert type(model.token_embedding) is torch.nn.Embedding


def test_bench_clip_train_times_both_tables_and_finds_the_same_weights(capsys):
    import argparse

    from ela.orchestration.bench import clip_train

    parser = argparse.ArgumentParser()
    clip_train.configure(parser)
    args = parser.parse_args(
        ["--archs", "ela-tiny:32", "--steps", "1", "--batch-size", "8", "--threads", "1"]
    )
    assert clip_train.run(args) == 0
    out = capsys.readouterr().out
    assert "dense table (baseline)" in out and "caption vocabulary" in out
    assert "same weights after 3 steps: yes" in out
