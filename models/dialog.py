"""The GST dialog model (§3.4.4 in miniature): an encoder over image regions and the dialog text, and
a transformer decoder that generates the answer (teacher, student) or the question (questioner).

Teacher ``P_T(a | v, d<t, q_t)``, questioner ``P_Q(q_t | v, d<t)`` and student share this
architecture and are trained separately. Regions are CLIP image tokens (patch tokens plus the global
token) from the backbone; text is word ids from :class:`ela.models.text.WordTokenizer`. With
``DialogModelConfig.copy`` the decoder also points at the words of its context (a departure from
§3.4.4's decoder for models trained from scratch on a few hundred dialogs: docs/gst.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from ela.models.checkpoint import VocabCheckpoint
from ela.models.text import SEP, SPECIALS

SEP_ID = SPECIALS.index(SEP)  # the same id in every WordTokenizer vocabulary


@dataclass
class DialogModelConfig:
    vocab_size: int  # words in the tokenizer, specials included
    region_dim: int  # width of one image region feature (the CLIP token width)
    d_model: int = 128  # hidden size of encoder and decoder
    n_heads: int = 4  # attention heads per block
    enc_layers: int = 2  # encoder blocks over regions + text
    dec_layers: int = 2  # decoder blocks
    max_context: int = 256  # longest encoder text (caption + history + question), as in §3.4.4
    max_target: int = 25  # longest generated sequence, as in §3.4.4
    dropout: float = 0.1
    # True: the text before the first [SEP] (the GST answerer's question, models/gst/data.py) gets its
    # own segment embedding, so the model can tell the question it answers from the history
    lead_segment: bool = False
    # True: the decoder may copy a word of its context (question, caption, history) through a learned
    # gate between the vocabulary and an attention over the context's words, a pointer-generator
    # (See et al., 2017); absent from older checkpoints' configs
    copy: bool = False


class DecoderBlock(nn.Module):
    """Causal self-attention with a key-value cache, cross-attention to the encoder, MLP."""

    def __init__(self, cfg: DialogModelConfig):
        super().__init__()
        d, self.h = cfg.d_model, cfg.n_heads
        self.ln1, self.ln2, self.ln3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.qkv, self.self_out = nn.Linear(d, 3 * d), nn.Linear(d, d)
        self.q, self.kv, self.cross_out = nn.Linear(d, d), nn.Linear(d, 2 * d), nn.Linear(d, d)
        self.mlp = nn.Sequential(nn.Linear(d, 4 * d), nn.GELU(), nn.Linear(4 * d, d))
        self.drop = nn.Dropout(cfg.dropout)

    def heads(self, x: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape
        return x.view(b, t, self.h, d // self.h).transpose(1, 2)

    def merge(self, x: torch.Tensor) -> torch.Tensor:
        b, h, t, dh = x.shape
        return x.transpose(1, 2).reshape(b, t, h * dh)

    def memory_kv(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k, v = self.kv(memory).chunk(2, dim=-1)
        return self.heads(k), self.heads(v)

    def forward(self, x, memory_kv, memory_mask, cache: dict | None = None, group: int = 1):
        """``x`` [B·group, T, d]: rows ``i * group … (i + 1) * group - 1`` read context ``i`` of
        ``memory_kv`` ([B, h, M, dh] each) and ``memory_mask`` (:class:`Memory`)."""
        q, k, v = (self.heads(t) for t in self.qkv(self.ln1(x)).chunk(3, dim=-1))
        if cache is not None and "k" in cache:
            k, v = torch.cat([cache["k"], k], dim=2), torch.cat([cache["v"], v], dim=2)
        if cache is not None:
            cache["k"], cache["v"] = k, v
        # new queries attend to every cached position and causally among themselves
        t_new, t_all = q.shape[2], k.shape[2]
        causal = None  # one new query may see every position
        if t_new > 1:
            causal = torch.ones(t_new, t_all, dtype=torch.bool, device=x.device).tril(t_all - t_new)
        # no dropout on the attention weights: on a CPU it costs a third of a training step
        x = x + self.drop(self.self_out(self.merge(F.scaled_dot_product_attention(q, k, v, causal))))
        mk, mv = memory_kv
        cq = self.heads(self.q(self.ln2(x)))
        if cq.shape[0] != mk.shape[0] * group:
            raise ValueError(f"{cq.shape[0]} decoder rows for {mk.shape[0]} contexts x group {group}")
        if group > 1:  # fold them into the query axis: each query reads its own context's memory
            b, h, t, dh = cq.shape
            folded = cq.view(-1, group, h, t, dh).transpose(1, 2).reshape(-1, h, group * t, dh)
            att = F.scaled_dot_product_attention(folded, mk, mv, memory_mask)
            att = att.view(-1, h, group, t, dh).transpose(1, 2).reshape(b, h, t, dh)
        else:
            att = F.scaled_dot_product_attention(cq, mk, mv, memory_mask)
        x = x + self.drop(self.cross_out(self.merge(att)))
        return x + self.drop(self.mlp(self.ln3(x)))


@dataclass
class Memory:
    """The encoder's output for a batch of contexts, with each decoder block's keys and values.

    ``group`` sequences are decoded per context (``repeat``): rows ``i * group … (i + 1) * group - 1`` of
    the decoder batch read context ``i``, whose keys and values are stored once."""

    kv: list[tuple[torch.Tensor, torch.Tensor]]
    mask: torch.Tensor  # [B, 1, 1, M] True where the decoder may attend
    group: int = 1
    copy_keys: torch.Tensor | None = None  # [B, L, d] the context words' keys (DialogModelConfig.copy)
    text_ids: torch.Tensor | None = None  # [B, L] their word ids, 0 at pads

    @property
    def rows(self) -> int:
        """Sequences in the decoder batch: contexts × ``group``."""
        return self.mask.shape[0] * self.group

    def repeat(self, n: int) -> Memory:
        """Each context ``n`` times in a row (to score or sample ``n`` sequences per context), without
        copying its keys and values: the decoder's cross-attention folds the ``n`` into its queries."""
        return dataclasses.replace(self, group=self.group * n)

    def select(self, rows: torch.Tensor) -> Memory:
        """The decoder rows ``rows`` (indices into ``range(self.rows)``) as a memory of group 1."""
        contexts = rows // self.group
        kv = [(k[contexts], v[contexts]) for k, v in self.kv]
        if self.copy_keys is None:
            return Memory(kv, self.mask[contexts])
        return Memory(kv, self.mask[contexts], 1, self.copy_keys[contexts], self.text_ids[contexts])


class DialogModel(nn.Module, VocabCheckpoint, kind="dialog", config=DialogModelConfig):
    def __init__(self, cfg: DialogModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.region_proj = nn.Linear(cfg.region_dim, d)
        self.tok = nn.Embedding(cfg.vocab_size, d, padding_idx=0)
        self.enc_pos = nn.Embedding(cfg.max_context, d)
        self.dec_pos = nn.Embedding(cfg.max_target + 1, d)
        self.segment = nn.Embedding(2, d)  # 0 image region, 1 text
        # added to the lead text segment (lead_segment); absent from older checkpoints' configs
        self.lead = nn.Parameter(torch.zeros(d)) if cfg.lead_segment else None
        layer = nn.TransformerEncoderLayer(
            d, cfg.n_heads, 4 * d, cfg.dropout, batch_first=True, norm_first=True
        )
        layer.self_attn.dropout = 0.0  # dropout stays on the residual paths only (see DecoderBlock)
        self.encoder = nn.TransformerEncoder(layer, cfg.enc_layers, enable_nested_tensor=False)
        self.blocks = nn.ModuleList(DecoderBlock(cfg) for _ in range(cfg.dec_layers))
        self.ln_f = nn.LayerNorm(d)
        self.head = nn.Linear(d, cfg.vocab_size, bias=False)
        self.head.weight = self.tok.weight  # tied input and output embeddings
        if cfg.copy:
            self.copy_key, self.copy_query, self.copy_gate = nn.Linear(d, d), nn.Linear(d, d), nn.Linear(d, 1)
        self.apply(_init)

    def encode(self, regions: torch.Tensor, context: torch.Tensor) -> Memory:
        """``regions`` [B, R, region_dim] float, ``context`` [B, L] word ids (0 = pad) → :class:`Memory`."""
        # keep the last max_context tokens (answer_context fits the question and the newest history)
        context = context[:, -self.cfg.max_context :]
        b, r = regions.shape[:2]
        real = context != 0
        # positions count real tokens only: a sequence reads the same left- or right-padded
        pos = (real.long().cumsum(1) - 1).clamp(min=0)
        text = self.tok(context) + self.enc_pos(pos) + self.segment.weight[1]
        if self.lead is not None:
            before_sep = (context == SEP_ID).long().cumsum(1) == 0
            text = text + (before_sep & real)[..., None] * self.lead
        image = self.region_proj(regions) + self.segment.weight[0]
        pad = torch.cat([torch.zeros(b, r, dtype=torch.bool, device=context.device), context == 0], dim=1)
        hidden = self.encoder(torch.cat([image, text], dim=1), src_key_padding_mask=pad)
        kv, mask = [blk.memory_kv(hidden) for blk in self.blocks], (~pad)[:, None, None, :]
        if not self.cfg.copy:
            return Memory(kv, mask)
        return Memory(kv, mask, 1, self.copy_key(hidden[:, r:]), context)

    def decode(self, memory: Memory, tokens: torch.Tensor, caches: list[dict] | None = None, start: int = 0):
        """Logits [B, T, V] (with copy, log-probabilities) for decoder inputs ``tokens`` [B, T] at positions
        ``start``…; with ``caches`` (one dict per block) only the new tokens are computed and the caches
        grow."""
        pos = torch.arange(start, start + tokens.shape[1], device=tokens.device).clamp(
            max=self.cfg.max_target
        )
        x = self.tok(tokens) + self.dec_pos(pos)
        for i, blk in enumerate(self.blocks):
            x = blk(x, memory.kv[i], memory.mask, None if caches is None else caches[i], memory.group)
        x = self.ln_f(x)
        if not self.cfg.copy:
            return self.head(x)
        # log(g · P_vocab + (1 - g) · P_copy): normalized log-probabilities, which serve as logits
        gate = self.copy_gate(x)
        vocab = F.logsigmoid(gate) + self.head(x).log_softmax(-1)
        return torch.logaddexp(vocab, F.logsigmoid(-gate) + torch.log(self.copy_probs(x, memory) + 1e-9))

    def copy_probs(self, x: torch.Tensor, memory: Memory) -> torch.Tensor:
        """P_copy(w) [B·group, T, V]: the attention of each decoder state in ``x`` [B·group, T, d] over
        its context's words, summed per word id."""
        keys, ids = memory.copy_keys, memory.text_ids
        b, g, t = ids.shape[0], memory.group, x.shape[1]
        query = self.copy_query(x).reshape(b, g * t, -1)  # each context's rows folded, as in DecoderBlock
        att = (query @ keys.transpose(1, 2) / math.sqrt(keys.shape[-1])).masked_fill(ids[:, None] == 0, -1e9)
        probs = att.softmax(-1)
        out = probs.new_zeros(b, g * t, self.cfg.vocab_size)
        out.scatter_add_(2, ids[:, None].expand(-1, g * t, -1), probs)
        return out.view(b * g, t, -1)

    def token_logprobs(self, memory: Memory, target: torch.Tensor) -> torch.Tensor:
        """``target`` [B, S] = BOS w_1 … w_S EOS (0-padded) → log P(w_s | c, w_<s) [B, S-1], 0 at pads."""
        logits = self.decode(memory, target[:, :-1])
        logp = logits.log_softmax(-1).gather(-1, target[:, 1:, None]).squeeze(-1)
        return logp * (target[:, 1:] != 0)

    def loss(self, regions, context, target) -> torch.Tensor:
        """Mean token negative log-likelihood of the target (eq. 3.1)."""
        logp = self.token_logprobs(self.encode(regions, context), target)
        return -logp.sum() / (target[:, 1:] != 0).sum().clamp(min=1)

    @torch.no_grad()
    def score_options(self, regions, context, options: torch.Tensor) -> torch.Tensor:
        """``options`` [B, K, S] candidate answers → summed token log-likelihood [B, K] (higher = better)."""
        b, k, s = options.shape
        memory = self.encode(regions, context).repeat(k)
        return self.token_logprobs(memory, options.reshape(b * k, s)).sum(-1).view(b, k)

    @torch.no_grad()
    def perplexity(self, regions, context, target) -> torch.Tensor:
        """PPL(a) = exp(-1/S Σ log P(w_s | c, w_<s)) per row [B] (the filter of eq. 3.2)."""
        logp = self.token_logprobs(self.encode(regions, context), target)
        n = (target[:, 1:] != 0).sum(-1).clamp(min=1)
        return torch.exp(-logp.sum(-1) / n)


def n_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def _init(m: nn.Module) -> None:
    # small normal weights, as in GPT-2: keeps the tied output logits near uniform at the start
    if isinstance(m, nn.Linear | nn.Embedding):
        nn.init.normal_(m.weight, std=0.02)
    if isinstance(m, nn.Linear) and m.bias is not None:
        nn.init.zeros_(m.bias)
