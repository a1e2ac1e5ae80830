"""GST's dialog learner (§3.3): trains a teacher, questioner or student from gold (and silver)
dialogs, choosing the epoch on held-out gold dialogs, and writes a self-describing checkpoint."""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import torch

from ela.models.dialog import DialogModel, DialogModelConfig
from ela.models.gst.data import collate, dialog_examples, length_batches, student_loss
from ela.models.text import WordTokenizer
from ela.platform.checks import above, at_least, probability


@dataclass
class DialogTrainConfig:
    # hidden size (the paper's decoder: 768, 12 layers; tiny for two cores)
    d_model: int = at_least(1, default=128)
    n_heads: int = at_least(1, default=4)  # attention heads
    enc_layers: int = at_least(1, default=2)  # encoder blocks
    dec_layers: int = at_least(1, default=2)  # decoder blocks
    # most passes over gold + silver; with a held-out set, training stops once its loss stops falling
    epochs: int = at_least(1, default=4)
    patience: int = at_least(1, default=2)  # epochs without a better held-out loss before stopping
    # share of the gold training dialogs held out for the loss that chooses the epoch (0: none)
    holdout: float = probability(default=0.1)
    batch_size: int = at_least(1, default=64)  # examples per step
    # AdamW learning rate (a tiny model from scratch wants more than §3.4.4's 1e-5)
    lr: float = above(0, default=2e-3)
    weight_decay: float = at_least(0, default=0.01)  # AdamW weight decay
    mcr: bool = True  # multimodal consistency regularization on silver inputs (§3.3)
    mcr_rate: float = probability(default=0.15)  # fraction of regions zeroed and tokens masked by MCR
    max_target: int = at_least(1, default=25)  # longest target sequence (§3.4.4)
    # the decoder may copy words of its context (models/dialog.py, DialogModelConfig.copy)
    copy: bool = False
    seed: int = at_least(0, default=0)  # initialization and batch order
    threads: int = at_least(1, default=1)  # torch threads in this process
    # > 0: batch similar context lengths, sorted in pools of this many batches
    length_buckets: int = at_least(0, default=0)


class DialogLearner:
    """Trains a teacher, questioner or student from dialogs and writes a self-describing checkpoint."""

    def __init__(self, cfg: DialogTrainConfig, tokenizer: WordTokenizer):
        self.cfg, self.tok = cfg, tokenizer

    def train(
        self,
        role: str,
        gold: Sequence[dict],
        regions: dict[int, torch.Tensor],
        out_path: str,
        silver: Sequence[dict] = (),
        progress: Callable[[dict], None] | None = None,
        init: str = "",
    ) -> dict:
        """Train ``role`` (teacher/student: answers; questioner: questions) on gold (+ silver) dialogs.

        ``holdout`` of the gold dialogs (drawn by seed) are held out: after each epoch their mean
        token loss is measured, training stops after ``patience`` epochs without a better one, and the
        checkpoint keeps the best epoch's weights. ``init`` (a checkpoint of the same shape) starts
        from its weights instead of a random initialization: the student from its teacher.

        Returns the metrics: final loss, examples, steps, the chosen ``best_epoch`` and ``val_loss``,
        and ``history``, one ``{"epoch" (1-based), "loss" (the epoch's mean), "val_loss"?}`` per
        epoch. The checkpoint at ``out_path`` holds the weights, the model config, the vocabulary
        and the role.
        """
        cfg = self.cfg
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        fit, held = split_holdout(gold, cfg.holdout, cfg.seed)
        examples = [e for d in fit for e in dialog_examples(self.tok, d, role, cfg.max_target)]
        examples += [e for d in silver for e in dialog_examples(self.tok, d, role, cfg.max_target)]
        held_out = [e for d in held for e in dialog_examples(self.tok, d, role, cfg.max_target)]
        if not examples:
            raise ValueError(f"no training examples for role {role!r}: the dialogs are empty")
        model = self._model(role, regions, init)
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        steps_per_epoch = max(1, (len(examples) + cfg.batch_size - 1) // cfg.batch_size)
        # a warm-up of 10%, at least two steps and short of the end: OneCycleLR divides by zero where its
        # warm-up ends on step 0 (10 steps at 10%) or on the last step
        total = max(3, cfg.epochs * steps_per_epoch)
        warmup = max(0.1, 2 / total)
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=total, pct_start=warmup)
        rng = random.Random(cfg.seed)
        gen = torch.Generator().manual_seed(cfg.seed)
        step, losses, history = 0, [], []
        best = {"val_loss": float("inf"), "epoch": 0, "state": None}
        lengths = [len(e.context) for e in examples]
        for epoch in range(cfg.epochs):
            model.train()
            first = step
            for rows in length_batches(lengths, cfg.batch_size, rng, max(1, cfg.length_buckets)):
                batch = collate([examples[i] for i in rows], regions)
                loss = student_loss(model, batch, self.tok.mask_id, cfg.mcr, cfg.mcr_rate, gen)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"{role}: loss became {loss.item()} at step {step}")
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                opt.step()
                sched.step()
                step += 1
                losses.append(loss.item())
            record = {"epoch": epoch + 1, "loss": sum(losses[first:]) / max(1, step - first)}
            if held_out:
                record["val_loss"] = heldout_loss(model, held_out, regions, cfg.batch_size)
                if record["val_loss"] < best["val_loss"]:
                    state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                    best = {"val_loss": record["val_loss"], "epoch": epoch + 1, "state": state}
            history.append(record)
            if progress is not None:
                progress({"role": role, "epochs": cfg.epochs, **record})
            if held_out and epoch + 1 - best["epoch"] >= cfg.patience:
                break
        if best["state"] is not None:
            model.load_state_dict(best["state"])
        tail = losses[-max(1, steps_per_epoch) :]
        model.save(out_path, self.tok, role=role, train=asdict(cfg))  # atomic: a killed learner leaves none
        return {
            "loss": sum(tail) / len(tail),
            "first_loss": losses[0],
            "examples": len(examples),
            "heldout_examples": len(held_out),
            "steps": step,
            "epochs_run": len(history),
            "best_epoch": best["epoch"] or len(history),
            "val_loss": best["val_loss"] if held_out else float("nan"),
            "history": history,
        }

    def _model(self, role: str, regions: dict[int, torch.Tensor], init: str) -> DialogModel:
        """A fresh model for ``role`` (answerers read their question as a segment of its own), or the
        weights of checkpoint ``init``."""
        if init:
            model, _, _ = DialogModel.from_checkpoint(init)
            return model
        cfg = self.cfg
        region_dim = next(iter(regions.values())).shape[-1]
        return DialogModel(DialogModelConfig(
            vocab_size=len(self.tok), region_dim=region_dim, d_model=cfg.d_model, n_heads=cfg.n_heads,
            enc_layers=cfg.enc_layers, dec_layers=cfg.dec_layers, max_target=cfg.max_target,
            lead_segment=role != "questioner", copy=cfg.copy))  # fmt: skip


def split_holdout(gold: Sequence[dict], share: float, seed: int) -> tuple[list[dict], list[dict]]:
    """(fit, held-out): ``share`` of the gold dialogs, at least one when share > 0 and at least one
    remains to fit, drawn by ``seed`` (the same dialogs for every role of a seed)."""
    n = len(gold)
    k = min(n - 1, max(1, round(share * n))) if share > 0 and n > 1 else 0
    held = set(random.Random(seed).sample(range(n), k))
    return [d for i, d in enumerate(gold) if i not in held], [d for i, d in enumerate(gold) if i in held]


@torch.no_grad()
def heldout_loss(
    model: DialogModel, examples: Sequence, regions: dict[int, torch.Tensor], batch: int
) -> float:
    """Mean token negative log-likelihood of ``examples`` on clean inputs (eval mode, no MCR)."""
    model.eval()
    nll = tokens = 0.0
    for start in range(0, len(examples), batch):
        image, context, target, _ = collate(examples[start : start + batch], regions)
        logp = model.token_logprobs(model.encode(image, context), target)
        nll, tokens = nll - float(logp.sum()), tokens + float((target[:, 1:] != 0).sum())
    model.train()
    return nll / max(1.0, tokens)
