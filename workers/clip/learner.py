"""The CLIP pretraining ``Learner``: a plain class over the pair store, and its Ray actor wrapper.

The driver hands it configs and a store home; it reads the pair shards itself (data moves through
the run directory), trains epoch by epoch, returns metric dicts, evaluates on held-out scenes and
writes a self-describing checkpoint. It never talks to MLflow.
"""

from __future__ import annotations

import random
from dataclasses import replace

import numpy as np
import ray
import torch

from ela.models.clip.contrastive import retrieval_metrics, zero_shot_accuracy
from ela.models.clip.model import ClipConfig, create_clip, encode_texts, save_checkpoint
from ela.models.clip.train import ClipTrainer, TrainConfig, steps_per_epoch
from ela.sim.world.captions import category_prompt
from ela.sim.world.objects import CATEGORIES
from ela.workers.clip.data import PairDataConfig, load_split
from ela.workers.clip.probes import colour_probe, linear_probes
from ela.workers.clip.step_probe import StepProbeConfig, step_probe
from ela.workers.features import clip_image_features


class Learner:
    """Contrastive pretraining of one CLIP model on the rendered pairs of ``data``."""

    def __init__(self, clip: ClipConfig, train: TrainConfig, data: PairDataConfig, home: str | None = None):
        if train.device:
            clip = replace(clip, device=train.device)
        if not train.threads:  # a Ray actor trains on the CPUs it was given (Ray sets no torch threads)
            train = replace(train, threads=_assigned_cpus())
        self.clip_cfg, self.train_cfg, self.data_cfg = clip, train, data
        # the initial weights from the config's seed: a process's own torch seed is random (and a Ray
        # worker may have drawn from it before), so an unseeded init gave a different model every run
        torch.manual_seed(train.seed)
        self.model, _, self.tokenizer = create_clip(clip)
        self.images, meta = load_split(data, "train", home)
        self.meta = meta  # the final report's gripper and crop probes fit on these pairs
        # every phrasing of every pair, tokenized once; ids name identical captions (shared targets)
        texts = sorted({c for m in meta for c in m["captions"]})
        index = {t: i for i, t in enumerate(texts)}
        self.tokens = self.tokenizer(texts)
        self.caption_ids = [[index[c] for c in m["captions"]] for m in meta]
        self.home = home
        total = steps_per_epoch(len(self.images), train.batch_size) * train.epochs
        # the token embedding trains the caption vocabulary's rows only: the same weights, faster
        self.trainer = ClipTrainer(self.model, train, total_steps=total, vocabulary=self.tokens)

    def n_pairs(self) -> int:
        """Training pairs held in memory."""
        return len(self.images)

    def fit_epoch(self, epoch: int) -> dict:
        """One pass over the pairs, each with one of its captions drawn with ``seed + epoch``."""
        rng = random.Random(self.train_cfg.seed * 1000 + epoch)
        ids = np.array([rng.choice(options) for options in self.caption_ids])
        return {**self.trainer.fit_epoch(self.images, self.tokens[ids], ids, epoch), "epoch": epoch}

    def evaluate(self, max_candidates: int = 100, probe: StepProbeConfig | None = None) -> dict:
        """Recall@1/@5 image->text and text->image among ``max_candidates`` held-out scenes (their
        canonical captions), zero-shot category and colour accuracy on held-out object crops; with
        ``probe`` (the final report) also the gripper and CLIP-RT step probes (see probe_clip)."""
        if probe is None:
            return evaluate_clip(self.model, self.tokenizer, self.data_cfg, self.home, max_candidates)
        train = (self.images, self.meta)
        return probe_clip(self.model, self.tokenizer, self.data_cfg, self.home, probe, max_candidates, train)

    def save(self, path: str, meta: dict | None = None) -> str:
        """Write the checkpoint (weights + configs) to ``path``; returns it."""
        return str(save_checkpoint(self.model, self.clip_cfg, path, meta))


@torch.no_grad()
def evaluate_clip(
    model, tokenizer, data: PairDataConfig, home: str | None = None, max_candidates: int = 100
) -> dict:
    """The held-out figures of ``model`` on the eval split of ``data`` (see Learner.evaluate).

    Returns ``i2t_r1``, ``i2t_r5``, ``t2i_r1``, ``t2i_r5`` (fractions, chance 1/N and 5/N),
    ``i2t_mean_rank`` and ``t2i_mean_rank`` (1-based, chance (N + 1) / 2),
    ``n_candidates``, ``zero_shot_acc`` over all sim categories and ``zero_shot_chance``, and
    ``color_acc`` / ``color_chance`` over all sim colours (absent for pairs without ``meta["color"]``).
    """
    model.eval()
    images, meta = load_split(data, "eval", home)
    scenes = [i for i, m in enumerate(meta) if m["kind"] == "scene"][:max_candidates]
    image_emb = clip_image_features(model, images[scenes], 128)["global"]
    text_emb = encode_texts(model, tokenizer, [meta[i]["canonical"] for i in scenes])
    out = {**retrieval_metrics(image_emb, text_emb), "n_candidates": len(scenes)}
    crops = [i for i, m in enumerate(meta) if m["kind"] == "crop"]
    if crops:
        categories = sorted(CATEGORIES)
        class_emb = encode_texts(model, tokenizer, [category_prompt(c) for c in categories])
        labels = np.array([categories.index(meta[i]["category"]) for i in crops])
        crop_emb = clip_image_features(model, images[crops], 128)["global"]
        out["zero_shot_acc"] = zero_shot_accuracy(crop_emb, class_emb, labels)
        out["zero_shot_chance"] = 1.0 / len(categories)
        out["n_crops"] = len(crops)
        out |= colour_probe(model, tokenizer, crop_emb, [meta[i] for i in crops])
    return out


@torch.no_grad()
def probe_clip(
    model,
    tokenizer,
    data: PairDataConfig,
    home: str | None = None,
    steps: StepProbeConfig | None = None,
    max_candidates: int = 100,
    train: tuple[np.ndarray, list[dict]] | None = None,
) -> dict:
    """The full report of ``model``: evaluate_clip's figures, the gripper and crop probes (fitted on
    the train split's scenes and crops of ``data``, ``train`` when the caller holds it already, scored
    on the eval split's) and, with ``steps``, the CLIP-RT step probe. A probe whose labels are missing
    leaves its keys out.
    """
    out = evaluate_clip(model, tokenizer, data, home, max_candidates)
    train_images, train_meta = train if train is not None else load_split(data, "train", home)
    eval_images, eval_meta = load_split(data, "eval", home)
    out |= linear_probes(model, train_images, train_meta, eval_images, eval_meta, seed=data.seed)
    if steps is not None:
        out |= step_probe(model, steps, home)
    return out


def _assigned_cpus() -> int:
    """The CPUs Ray gave this worker (0 outside Ray: leave torch's default)."""
    if not ray.is_initialized():
        return 0
    return int(ray.get_runtime_context().get_assigned_resources().get("CPU", 0))


LearnerActor = ray.remote(num_cpus=1)(Learner)
