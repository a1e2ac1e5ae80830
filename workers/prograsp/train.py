"""Training PROGrasp's VG, Q-gen and A-int on IM-Dial(-sim) (§4.3, eqs. 4.2-4.4), and the CLIP
features they read.

:func:`encode_split` turns a split into one features file: for each record the region proposals
(the class-agnostic boxes of every object in the scene graph: the sim has no object detector), the
CLIP global token of the image and of each proposal's crop, and the crop's pooled patch tokens.
:func:`train_module` trains one module from the train split and its features and writes a
self-describing checkpoint. ``train_module_task`` is its Ray task.
"""

from __future__ import annotations

import random
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import ray
import torch

from ela.models.clip.model import encode_texts, image_size_of, load_clip
from ela.models.dialog import DialogModel, DialogModelConfig
from ela.models.metrics import iou
from ela.models.prograsp.modules import (
    COLOUR,
    GEOMETRY,
    GroundingConfig,
    GroundingScorer,
    box_geometry,
    colour_descriptor,
    crop_boxes,
    dialog_ids,
    dialog_loss,
    grounding_loss,
    match_features,
    pad,
    pool_patches,
    region_tokens,
    target_ids,
    turn_ids,
    utterance_match,
)
from ela.models.text import WordTokenizer
from ela.platform.checks import above, at_least
from ela.platform.imdial import IMDialRecord, read_split
from ela.workers.features import clip_image_features

MODULES = ("vg", "qgen", "aint")


@dataclass
class ModuleTrainConfig:
    """How the three modules train; laptop defaults (minutes on two cores)."""

    vg_epochs: int = at_least(1, default=30)  # passes over the (record, dialog prefix) pairs of eq. 4.2
    vg_hidden: int = at_least(1, default=128)  # width of VG's scorer
    vg_match: bool = True  # VG reads each utterance's CLIP match to every proposal (utterance_match)
    # passes over the rounds for Q-gen (eq. 4.3) and A-int (eq. 4.4)
    dialog_epochs: int = at_least(1, default=12)
    counterfactual: bool = True  # A-int also learns how the sim user answers q_n when r* is another candidate
    # Q-gen also learns this many simulated questions per train-scene proposal
    qgen_questions: int = at_least(0, default=2)
    aint_match: bool = True  # A-int reads how well q_n's CLIP text fits each proposal (match_features)
    d_model: int = at_least(1, default=96)  # hidden size of Q-gen's and A-int's encoder-decoder
    n_heads: int = at_least(1, default=4)  # attention heads
    enc_layers: int = at_least(1, default=2)  # encoder blocks
    dec_layers: int = at_least(1, default=1)  # decoder blocks
    batch_size: int = at_least(1, default=32)  # examples per step
    lr: float = above(0, default=2e-3)  # AdamW learning rate
    weight_decay: float = at_least(0, default=0.01)  # AdamW weight decay
    seed: int = at_least(0, default=0)  # initialization and batch order
    # torch threads in the training process, and the CPUs its Ray task asks for
    threads: int = at_least(1, default=1)


@dataclass
class ProposalConfig:
    """How proposals are cut and encoded."""

    # crop patch tokens pooled to a side x side grid for Q-gen and A-int
    patch_side: int = at_least(1, default=4)
    crop_margin: float = at_least(0, default=0.1)  # crops grow by this fraction of the box side on each side
    batch: int = at_least(1, default=64)  # crops per CLIP forward pass


def _load_image(split_path: Path, record: IMDialRecord) -> np.ndarray:
    from PIL import Image

    path = split_path.parent / record.image
    if not path.is_file():
        raise FileNotFoundError(f"{split_path}: record {record.id!r} names image {record.image!r}, missing")
    return np.asarray(Image.open(path).convert("RGB"))


def proposals_of(meta: dict) -> tuple[list[tuple], list[int]]:
    """(boxes in pixels, object ids) of every object with a box in a scene's graph."""
    objs = [o for o in meta["graph"]["objects"] if o.get("box")]
    return [tuple(float(v) for v in o["box"]) for o in objs], [int(o["id"]) for o in objs]


def proposal_features(
    clip_model, image: np.ndarray, boxes: list[tuple], cfg: ProposalConfig | None = None
) -> dict:
    """The features of one image's proposals that the modules read: {"boxes" [N, 4] px, "image" [D],
    "crops" [N, D], "patches" [N, side², D], "geometry" [N, 8], "colour" [N, 30]} (float32 tensors)
    from ``image`` [H, W, 3] uint8 and its proposal ``boxes`` (pixels). The online episode calls it
    for a freshly rendered image."""
    from PIL import Image

    cfg = cfg or ProposalConfig()
    side = image_size_of(clip_model)
    crops = np.stack([np.asarray(Image.fromarray(c).resize((side, side), Image.BILINEAR))
                      for c in crop_boxes(image, boxes, cfg.crop_margin)])  # fmt: skip
    enc = clip_image_features(clip_model, crops, cfg.batch, patches=True)
    return {
        "boxes": torch.tensor(boxes, dtype=torch.float32),
        "image": torch.from_numpy(clip_image_features(clip_model, image[None])["global"][0]),
        "crops": torch.from_numpy(enc["global"]),
        "patches": torch.from_numpy(pool_patches(enc["patch"], cfg.patch_side)),
        "geometry": torch.from_numpy(box_geometry(boxes, image.shape[1])),
        "colour": torch.from_numpy(np.stack([colour_descriptor(image, b) for b in boxes])),
    }


def encode_split(split_path: str | Path, clip_path: str, out_path: str | Path,
                 cfg: ProposalConfig | None = None) -> dict:  # fmt: skip
    """Write the features file of one split (see the module docstring); returns {"records", "crops"}.

    The file maps record id → {"boxes" [N, 4] px, "object_ids" [N], "image" [D], "crops" [N, D],
    "patches" [N, side², D], "geometry" [N, 8], "colour" [N, 30]} (float32 tensors), written to a
    temporary name first.
    """
    from ela.sim.prograsp.imdial_sim import read_scenes

    cfg = cfg or ProposalConfig()
    split_path, out_path = Path(split_path), Path(out_path)
    _, records = read_split(split_path)
    scenes = read_scenes(split_path)
    model, _, _, _ = load_clip(clip_path)
    out, n_crops = {}, 0
    for record in records:
        boxes, ids = proposals_of(scenes[record.id])
        out[record.id] = proposal_features(model, _load_image(split_path, record), boxes, cfg)
        out[record.id]["object_ids"] = torch.tensor(ids, dtype=torch.long)
        n_crops += len(boxes)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".tmp")
    torch.save(out, tmp)
    tmp.replace(out_path)
    return {"records": len(out), "crops": n_crops}


def load_features(path: str | Path) -> dict[str, dict[str, torch.Tensor]]:
    """A features file of :func:`encode_split`, loaded with ``weights_only=True``."""
    return torch.load(path, map_location="cpu", weights_only=True)


def match_box(feat: dict, box) -> int:
    """The index of the proposal that overlaps ``box`` most (labels and proposals share boxes)."""
    return int(np.argmax(np.asarray(iou(feat["boxes"].numpy(), np.asarray(box, dtype=np.float64)))))


def colour_of(feat: dict) -> torch.Tensor:
    """``feat["colour"]`` [N, 30]; zeros with a warning for features built before the colour
    descriptor existed (build them with :func:`proposal_features` to keep colour grounding)."""
    if "colour" in feat:
        return feat["colour"]
    warnings.warn("proposal features without 'colour': using zeros; build them with proposal_features()",
                  stacklevel=2)  # fmt: skip
    return torch.zeros(feat["boxes"].shape[0], COLOUR)


def proposal_tokens(feat: dict, index: int, match: np.ndarray | None = None) -> torch.Tensor:
    """The ``[4 + P, D]`` DialogModel regions of proposal ``index`` (see region_tokens); with
    ``match`` (the image's ``[N, MATCH]`` :func:`match_features` for one question) ``[5 + P, D]``."""
    parts = (feat["image"], feat["crops"][index], feat["geometry"][index], colour_of(feat)[index],
             feat["patches"][index])  # fmt: skip
    row = None if match is None else match[index]
    return torch.from_numpy(region_tokens(*(p.numpy() for p in parts), match=row))


def question_match(feat: dict, question_text: np.ndarray) -> np.ndarray:
    """A-int's ``[N, MATCH]`` match features of one question's CLIP text embedding over ``feat``'s
    proposals."""
    return match_features(feat["crops"].numpy(), question_text)


def dialog_texts(records: list[IMDialRecord]) -> list[str]:
    return [
        t for r in records for t in [r.instruction, *(x for q in r.rounds for x in (q.question, q.answer))]
    ]


# ------------------------------------------------------------------------------------- training


def _batches(n: int, size: int, rng: random.Random):
    order = list(range(n))
    rng.shuffle(order)
    for i in range(0, n, size):
        yield order[i : i + size]


def _optimizer(model: torch.nn.Module, cfg: ModuleTrainConfig) -> torch.optim.Optimizer:
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


def train_vg(cfg: ModuleTrainConfig, records, feats, tokenizer, clip_path: str) -> tuple[dict, dict]:
    """Eq. 4.2 over every (record, dialog prefix D≤n, R_n); returns (checkpoint, metrics), the metrics
    with ``history``: one ``{"epoch" (1-based), "loss" (the epoch's mean)}`` per epoch."""
    clip_model, _, clip_tok, _ = load_clip(clip_path)
    gcfg = GroundingConfig(next(iter(feats.values()))["crops"].shape[1], len(tokenizer), cfg.vg_hidden,
                           utterance_match=cfg.vg_match)  # fmt: skip
    utterances = sorted(set(dialog_texts(records)))
    embedded = dict(zip(utterances, encode_texts(clip_model, clip_tok, utterances), strict=True))
    # VG's dialog text is the mean of its utterances' CLIP embeddings: one utterance fits CLIP's short
    # context where the whole dialog would not
    examples = []  # (record id, words, turns, clip text [D], target indices, match [N, max_turns] | None)
    for r in records:
        feat = feats[r.id]
        dialog = [r.instruction]
        labels = r.region_labels or [r.candidates]
        for n, boxes in enumerate(labels):
            if n:
                dialog += [r.rounds[n - 1].question, r.rounds[n - 1].answer]
            words, turns = turn_ids(tokenizer, dialog)
            texts = np.stack([embedded[u] for u in dialog])
            match = utterance_match(feat["crops"].numpy(), texts, gcfg.max_turns) if cfg.vg_match else None
            examples.append((r.id, words, turns, texts.mean(axis=0),
                             sorted({match_box(feat, b) for b in boxes}), match))  # fmt: skip
    model = GroundingScorer(gcfg)
    opt, rng, losses, history = _optimizer(model, cfg), random.Random(cfg.seed), [], []
    for epoch in range(cfg.vg_epochs):
        model.train()
        first = len(losses)
        for idx in _batches(len(examples), cfg.batch_size, rng):
            batch = [examples[i] for i in idx]
            logits, mask, targets = _vg_batch(model, batch, feats)
            loss = grounding_loss(logits, mask, targets)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        history.append({"epoch": epoch + 1, "loss": float(np.mean(losses[first:]))})
    model.eval()
    return model.checkpoint(tokenizer), {
        "examples": len(examples),
        "final_loss": float(np.mean(losses[-10:])),
        "history": history,
    }


def _vg_batch(model: GroundingScorer, batch: list, feats: dict):
    n = max(feats[b[0]]["crops"].shape[0] for b in batch)
    d = next(iter(feats.values()))["crops"].shape[1]
    crops, geo = torch.zeros(len(batch), n, d), torch.zeros(len(batch), n, GEOMETRY)
    colour = torch.zeros(len(batch), n, COLOUR)
    mask = torch.zeros(len(batch), n, dtype=torch.bool)
    targets = torch.zeros(len(batch), n)
    match = torch.zeros(len(batch), n, model.cfg.max_turns) if model.cfg.utterance_match else None
    for i, (rid, _, _, _, want, rows) in enumerate(batch):
        k = feats[rid]["crops"].shape[0]
        crops[i, :k], geo[i, :k], mask[i, :k] = feats[rid]["crops"], feats[rid]["geometry"], True
        colour[i, :k] = feats[rid]["colour"]
        targets[i, want] = 1.0
        if match is not None:
            match[i, :k] = torch.from_numpy(rows)
    text = torch.from_numpy(np.stack([b[3] for b in batch]))
    words, turns = pad([b[1] for b in batch]), pad([b[2] for b in batch])
    logits = model(crops, geo, colour, text, words, turns, match)
    return logits, mask, targets


def counterfactual_rounds(records, feats, scenes: dict, seed: int = 0) -> list[tuple[str, int, str, str]]:
    """(record id, proposal index r, q_n, a) for every train round and every candidate r other than
    the target: a the simulated user's answer to q_n had it wanted r (eq. 4.4 with r as r*).

    IM-Dial's A-int only ever sees r* beside a yes-or-no that depends on r*; in the sim the same
    question can be answered by a user who wants another candidate, which teaches A-int the contrast
    that pragmatic inference relies on (how the answer changes with r)."""
    from ela.sim.prograsp.sim_user import SimUser

    out = []
    for r in records:
        feat, graph = feats[r.id], scenes[r.id]["graph"]
        target = match_box(feat, r.target)
        others = sorted({match_box(feat, c) for c in r.candidates} - {target})
        for n, qa in enumerate(r.rounds):
            for k in others:
                obj = int(feat["object_ids"][k])
                user = SimUser(obj, graph, random.Random(f"{seed}:{r.id}:{n}:{obj}"))
                out.append((r.id, k, qa.question, user.answer(qa.question)))
    return out


def simulated_questions(records, feats, scenes: dict, per_object: int, seed: int = 0) -> list[tuple]:
    """(record id, proposal index r, history [ℓ], q) for ``per_object`` questions of IM-Dial-sim's
    simulated questioner about every proposal r of each train scene (eq. 4.3 at round 1).

    A dialog asks about one or two of its candidates, so the train split names most categories a
    handful of times; Q-gen then learns a language prior ("do you mean the pen?") rather than to
    describe the region it is given, and the user cannot tell what it asks about. The questioner
    that wrote the dialogs can ask about any object of the scene."""
    from ela.sim.prograsp.intentions import load_intentions
    from ela.sim.prograsp.sim_user import SimQuestioner

    table, out = load_intentions(), []
    for r in records:
        feat, meta = feats[r.id], scenes[r.id]
        verb = table.get(meta["intention"]).verb if meta.get("intention") else None
        for k, obj in enumerate(int(i) for i in feat["object_ids"]):
            for n in range(per_object):
                rng = random.Random(f"{seed}:{r.id}:{obj}:{n}")
                question, _ = SimQuestioner(meta["graph"], rng, verb).ask([obj])
                out.append((r.id, k, [r.instruction], question))
    return out


def dialog_examples(role: str, records, feats, tokenizer, extra: list | None = None) -> list[tuple]:
    """(record id, proposal index, context ids, target ids, question) of eq. 4.3 (``qgen``: the
    history and the asked region r_n^q → q_n, plus the ``extra`` (record id, r, history, q) of
    :func:`simulated_questions`; question None) or eq. 4.4 (``aint``: the target r* and q_n → a_n,
    plus the ``extra`` (record id, r, q, a) rounds of :func:`counterfactual_rounds`; question q_n,
    the text A-int reads)."""
    if role == "qgen":
        out = [
            (rid, k, dialog_ids(tokenizer, h), target_ids(tokenizer, q), None) for rid, k, h, q in extra or ()
        ]
    else:
        out = [
            (rid, k, dialog_ids(tokenizer, [q]), target_ids(tokenizer, a), q) for rid, k, q, a in extra or ()
        ]
    for r in records:
        feat, history = feats[r.id], [r.instruction]
        for qa in r.rounds:
            if role == "qgen" and qa.region is not None:
                out.append((r.id, match_box(feat, qa.region), dialog_ids(tokenizer, history),
                            target_ids(tokenizer, qa.question), None))  # fmt: skip
            elif role == "aint":
                out.append((r.id, match_box(feat, r.target), dialog_ids(tokenizer, [qa.question]),
                            target_ids(tokenizer, qa.answer), qa.question))  # fmt: skip
            history += [qa.question, qa.answer]
    return out


def train_dialog(
    cfg: ModuleTrainConfig, role: str, records, feats, tokenizer, extra=None, question_text=None
) -> tuple[dict, dict]:
    """Q-gen (eq. 4.3) or A-int (eq. 4.4) on the train rounds; returns (checkpoint, metrics), the
    metrics with a per-epoch ``history`` as :func:`train_vg`'s.

    ``question_text`` (A-int only) maps each question to its CLIP text embedding [D]; with it A-int
    reads the match token of every (proposal, question) pair and its checkpoint says so."""
    examples = dialog_examples(role, records, feats, tokenizer, extra)
    if not examples:
        raise ValueError(f"train {role}: the train split has no question/answer rounds to learn from")
    match = question_text is not None and role == "aint"
    tokens = {}
    for rid, k, _, _, q in examples:
        key = (rid, k, q if match else None)
        if key not in tokens:
            rows = question_match(feats[rid], question_text[q]) if match else None
            tokens[key] = proposal_tokens(feats[rid], k, rows)
    dim = next(iter(tokens.values())).shape[-1]
    mcfg = DialogModelConfig(len(tokenizer), dim, cfg.d_model, cfg.n_heads, cfg.enc_layers, cfg.dec_layers)
    model = DialogModel(mcfg)
    opt, rng, losses, history = _optimizer(model, cfg), random.Random(cfg.seed), [], []
    for epoch in range(cfg.dialog_epochs):
        model.train()
        first = len(losses)
        for idx in _batches(len(examples), cfg.batch_size, rng):
            batch = [examples[i] for i in idx]
            regions = torch.stack([tokens[(b[0], b[1], b[4] if match else None)] for b in batch])
            loss = dialog_loss(model, regions, [b[2] for b in batch], [b[3] for b in batch])
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        history.append({"epoch": epoch + 1, "loss": float(np.mean(losses[first:]))})
    model.eval()
    metrics = {"examples": len(examples), "final_loss": float(np.mean(losses[-10:])), "history": history}
    return model.checkpoint(tokenizer, role=role, match=match), metrics


def train_module(module: str, cfg: ModuleTrainConfig, train_split: str, features: str, clip_path: str,
                 out_path: str) -> dict:  # fmt: skip
    """Train ``module`` (vg, qgen or aint) on ``train_split`` with its ``features`` file and write the
    checkpoint to ``out_path`` (temporary name, then rename); returns its metrics and seconds."""
    if module not in MODULES:
        raise ValueError(f"train_module: module {module!r} is not one of {MODULES}")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    start = time.perf_counter()
    _, records = read_split(train_split)
    feats = load_features(features)
    from ela.sim.prograsp.imdial_sim import read_scenes

    extra = None
    if module == "aint" and cfg.counterfactual:
        extra = counterfactual_rounds(records, feats, read_scenes(train_split), cfg.seed)
    if module == "qgen" and cfg.qgen_questions > 0:
        extra = simulated_questions(records, feats, read_scenes(train_split), cfg.qgen_questions, cfg.seed)
    tokenizer = WordTokenizer.build(dialog_texts(records) + [text for *_, text in extra or ()])
    question_text = None
    if module == "aint" and cfg.aint_match:
        clip_model, _, clip_tok, _ = load_clip(clip_path)
        questions = sorted({qa.question for r in records for qa in r.rounds})
        question_text = dict(zip(questions, encode_texts(clip_model, clip_tok, questions), strict=True))
    if module == "vg":
        ckpt, metrics = train_vg(cfg, records, feats, tokenizer, clip_path)
    else:
        ckpt, metrics = train_dialog(cfg, module, records, feats, tokenizer, extra, question_text)
    ckpt.save(out_path)  # models/checkpoint.py: temporary name, fsync, rename
    return {**metrics, "vocab": len(tokenizer), "seconds": time.perf_counter() - start}


train_module_task = ray.remote(num_cpus=1, max_retries=1)(train_module)
encode_split_task = ray.remote(num_cpus=1, max_retries=1)(encode_split)
