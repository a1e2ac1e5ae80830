"""Training a CLIP's token embedding over the caption vocabulary only, with the same result.

open_clip's BPE has 49,408 tokens; the sim's captions use a few hundred. A dense token embedding
gets a full-size gradient and AdamW update every step, about a fifth of an ``ela-tiny`` step on two
threads, for rows no caption reads. A row that never receives a gradient never moves under AdamW
without weight decay (its moments stay zero, so its update is zero), and the trainer gives
embeddings no weight decay (``train._param_groups``): training only the rows the training tokens
use gives the very weights the dense table would, to the bit (tests/models/test_clip_vocabulary.py).

``VocabularySubset`` replaces the model's ``token_embedding`` for the length of a training run. It
reads any token (one outside the subset reads its untouched row), and its state dict is the plain
``weight`` of the full table, so checkpoints, copies and evaluations see an ordinary open_clip model.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


class VocabularySubset(torch.nn.Module):
    """A token embedding whose trainable rows are those of ``used`` (token ids); the rest are frozen."""

    def __init__(self, embedding: torch.nn.Embedding, used: torch.Tensor):
        super().__init__()
        full = embedding.weight.detach()
        used = torch.unique(used.to(full.device))  # sorted: each row keeps its order in the table
        index = torch.full((full.shape[0],), -1, dtype=torch.long, device=full.device)
        index[used] = torch.arange(len(used), device=full.device)
        self.register_buffer("full", full.clone(), persistent=False)
        self.register_buffer("used", used, persistent=False)
        self.register_buffer("index", index, persistent=False)
        self.weight = torch.nn.Parameter(full[used].clone())

    def forward(self, text: torch.Tensor) -> torch.Tensor:
        rows = self.index[text]
        seen = rows >= 0
        if bool(seen.all()):
            return F.embedding(rows, self.weight)
        # a token no training caption uses (an evaluation prompt's): its row as initialised
        return torch.where(seen[..., None], F.embedding(rows.clamp(min=0), self.weight), self.full[text])

    def merged(self) -> torch.Tensor:
        """The full ``[vocab, width]`` table with the trained rows in place."""
        table = self.full.clone()
        table[self.used] = self.weight.detach()
        return table

    def _save_to_state_dict(self, destination, prefix, keep_vars):
        destination[prefix + "weight"] = self.merged()

    def _load_from_state_dict(
        self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
    ):
        key = prefix + "weight"
        if key not in state_dict:
            missing_keys.append(key)
            return
        table = state_dict[key]
        if tuple(table.shape) != tuple(self.full.shape):
            expected, got = tuple(self.full.shape), tuple(table.shape)
            error_msgs.append(f"{key}: a [vocab, width] table of shape {expected} expected, got {got}")
            return
        with torch.no_grad():
            self.full.copy_(table)
            self.weight.copy_(table[self.used])


def train_caption_vocabulary(model: torch.nn.Module, tokens: torch.Tensor) -> int:
    """Replace ``model``'s ``token_embedding`` by a ``VocabularySubset`` of the ids in ``tokens``.

    Call it before the optimizer is built. Returns the rows that will train; 0 (and the model left as
    it is) where the model has no plain trainable ``token_embedding`` (an HF text tower, a frozen or
    padded embedding, or one whose table another layer shares, as a tied language-model head does),
    so any open_clip architecture trains as before.
    """
    for name, module in model.named_modules():
        if not name.endswith("token_embedding") or type(module) is not torch.nn.Embedding:
            continue
        table = module.weight
        shared = sum(p is table for _, p in model.named_parameters(remove_duplicate=False)) > 1
        if not table.requires_grad or shared or module.padding_idx is not None or module.max_norm is not None:
            return 0
        parent = model.get_submodule(name.rpartition(".")[0]) if "." in name else model
        subset = VocabularySubset(module, tokens.reshape(-1))
        setattr(parent, name.rpartition(".")[2], subset)
        return len(subset.used)
    return 0
