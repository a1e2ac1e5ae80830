"""GST training examples and losses (§3.3): teacher and questioner targets, MCR perturbation, the
student objective of eq. 3.2 with the perplexity filter applied upstream.

A dialog is a dict ``{"image_id", "caption", "rounds": [{"question", "answer", "ppl"?}], "silver"?}``;
regions are a ``[R, D]`` tensor per image (CLIP patch tokens + the global token).
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ela.models.dialog import SEP_ID, DialogModel, DialogModelConfig
from ela.models.text import WordTokenizer

ROLES = ("teacher", "student", "questioner")  # teacher and student both learn answers
MAX_CONTEXT = DialogModelConfig.max_context  # longest encoder text, tokens


@dataclass
class Example:
    image_id: int
    context: list[int]  # (the question [SEP], for the teacher) caption [SEP] q1 a1 [SEP] …
    target: list[int]  # BOS w_1 … w_S EOS
    silver: bool = False  # generated data: MCR applies, and the PPL filter chose it


def history_ids(tok: WordTokenizer, caption: str, rounds: Sequence[dict]) -> list[int]:
    """The dialog history d_<t: caption, then each question and answer, separated by [SEP]."""
    ids = tok.encode(caption)
    for r in rounds:
        ids += [tok.sep_id, *tok.encode(r["question"]), *tok.encode(r["answer"])]
    return ids


def answer_context(
    tok: WordTokenizer,
    caption: str,
    rounds: Sequence[dict],
    question: str,
    history: Sequence[int] | None = None,
    max_len: int = MAX_CONTEXT,
) -> list[int]:
    """The teacher's context c_t = (q_t, d_<t): the question first, [SEP], then the history.

    The question leads so that it sits at the same positions in every example, whatever the length
    of the history (with DialogModelConfig.lead_segment it also has its own segment embedding); a
    history longer than ``max_len`` allows loses its oldest tokens. ``history`` (word ids) replaces
    ``history_ids(tok, caption, rounds)``, for the attacks that perturb it."""
    lead = [*tok.encode(question)[: max_len - 1], tok.sep_id]
    history = list(history_ids(tok, caption, rounds) if history is None else history)
    return lead + history[max(0, len(history) - (max_len - len(lead))) :]


def target_ids(tok: WordTokenizer, text: str, max_len: int) -> list[int]:
    return [tok.bos_id, *tok.encode(text)[: max_len - 1], tok.eos_id]


def dialog_examples(tok: WordTokenizer, dialog: dict, role: str, max_target: int = 25) -> list[Example]:
    """The training tuples of one dialog: the teacher learns a_t from (v, d_<t, q_t) (eq. 3.1), the
    questioner q_t from (v, d_<t). Silver rounds that the perplexity filter dropped carry ``"kept": False``
    and give no teacher/student example."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    out = []
    rounds = dialog["rounds"]
    silver = bool(dialog.get("silver", False))
    for t, rnd in enumerate(rounds):
        if role == "questioner":
            history = history_ids(tok, dialog["caption"], rounds[:t])
            out.append(
                Example(dialog["image_id"], history, target_ids(tok, rnd["question"], max_target), silver)
            )
        elif rnd.get("kept", True):
            context = answer_context(tok, dialog["caption"], rounds[:t], rnd["question"])
            out.append(
                Example(dialog["image_id"], context, target_ids(tok, rnd["answer"], max_target), silver)
            )
    return out


def pad(seqs: Sequence[Sequence[int]], left: bool = False) -> torch.Tensor:
    """Right-padded (or left-padded, so that the newest history survives truncation) id matrix."""
    width = max(len(s) for s in seqs)
    out = torch.zeros(len(seqs), width, dtype=torch.long)
    for i, s in enumerate(seqs):
        if left:
            out[i, width - len(s) :] = torch.tensor(s, dtype=torch.long)
        else:
            out[i, : len(s)] = torch.tensor(s, dtype=torch.long)
    return out


def length_batches(
    lengths: Sequence[int], batch_size: int, rng: random.Random, pool: int = 1
) -> list[list[int]]:
    """One epoch of batches (example indices) whose contexts have similar lengths, so that left
    padding wastes little: shuffle, sort within pools of ``pool`` batches, then shuffle the batches."""
    order = list(range(len(lengths)))
    rng.shuffle(order)
    span = batch_size * pool
    batches = []
    for start in range(0, len(order), span):
        chunk = sorted(order[start : start + span], key=lambda i: lengths[i])
        batches += [chunk[i : i + batch_size] for i in range(0, len(chunk), batch_size)]
    rng.shuffle(batches)
    return batches


def collate(examples: Sequence[Example], regions: dict[int, torch.Tensor]):
    """→ (regions [B, R, D], context [B, L] left-padded, target [B, S], silver [B] bool)."""
    image = torch.stack([regions[e.image_id] for e in examples])
    return (
        image,
        pad([e.context for e in examples], left=True),
        pad([e.target for e in examples]),
        torch.tensor([e.silver for e in examples]),
    )


def mcr_perturb(regions, context, mask_id: int, rate: float = 0.15, generator: torch.Generator | None = None):
    """MCR's stochastic function 𝓜 (§3.3): zero ``rate`` of the image regions and replace ``rate`` of
    the (non-pad) word tokens with [MASK]. Returns new tensors; the inputs are left untouched."""
    drop = torch.rand(regions.shape[:2], generator=generator) < rate
    regions = regions.masked_fill(drop[..., None], 0.0)
    # words only: [SEP] stays, so the segments (the question before the first one) stay where they are
    hit = (torch.rand(context.shape, generator=generator) < rate) & (context != 0) & (context != SEP_ID)
    return regions, context.masked_fill(hit, mask_id)


def student_loss(
    model: DialogModel, batch, mask_id: int, mcr: bool = True, rate: float = 0.15, generator=None
):
    """Eq. 3.2: the gold term on clean inputs plus the silver term on MCR-perturbed inputs, each a mean
    token NLL over its own tuples (the silver tuples reaching here already passed the PPL filter)."""
    regions, context, target, silver = batch
    losses = []
    for is_silver in (False, True):
        rows = silver == is_silver
        if not bool(rows.any()):
            continue
        r, c, t = regions[rows], context[rows], target[rows]
        if is_silver and mcr:
            r, c = mcr_perturb(r, c, mask_id, rate, generator)
        losses.append(model.loss(r, c, t))
    return sum(losses)
