"""Batched sampling from a :class:`DialogModel`: top-k (k = 7) with temperature (0.7) and n-gram
blocking (no 4-gram twice among a dialog's questions), with or without the key-value cache (§3.4.4)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ela.models.dialog import DialogModel, Memory
from ela.platform.checks import above, at_least


@dataclass
class SamplingConfig:
    top_k: int = at_least(1, default=7)  # sample among the k most likely tokens (§3.4.4)
    temperature: float = above(0, default=0.7)  # softmax temperature (§3.4.4)
    max_len: int = at_least(1, default=25)  # tokens per sequence, EOS included
    block_ngram: int = at_least(0, default=4)  # no n-gram twice; 0 turns blocking off
    use_cache: bool = True  # incremental decoding with the key-value cache


def ngrams(ids: Sequence[int], n: int) -> set[tuple[int, ...]]:
    return {tuple(ids[i : i + n]) for i in range(len(ids) - n + 1)}


@torch.no_grad()
def sample(
    model: DialogModel,
    memory: Memory,
    bos: int,
    eos: int,
    cfg: SamplingConfig,
    banned: Sequence[set[tuple[int, ...]]] | None = None,
    generator: torch.Generator | None = None,
) -> list[list[int]]:
    """One sequence per row of ``memory`` → token ids without BOS/EOS.

    ``banned[b]`` holds the n-grams that row b may not produce (e.g. those of the dialog's earlier
    questions); n-grams the row itself produced are blocked too. With ``cfg.use_cache`` each step feeds
    only the newest token; without it the whole prefix is recomputed (same outputs, slower).
    """
    b = memory.rows
    device = memory.mask.device
    tokens = torch.full((b, 1), bos, dtype=torch.long, device=device)
    caches = [{} for _ in model.blocks] if cfg.use_cache else None
    done = torch.zeros(b, dtype=torch.bool, device=device)
    out: list[list[int]] = [[] for _ in range(b)]
    n = cfg.block_ngram
    # per row: (n-1)-token prefix -> the tokens that would complete a banned n-gram
    blocked: list[dict[tuple[int, ...], set[int]]] = [{} for _ in range(b)]
    if n > 0:
        for row in range(b):
            for gram in banned[row] if banned is not None else ():
                blocked[row].setdefault(gram[:-1], set()).add(gram[-1])
    for step in range(cfg.max_len):
        if caches is not None:
            logits = model.decode(memory, tokens[:, -1:], caches, start=step)[:, -1]
        else:
            logits = model.decode(memory, tokens)[:, -1]
        logits = logits / cfg.temperature
        logits[:, 0] = float("-inf")  # never PAD
        logits[:, bos] = float("-inf")
        if n > 0:
            for row in range(b):
                if not done[row] and len(out[row]) >= n - 1:
                    hits = blocked[row].get(tuple(out[row][len(out[row]) - (n - 1) :]))
                    if hits:
                        logits[row, list(hits)] = float("-inf")
        top, idx = logits.topk(min(cfg.top_k, logits.shape[-1]), dim=-1)
        choice = torch.multinomial(top.softmax(-1), 1, generator=generator)
        nxt = idx.gather(-1, choice).squeeze(-1)
        nxt = torch.where(done, torch.full_like(nxt, eos), nxt)
        for row, token in enumerate(nxt.tolist()):
            if not done[row] and token != eos:
                out[row].append(token)
                if n > 0 and len(out[row]) >= n:  # the row may not repeat its own n-grams either
                    gram = tuple(out[row][-n:])
                    blocked[row].setdefault(gram[:-1], set()).add(gram[-1])
        done |= nxt == eos
        tokens = torch.cat([tokens, nxt[:, None]], dim=1)
        if bool(done.all()):
            break
    return out
