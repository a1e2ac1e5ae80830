"""A small masked language model over dialog text, for the random token attack of §3.6.2: mask a share
of a dialog history's tokens, then recover them with the MLM (as BERT-ATTACK does with BERT)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ela.models.text import WordTokenizer


class DialogMLM(nn.Module):
    def __init__(
        self, vocab_size: int, d_model: int = 96, n_heads: int = 4, layers: int = 2, max_len: int = 256
    ):
        super().__init__()
        self.tok = nn.Embedding(vocab_size, d_model, padding_idx=0)
        self.pos = nn.Embedding(max_len, d_model)
        layer = nn.TransformerEncoderLayer(
            d_model, n_heads, 4 * d_model, 0.1, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.head = nn.Linear(d_model, vocab_size)
        self.max_len = max_len

    def forward(self, ids: torch.Tensor) -> torch.Tensor:
        ids = ids[:, -self.max_len :]
        pos = torch.arange(ids.shape[1], device=ids.device)
        return self.head(self.encoder(self.tok(ids) + self.pos(pos), src_key_padding_mask=ids == 0))


def train_mlm(texts: Sequence[str], tok: WordTokenizer, steps: int = 300, batch: int = 64, seed: int = 0,
              rate: float = 0.15) -> DialogMLM:  # fmt: skip
    """Train on ``texts`` with BERT's objective: predict ``rate`` of the tokens, hidden by [MASK]."""
    from ela.models.gst.data import pad

    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    encoded = [tok.encode(t)[-255:] for t in texts if t.strip()]
    model = DialogMLM(len(tok))
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    model.train()
    for _ in range(steps):
        rows = torch.randint(len(encoded), (batch,), generator=gen).tolist()
        ids = pad([encoded[r] for r in rows])
        hit = (torch.rand(ids.shape, generator=gen) < rate) & (ids != 0)
        if not bool(hit.any()):
            continue
        logits = model(ids.masked_fill(hit, tok.mask_id))
        loss = nn.functional.cross_entropy(logits[hit], ids[hit])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model.eval()


@torch.no_grad()
def random_token_attack(ids: Sequence[int], rate: float, mlm: DialogMLM, tok: WordTokenizer,
                        generator: torch.Generator) -> list[int]:  # fmt: skip
    """Mask ``rate`` of ``ids`` (never [SEP]) and let the MLM recover each masked token with its best
    guess (§3.6.2): where the guess is wrong the history is perturbed, often plausibly."""
    x = torch.tensor([list(ids)])
    hit = (torch.rand(x.shape, generator=generator) < rate) & (x != tok.sep_id) & (x != 0)
    if not bool(hit.any()):
        return list(ids)
    logits = mlm(x.masked_fill(hit, tok.mask_id))[:, -x.shape[1] :]
    logits[..., : len(("[PAD]", "[BOS]", "[EOS]", "[SEP]", "[MASK]", "[UNK]"))] = float("-inf")
    guess = logits.argmax(-1)
    return torch.where(hit, guess, x)[0].tolist()
