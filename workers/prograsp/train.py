"""Training PROGrasp's VG, Q-gen and A-int on IM-Dial(-sim) (§4.3, eqs. 4.2-4.4) from the proposal
features of workers/prograsp/features.py.

:func:`train_module` trains one module from the train split, its practice dialogs
(sim/prograsp/practice.py) and its features, and writes a self-describing checkpoint;
``train_module_task`` is its Ray task. The discriminative A-int trains in workers/prograsp/interpret.py.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass, field

import numpy as np
import ray
import torch

from ela.models.clip.model import encode_texts, load_clip
from ela.models.dialog import DialogModel, DialogModelConfig
from ela.models.prograsp.modules import (
    COLOUR,
    GEOMETRY,
    GroundingConfig,
    GroundingScorer,
    dialog_ids,
    dialog_loss,
    grounding_loss,
    pad,
    target_ids,
    turn_ids,
    utterance_match,
)
from ela.models.text import WordTokenizer
from ela.platform.checks import above, at_least, probability
from ela.platform.imdial import IMDialRecord, read_split
from ela.platform.progress import EpochProgress, epochs_reported_to, report_epoch
from ela.sim.prograsp.practice import PracticeConfig, practice_records
from ela.workers.prograsp.features import load_features, match_box, proposal_tokens, question_match

MODULES = ("vg", "qgen", "aint")


@dataclass
class ModuleTrainConfig:
    """How the three modules train; laptop defaults (minutes on two cores)."""

    vg_epochs: int = at_least(1, default=30)  # passes over the (record, dialog prefix) pairs of eq. 4.2
    vg_hidden: int = at_least(1, default=128)  # width of VG's scorer
    vg_match: bool = True  # VG reads each utterance's CLIP match to every proposal (utterance_match)
    # VG sums the instruction's reference and every round's reading (models/prograsp/interpret.py's
    # RoundGrounding: a VG that interprets each answer as A-int does); False: the literal bag-of-words
    # GroundingScorer of models/prograsp/modules.py
    vg_rounds: bool = False
    # passes over the rounds for Q-gen (eq. 4.3) and A-int (eq. 4.4)
    dialog_epochs: int = at_least(1, default=12)
    counterfactual: bool = True  # A-int also learns how the sim user answers q_n when r* is another candidate
    # A-int scores P(r | I, q, a) with models/prograsp/interpret.py (False: the paper's answer likelihood)
    aint_discriminative: bool = True
    aint_epochs: int = at_least(1, default=12)  # passes over the (question, proposal) examples
    aint_holdout: float = probability(default=0.1)  # share of train scenes held out to choose the epoch
    # the discriminative A-int also reads its CLIP's zero-shot belief in the categories an utterance names
    aint_belief: bool = True
    # practice dialogs drawn from the evaluation's process (sim/prograsp/practice.py) that VG and the
    # discriminative A-int also learn from, and Q-gen from their rounds whose question picks its object
    # out (their rounds is T: the job sets it from pragmatic.rounds)
    practice: PracticeConfig = field(default_factory=PracticeConfig)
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
        report_epoch(history[-1], cfg.vg_epochs)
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


def simulated_questions(records, feats, scenes: dict, per_object: int, seed: int = 0,
                        perceivable: float = 0.0) -> list[tuple]:  # fmt: skip
    """(record id, proposal index r, history [ℓ], q) for ``per_object`` questions of IM-Dial-sim's
    simulated questioner about every proposal r of each train scene (eq. 4.3 at round 1), a colour or
    a position preferred with chance ``perceivable`` (sim_user.describe).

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
                question, _ = SimQuestioner(meta["graph"], rng, verb, perceivable).ask([obj])
                out.append((r.id, k, [r.instruction], question))
    return out


def practice_split(records, scenes: dict, cfg: PracticeConfig, seed: int = 0) -> list[IMDialRecord]:
    """The practice dialogs (sim/prograsp/practice.py) of every train record, ``cfg.dialogs`` each; their
    vague questions name only seen categories (test-unseen's stay out of training)."""
    from ela.sim.prograsp.intentions import load_intentions

    table, out = load_intentions(), []
    seen = table.seen_categories()
    for r in records:
        meta = scenes[r.id]
        verb = table.get(meta["intention"]).verb if meta.get("intention") else None
        out += practice_records(r, meta, cfg, verb, seed, seen)
    return out


def resolved_rounds(records, feats: dict, scenes: dict) -> list[tuple]:
    """Q-gen's (record id, proposal index r, history, q) of every round of ``records`` whose question
    picks out the object it asks about, and only it, in the scene graph (``scenes``, by record id)."""
    from ela.sim.prograsp.sim_user import parse_mention, resolve

    out = []
    for r in records:
        history, graph, feat = [r.instruction], scenes[r.id]["graph"], feats[r.id]
        for qa in r.rounds:
            k = match_box(feat, qa.region)
            if [o["id"] for o in resolve(parse_mention(qa.question), graph)] == [int(feat["object_ids"][k])]:
                out.append((r.id, k, list(history), qa.question))
            history += [qa.question, qa.answer]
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
        report_epoch(history[-1], cfg.dialog_epochs)
    model.eval()
    metrics = {"examples": len(examples), "final_loss": float(np.mean(losses[-10:])), "history": history}
    return model.checkpoint(tokenizer, role=role, match=match), metrics


def train_module(module: str, cfg: ModuleTrainConfig, train_split: str, features: str, clip_path: str,
                 out_path: str, hub: str | None = None, run_id: str = "",
                 name: str = "") -> dict:  # fmt: skip
    """Train ``module`` (vg, qgen or aint) on ``train_split`` with its ``features`` file and write the
    checkpoint to ``out_path`` (temporary name, then rename); returns its metrics and seconds. With the
    driver's bus ``hub``, each epoch goes to ``ela/<run_id>/learner/<name>/progress``."""
    name = name or module
    progress = EpochProgress(f"train {name}", 1, hub, run_id, "learner", name.replace("/", "-"))
    try:
        with epochs_reported_to(progress):
            return _train_module(module, cfg, train_split, features, clip_path, out_path)
    finally:
        progress.close()


def _train_module(module: str, cfg: ModuleTrainConfig, train_split: str, features: str, clip_path: str,
                  out_path: str) -> dict:  # fmt: skip
    if module not in MODULES:
        raise ValueError(f"train_module: module {module!r} is not one of {MODULES}")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    start = time.perf_counter()
    _, records = read_split(train_split)
    feats = load_features(features)
    from ela.sim.prograsp.imdial_sim import read_scenes

    scenes = read_scenes(train_split)
    practice = practice_split(records, scenes, cfg.practice, cfg.seed)
    if (module == "aint" and cfg.aint_discriminative) or (module == "vg" and cfg.vg_rounds):
        from ela.workers.prograsp.interpret import train_answer_scorer, train_round_grounding

        if module == "vg":
            ckpt, metrics = train_round_grounding(cfg, records + practice, feats, clip_path)
        else:
            ckpt, metrics = train_answer_scorer(cfg, records + practice, feats, scenes, clip_path)
        ckpt.save(out_path)
        return {**metrics, "vocab": len(ckpt.vocabulary), "seconds": time.perf_counter() - start}
    extra = None
    if module == "aint" and cfg.counterfactual:
        extra = counterfactual_rounds(records, feats, scenes, cfg.seed)
    if module == "qgen":
        extra = resolved_rounds(practice, feats, scenes)
        if cfg.qgen_questions > 0:
            extra += simulated_questions(records, feats, scenes, cfg.qgen_questions, cfg.seed,
                                         cfg.practice.perceivable)  # fmt: skip
    tokenizer = WordTokenizer.build(dialog_texts(records + practice) + [text for *_, text in extra or ()])
    question_text = None
    if module == "aint" and cfg.aint_match:
        clip_model, _, clip_tok, _ = load_clip(clip_path)
        questions = sorted({qa.question for r in records for qa in r.rounds})
        question_text = dict(zip(questions, encode_texts(clip_model, clip_tok, questions), strict=True))
    if module == "vg":
        ckpt, metrics = train_vg(cfg, records + practice, feats, tokenizer, clip_path)
    else:
        ckpt, metrics = train_dialog(cfg, module, records, feats, tokenizer, extra, question_text)
    ckpt.save(out_path)  # models/checkpoint.py: temporary name, fsync, rename
    return {**metrics, "vocab": len(tokenizer), "seconds": time.perf_counter() - start}


train_module_task = ray.remote(num_cpus=1, max_retries=1)(train_module)
