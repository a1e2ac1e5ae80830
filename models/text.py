"""A word-level tokenizer for dialog models, with the special tokens GST needs (``[MASK]`` for MCR)."""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable, Sequence

PAD, BOS, EOS, SEP, MASK, UNK = "[PAD]", "[BOS]", "[EOS]", "[SEP]", "[MASK]", "[UNK]"
SPECIALS = (PAD, BOS, EOS, SEP, MASK, UNK)
_WORD = re.compile(r"[a-z0-9]+(?:'[a-z]+)?|[^\sa-z0-9]")


def words(text: str) -> list[str]:
    """Lower-cased words and punctuation marks."""
    return _WORD.findall(text.lower())


class WordTokenizer:
    """Maps words to ids; ids 0-5 are ``[PAD] [BOS] [EOS] [SEP] [MASK] [UNK]``."""

    def __init__(self, vocab: Sequence[str]):
        if tuple(vocab[: len(SPECIALS)]) != SPECIALS:
            raise ValueError(f"a vocabulary must start with the special tokens {SPECIALS}")
        self.vocab = list(vocab)
        self.index = {w: i for i, w in enumerate(self.vocab)}
        self.pad_id, self.bos_id, self.eos_id, self.sep_id, self.mask_id, self.unk_id = range(6)

    @classmethod
    def build(cls, texts: Iterable[str], min_count: int = 1, max_size: int = 20_000) -> WordTokenizer:
        """A vocabulary of the words seen at least ``min_count`` times, most frequent first."""
        counts = Counter(w for t in texts for w in words(t))
        kept = [w for w, c in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])) if c >= min_count]
        return cls(list(SPECIALS) + kept[: max_size - len(SPECIALS)])

    def __len__(self) -> int:
        return len(self.vocab)

    def encode(self, text: str) -> list[int]:
        return [self.index.get(w, self.unk_id) for w in words(text)]

    def decode(self, ids: Iterable[int]) -> str:
        out = []
        for i in ids:
            if i == self.eos_id:
                break
            if i in (self.pad_id, self.bos_id):
                continue
            out.append(self.vocab[i])
        text = " ".join(out)
        return re.sub(r" ([?.,!'])", r"\1", text)
