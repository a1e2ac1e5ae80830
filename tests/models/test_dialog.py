import pytest
import torch

from ela.models.decoding import SamplingConfig, ngrams, sample
from ela.models.dialog import DialogModel, DialogModelConfig
from ela.models.text import WordTokenizer

COLORS = ["red", "green", "blue", "yellow"]


def _tokenizer() -> WordTokenizer:
    return WordTokenizer.build(["what color is the cup ?", "it is", *COLORS, "a b c d e f g h"])


def _model(tok: WordTokenizer, **kw) -> DialogModel:
    torch.manual_seed(0)
    return DialogModel(DialogModelConfig(vocab_size=len(tok), region_dim=8, d_model=32, n_heads=2, **kw))


def _batch(tok: WordTokenizer, colors: list[int]):
    """The image region carries the colour as a one-hot; the answer names it."""
    regions = torch.zeros(len(colors), 3, 8)
    for i, c in enumerate(colors):
        regions[i, 0, c] = 1.0
    context = torch.tensor([tok.encode("what color is the cup ?")] * len(colors))
    target = torch.tensor([[tok.bos_id, *tok.encode(f"it is {COLORS[c]}"), tok.eos_id] for c in colors])
    return regions, context, target


def test_tokenizer_round_trip_and_specials():
    tok = _tokenizer()
    assert tok.vocab[:6] == ["[PAD]", "[BOS]", "[EOS]", "[SEP]", "[MASK]", "[UNK]"]
    assert tok.decode(tok.encode("What color is the cup?")) == "what color is the cup?"
    assert tok.encode("zebra") == [tok.unk_id]


def test_learns_to_answer_from_the_image_and_scores_the_true_option_highest():
    tok = _tokenizer()
    model = _model(tok)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    first = None
    for step in range(150):
        regions, context, target = _batch(tok, [step % 4, (step + 1) % 4, (step + 2) % 4, (step + 3) % 4])
        loss = model.loss(regions, context, target)
        first = first if first is not None else loss.item()
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    assert loss.item() < 0.2 * first
    regions, context, _ = _batch(tok, [0, 1, 2, 3])
    options = torch.tensor([[[tok.bos_id, *tok.encode(f"it is {c}"), tok.eos_id] for c in COLORS]] * 4)
    scores = model.score_options(regions, context, options)
    assert scores.argmax(-1).tolist() == [0, 1, 2, 3]
    # perplexity of the right answer is low, of a wrong one high
    right = _batch(tok, [2])[2]
    wrong = torch.tensor([[tok.bos_id, *tok.encode("it is red"), tok.eos_id]])
    assert (
        model.perplexity(regions[2:3], context[2:3], right)
        < 2.0
        < model.perplexity(regions[2:3], context[2:3], wrong)
    )
    memory = model.encode(regions, context)
    out = sample(
        model,
        memory,
        tok.bos_id,
        tok.eos_id,
        SamplingConfig(top_k=1),
        generator=torch.Generator().manual_seed(0),
    )
    assert [tok.decode(o) for o in out] == [f"it is {c}" for c in COLORS]


@pytest.mark.parametrize("copy", [False, True])
def test_cache_gives_the_same_logits_and_samples_as_recomputing(copy):
    tok = _tokenizer()
    model = _model(tok, copy=copy).eval()
    regions, context, target = _batch(tok, [0, 3])
    memory = model.encode(regions, context)
    full = model.decode(memory, target)
    caches = [{} for _ in model.blocks]
    steps = [model.decode(memory, target[:, t : t + 1], caches, start=t) for t in range(target.shape[1])]
    torch.testing.assert_close(torch.cat(steps, dim=1), full, atol=1e-5, rtol=1e-5)
    kw = dict(top_k=7, temperature=0.7, max_len=12, block_ngram=0)
    a = sample(model, memory, tok.bos_id, tok.eos_id, SamplingConfig(use_cache=True, **kw),
               generator=torch.Generator().manual_seed(5))  # fmt: skip
    b = sample(model, memory, tok.bos_id, tok.eos_id, SamplingConfig(use_cache=False, **kw),
               generator=torch.Generator().manual_seed(5))  # fmt: skip
    assert a == b


@pytest.mark.parametrize("copy", [False, True])
def test_a_repeated_memory_decodes_as_copies_of_each_context_would(copy):
    """Memory.repeat stores each context once; every row must read its own context's keys and values
    (and, with copy, its own context's words), exactly as if they had been copied once per row (and
    select picks rows of a repeated memory)."""
    from ela.models.dialog import Memory

    tok = _tokenizer()
    model = _model(tok, copy=copy).eval()
    regions, context, target = _batch(tok, [0, 3, 1])
    context = torch.cat([context, torch.tensor([tok.encode(c) for c in ("red", "blue", "green")])], 1)
    memory = model.encode(regions, context)
    words = {} if not copy else {"copy_keys": memory.copy_keys.repeat_interleave(4, 0),
                                 "text_ids": memory.text_ids.repeat_interleave(4, 0)}  # fmt: skip
    copied = Memory([(k.repeat_interleave(4, 0), v.repeat_interleave(4, 0)) for k, v in memory.kv],
                    memory.mask.repeat_interleave(4, 0), **words)  # fmt: skip
    tokens = target.repeat_interleave(4, 0)
    grouped = memory.repeat(2).repeat(2)
    assert grouped.rows == copied.rows == 12 and grouped.kv[0][0].shape[0] == 3
    torch.testing.assert_close(model.decode(grouped, tokens), model.decode(copied, tokens), atol=0, rtol=0)
    assert not torch.equal(model.decode(grouped, tokens)[0], model.decode(grouped, tokens)[4])
    rows = torch.tensor([11, 0, 5])
    picked = grouped.select(rows)
    torch.testing.assert_close(model.decode(picked, tokens[rows]), model.decode(copied, tokens)[rows])
    cfg = SamplingConfig(top_k=7, temperature=0.7, max_len=12, block_ngram=0)
    a, b = (sample(model, m, tok.bos_id, tok.eos_id, cfg, generator=torch.Generator().manual_seed(5))
            for m in (grouped, copied))  # fmt: skip
    assert len(a) == 12 and a == b
    with pytest.raises(ValueError, match="11 decoder rows for 3 contexts x group 4"):
        model.decode(grouped, tokens[:11])


def _told(tok: WordTokenizer, colors: list[str]):
    """The context tells the cup's colour ("the cup is blue", then the question); the image says nothing."""
    question = tok.encode("what color is the cup ?")
    context = torch.tensor([[*tok.encode(f"the cup is {c}"), tok.sep_id, *question] for c in colors])
    target = torch.tensor([[tok.bos_id, *tok.encode(f"it is {c}"), tok.eos_id] for c in colors])
    return torch.zeros(len(colors), 3, 8), context, target


@pytest.mark.parametrize("copy", [False, True])
def test_the_copy_decoder_answers_with_a_context_word_it_never_produced_in_training(copy):
    """With copy, the decoder learns to point at the colour its context names and so answers with a
    colour it never produced in training (yellow); without copy it cannot prefer that answer."""
    tok = _tokenizer()
    model = _model(tok, copy=copy)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for step in range(200):
        regions, context, target = _told(tok, [COLORS[(step + i) % 3] for i in range(6)])
        loss = model.loss(regions, context, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    regions, context, _ = _told(tok, COLORS)
    options = torch.tensor([[[tok.bos_id, *tok.encode(f"it is {c}"), tok.eos_id] for c in COLORS]] * 4)
    best = model.score_options(regions, context, options).argmax(-1).tolist()
    if copy:  # the mixture is a distribution: its log-probabilities serve as the logits
        probs = model.decode(model.encode(regions, context), options[:, 0]).exp().sum(-1)
        torch.testing.assert_close(probs, torch.ones_like(probs))
    assert best[:3] == [0, 1, 2]
    assert (best[3] == 3) is copy


def test_ngram_blocking_never_repeats_a_banned_4gram():
    tok = _tokenizer()
    model = _model(tok).eval()
    regions, context, _ = _batch(tok, [0] * 16)
    memory = model.encode(regions, context)
    banned_seq = tok.encode("a b c d e f g h")
    banned = [ngrams(banned_seq, 4)] * 16
    out = sample(model, memory, tok.bos_id, tok.eos_id, SamplingConfig(top_k=3, temperature=2.0, max_len=25),
                 banned=banned, generator=torch.Generator().manual_seed(1))  # fmt: skip
    for seq in out:
        grams = [tuple(seq[i : i + 4]) for i in range(len(seq) - 3)]
        assert not set(grams) & banned[0]
        assert len(grams) == len(set(grams))  # no 4-gram twice within a sequence either


def test_checkpoint_round_trip(tmp_path):
    tok = _tokenizer()
    model = _model(tok).eval()
    model.save(tmp_path / "m.pt", tok, role="teacher")
    back, tok2, ckpt = DialogModel.from_checkpoint(tmp_path / "m.pt")
    assert tok2.vocab == tok.vocab and ckpt["role"] == "teacher"
    regions, context, target = _batch(tok, [1])
    torch.testing.assert_close(back.loss(regions, context, target), model.loss(regions, context, target))


def test_length_batches_cover_every_example_once_and_group_similar_lengths():
    import random

    from ela.models.gst.data import length_batches

    lengths = [random.Random(i).randrange(5, 200) for i in range(1000)]
    batches = length_batches(lengths, 32, random.Random(0), pool=10)
    assert sorted(i for b in batches for i in b) == list(range(1000))
    assert all(len(b) <= 32 for b in batches)
    spread = sum(max(lengths[i] for i in b) - min(lengths[i] for i in b) for b in batches) / len(batches)
    plain = length_batches(lengths, 32, random.Random(0), pool=1)  # a plain shuffle
    plain_spread = sum(max(lengths[i] for i in b) - min(lengths[i] for i in b) for b in plain) / len(plain)
    assert spread < 0.25 * plain_spread
    assert sorted(i for b in plain for i in b) == list(range(1000))
