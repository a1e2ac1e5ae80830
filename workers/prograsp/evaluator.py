"""PROGrasp's offline target discovery (§4.5.1): the trained modules in Algorithm 1 against the
simulated user, one shard of records at a time, with results in the run store.

For each record :class:`PrograspEvaluator` runs :func:`ela.models.prograsp.pragmatic.pragmatic_dialog` once
for T rounds and keeps, per round, the accumulated candidates R and both modules' log-probabilities
over them. The dialog does not depend on λ (the asked candidate, the question and the answer never
read r̂), and the first T' rounds of a T-round dialog are the T'-round dialog, so every method of
Table 4.1 (PROGrasp λ = 0.9, LiteralGrasp λ = 0, A-int-only λ = 1, Random) and the whole λ × T grid
of Fig. 4.5 are read off these rounds afterwards. SilentGrasp (VG on ℓ alone), a seeded random
proposal (the reference baseline: any box of the image, nothing read) and, where the split has
dialogs, SilentGrasp with the ground-truth dialog history (GDH) are kept too.

:func:`grounding_check` is the offline check that runs before: each module on the gold rounds of a
split with dialogs (val) beside chance, VG's top-1 proposal against the target and A-int's pick of
the target among the record's candidates.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import ray
import torch

from ela.models.checkpoint import load_checkpoint
from ela.models.clip.model import encode_texts, load_clip
from ela.models.decoding import SamplingConfig, ngrams, sample
from ela.models.dialog import DialogModel
from ela.models.prograsp.interpret import AnswerScorer, RoundGrounding
from ela.models.prograsp.modules import (
    GroundingScorer,
    answer_log_likelihood,
    dialog_ids,
    masked_log_softmax,
    pad,
    target_ids,
    turn_ids,
    utterance_match,
)
from ela.models.prograsp.pragmatic import GroundingFns, pragmatic_dialog, silent_grasp
from ela.platform.checks import at_least, probability
from ela.platform.imdial import read_split
from ela.platform.store import RunStore
from ela.sim.prograsp.imdial_sim import read_scenes
from ela.sim.prograsp.sim_user import SimUser
from ela.workers.prograsp.features import (
    colour_of,
    load_features,
    match_box,
    proposal_tokens,
    question_match,
)
from ela.workers.prograsp.interpret import AnswerReader, CategoryBelief
from ela.workers.prograsp.speaker import Speaker

FALLBACK_QUESTION = "which one do you want?"  # what the robot asks when Q-gen's sample is empty


@dataclass
class EvalConfig:
    """How the modules act in Algorithm 1."""

    rounds: int = at_least(1, default=3)  # T, the most dialog rounds evaluated (every T' <= T comes for free)
    # VG proposes the proposals with P_V(r | I, D) at least this
    propose_threshold: float = probability(default=0.15)
    # ... at most this many of them (and always the most likely one)
    propose_top_k: int = at_least(1, default=3)
    sampling: SamplingConfig = field(default_factory=lambda: SamplingConfig(max_len=16))  # Q-gen decoding
    # Q-gen samples per question; the speaker asks the one it expects to be understood (1: the paper's
    # single sample, and always with the paper's generative A-int, which has no listener;
    # workers/prograsp/speaker.py)
    question_samples: int = at_least(1, default=32)
    # the speaker's weight on its CLIP's belief in the categories a question names
    belief_weight: float = at_least(0.0, default=1.0)
    # seeds the asked candidate, Q-gen's sampling, the user's wording and Random
    seed: int = at_least(0, default=0)


class PrograspModules:
    """VG, Q-gen and A-int loaded from their checkpoints, as the callables Algorithm 1 takes."""

    def __init__(self, clip_path: str, vg_path: str, qgen_path: str, aint_path: str, cfg: EvalConfig):
        self.cfg = cfg
        self.clip, _, self.clip_tok, _ = load_clip(clip_path)
        self._text: dict[str, np.ndarray] = {}  # utterance -> CLIP text embedding, shared by the modules
        vg_kind = load_checkpoint(vg_path).kind
        vg_cls = RoundGrounding if vg_kind == RoundGrounding.kind else GroundingScorer
        self.vg, self.vg_tok, _ = vg_cls.from_checkpoint(vg_path)
        self.belief = CategoryBelief(self.text_embeddings, self.clip.logit_scale.exp().item())
        self.vg_reader = None  # the VG that reads each round (models/prograsp/interpret.py)
        if vg_cls is RoundGrounding:
            self.vg_reader = AnswerReader(self.vg_tok, self._text, self.belief if self.vg.cfg.truth else None)
        self.qgen, self.q_tok, _ = DialogModel.from_checkpoint(qgen_path)
        self.reader = None  # the discriminative A-int's inputs (models/prograsp/interpret.py)
        if load_checkpoint(aint_path).kind == AnswerScorer.kind:
            self.aint, self.a_tok, aint_ckpt = AnswerScorer.from_checkpoint(aint_path)
            self.reader = AnswerReader(self.a_tok, self._text, self.belief if self.aint.cfg.truth else None)
        else:  # the paper's A-int: the likelihood of the answer's text
            self.aint, self.a_tok, aint_ckpt = DialogModel.from_checkpoint(aint_path)
        self.aint_match = bool(aint_ckpt.get("match", False))  # A-int trained with the match token
        self.speaker = None  # the speaker listens with the discriminative A-int
        if self.reader is not None:
            self.speaker = Speaker(
                self.aint, self.reader, self.belief, cfg.belief_weight, self.text_embeddings
            )

    @torch.no_grad()
    def vg_log_probs(self, feat: dict, dialog: list[str]) -> np.ndarray:
        """``[N]`` log P_V(r | I, D) over every proposal of the image."""
        texts = np.stack(self.text_embeddings(dialog))
        if self.vg_reader is not None:
            return self.vg_reader.dialog_log_probs(self.vg, feat, dialog)
        text = torch.from_numpy(texts.mean(axis=0))[None]
        words, turns = turn_ids(self.vg_tok, dialog)
        region = (feat["crops"][None], feat["geometry"][None], colour_of(feat)[None])
        match = None
        if self.vg.cfg.utterance_match:
            rows = utterance_match(feat["crops"].numpy(), texts, self.vg.cfg.max_turns)
            match = torch.from_numpy(rows)[None]
        logits = self.vg(*region, text, pad([words]), pad([turns]), match)
        return masked_log_softmax(logits, torch.ones_like(logits, dtype=torch.bool))[0].numpy()

    def text_embeddings(self, utterances: list[str]) -> list[np.ndarray]:
        """The CLIP text embedding [D] of each utterance, computed once per utterance."""
        missing = [u for u in dict.fromkeys(utterances) if u not in self._text]
        if missing:
            self._text.update(zip(missing, encode_texts(self.clip, self.clip_tok, missing), strict=True))
        return [self._text[u] for u in utterances]

    def grounding(self, feat: dict) -> GroundingFns:
        """VG for one image: ``propose`` (threshold, then top-k) and ``log_prob`` of given boxes."""
        boxes = [tuple(float(v) for v in b) for b in feat["boxes"].tolist()]
        index = {b: i for i, b in enumerate(boxes)}

        def propose(dialog):
            logp = self.vg_log_probs(feat, list(dialog))
            order = np.argsort(-logp, kind="stable")[: self.cfg.propose_top_k]
            keep = [i for i in order if np.exp(logp[i]) >= self.cfg.propose_threshold] or [order[0]]
            return [boxes[i] for i in keep]

        def log_prob(dialog, regions):
            return self.vg_log_probs(feat, list(dialog))[[index[tuple(r)] for r in regions]]

        return GroundingFns(propose, log_prob)

    def question_fn(self, feat: dict, generator: torch.Generator):
        """Q-gen for one image: ``qgen(history, box) -> question`` sampled with top-k (no 4-gram of an
        earlier question repeated); with ``question_samples`` K > 1 (and a speaker), K samples and the
        speaker's choice, an empty sample only where every sample is empty."""
        index = {tuple(float(v) for v in b): i for i, b in enumerate(feat["boxes"].tolist())}
        asked: list[list[int]] = []
        n_samples = self.cfg.question_samples if self.speaker is not None else 1
        category_logp = self.belief.log_probs(feat["crops"].numpy()) if n_samples > 1 else None

        @torch.no_grad()
        def qgen(history, box):
            k = index[tuple(box)]
            regions = proposal_tokens(feat, k)[None]
            memory = self.qgen.encode(regions, pad([dialog_ids(self.q_tok, list(history))]))
            n = self.cfg.sampling.block_ngram
            banned = set().union(*(ngrams(q, n) for q in asked)) if n and asked else set()
            rows = sample(self.qgen, memory.repeat(n_samples), self.q_tok.bos_id, self.q_tok.eos_id,
                          self.cfg.sampling, [banned] * n_samples, generator)  # fmt: skip
            texts = [self.q_tok.decode(ids) or FALLBACK_QUESTION for ids in rows]
            best = 0  # one sample: the paper's question
            if n_samples > 1:
                scores = self.speaker.scores(feat, k, texts, category_logp)
                empty = np.array([not ids for ids in rows])
                if not empty.all():
                    scores[empty] = -np.inf
                best = int(np.argmax(scores))
            asked.append(rows[best])
            return texts[best]

        return qgen

    def answer_fn(self, feat: dict):
        """A-int for one image: ``aint(question, answer, boxes) -> [R]`` log P_A(a | I, r, q) in nats (the
        discriminative A-int: log P(r | I, q, a), equal to it up to a constant in r)."""
        index = {tuple(float(v) for v in b): i for i, b in enumerate(feat["boxes"].tolist())}

        def aint(question, answer, regions):
            if self.reader is not None:
                self.text_embeddings([question, answer])  # the reader reads them from the shared cache
                logp = self.reader.log_probs(self.aint, feat, question, answer)
                return logp[[index[tuple(r)] for r in regions]]
            match = question_match(feat, self.text_embeddings([question])[0]) if self.aint_match else None
            tokens = torch.stack([proposal_tokens(feat, index[tuple(r)], match) for r in regions])
            context = torch.tensor(dialog_ids(self.a_tok, [question]))
            target = torch.tensor(target_ids(self.a_tok, answer))
            return answer_log_likelihood(self.aint, tokens, context, target).numpy()

        return aint


class PrograspEvaluator:
    """Evaluates shards of one split's records; writes ``<stage>/<split>`` shard ``index`` to the store
    (``stage``: ``eval``, or ``eval/seed<k>`` for the job's k-th training seed)."""

    def __init__(self, store: RunStore, clip_path: str, vg_path: str, qgen_path: str, aint_path: str,
                 cfg: EvalConfig, stage: str = "eval"):  # fmt: skip
        torch.set_num_threads(1)
        self.store, self.cfg, self.stage = store, cfg, stage
        self.modules = PrograspModules(clip_path, vg_path, qgen_path, aint_path, cfg)
        self._split: tuple[str, dict, dict, dict] | None = None

    def _load(self, split_path: str, features_path: str) -> tuple[dict, dict, dict]:
        if self._split is None or self._split[0] != split_path:
            _, records = read_split(split_path)
            self._split = (split_path, {r.id: r for r in records}, read_scenes(split_path),
                           load_features(features_path))  # fmt: skip
        return self._split[1], self._split[2], self._split[3]

    def evaluate_shard(self, split: str, index: int, split_path: str, features_path: str,
                       ids: list[str]) -> dict:  # fmt: skip
        """Evaluate the records ``ids`` of ``split``; a shard already done is left as it is."""
        stage = f"{self.stage}/{split}"
        if self.store.is_done(stage, index):
            return {"records": 0, "seconds": 0.0}
        start = time.perf_counter()
        records, scenes, feats = self._load(split_path, features_path)
        rows = [self.evaluate_record(records[i], scenes[i], feats[i]) for i in ids]
        self.store.write_jsonl(stage, index, rows)
        return {"records": len(rows), "seconds": time.perf_counter() - start}

    def evaluate_record(self, record, meta: dict, feat: dict) -> dict:
        """One record's rounds and baselines (module docstring) as a JSON-able dict."""
        seed = f"{self.cfg.seed}:{record.id}"
        m, trace = self.modules, []
        vg = m.grounding(feat)
        aint = m.answer_fn(feat)

        def traced_aint(question, answer, regions):
            out = aint(question, answer, regions)
            trace.append({"log_p_answer": out.tolist()})
            return out

        def traced_log_prob(dialog, regions):
            out = vg.log_prob(dialog, regions)
            if len(dialog) > 1:  # line 7's call (after an answer), not propose's
                trace[-1]["log_p_region"] = out.tolist()
            return out

        generator = torch.Generator().manual_seed(
            int(np.random.default_rng(list(seed.encode())).integers(2**31))
        )
        user = SimUser(meta["target_id"], meta["graph"], random.Random(seed))
        result = pragmatic_dialog(GroundingFns(vg.propose, traced_log_prob), m.question_fn(feat, generator),
                                  user.answer, traced_aint, record.instruction, self.cfg.rounds, 0.9,
                                  np.random.default_rng(list(seed.encode())))  # fmt: skip
        pick = random.Random(f"random:{seed}")
        rounds = []
        for t, (rnd, tr) in enumerate(zip(result.rounds, trace, strict=True)):
            n = len(tr["log_p_answer"])
            rounds.append({"round": t + 1, "candidates": [list(b) for b in result.candidates[:n]],
                           "question": rnd.question, "answer": rnd.answer, "asked": list(rnd.asked),
                           "random": pick.randrange(n), **tr})  # fmt: skip
        silent, proposals = silent_grasp(vg, record.instruction)
        guess = random.Random(f"random-proposal:{seed}").randrange(feat["boxes"].shape[0])
        row = {"id": record.id, "target": list(record.target), "silent": list(proposals[silent]),
               "random_proposal": feat["boxes"][guess].tolist(), "rounds": rounds, "gdh": None}  # fmt: skip
        if record.rounds:  # SilentGrasp with the ground-truth dialog history
            history = [record.instruction, *(x for q in record.rounds for x in (q.question, q.answer))]
            logp = m.vg_log_probs(feat, history)
            row["gdh"] = feat["boxes"][int(np.argmax(logp))].tolist()
        return row


PrograspEvalActor = ray.remote(num_cpus=1, max_restarts=1)(PrograspEvaluator)


# ------------------------------------------------------------------------------- the offline check


def grounding_check(modules: PrograspModules, records, feats: dict) -> dict:
    """Each grounding module on the gold rounds of records with dialogs, beside chance.

    A unit is one gold round n of one record (``<record id>#<n>``, n from 1):

    - ``vg``: VG's top-1 proposal under the gold dialog D≤n is the target (1/0); chance 1 / proposals.
    - ``aint``: A-int's most likely candidate for the gold (q_n, a_n), log P_A(a_n | I, r, q_n) over
      the record's candidates, is the target (1/0); chance 1 / candidates.

    Args:
        modules: the loaded modules; records: IM-Dial records (those without rounds are skipped);
        feats: record id -> proposal features (``load_features``).

    Returns:
        ``{"ids": [unit], "vg": {"hit": [1/0], "chance": [0..1]}, "aint": {"hit", "chance"}}``, the
        lists paired by unit.
    """
    out = {"ids": [], "vg": {"hit": [], "chance": []}, "aint": {"hit": [], "chance": []}}
    for record in records:
        feat = feats[record.id]
        boxes = [tuple(float(v) for v in b) for b in feat["boxes"].tolist()]
        target = match_box(feat, record.target)
        candidates = sorted({match_box(feat, c) for c in record.candidates} | {target})
        aint = modules.answer_fn(feat)
        history = [record.instruction]
        for n, qa in enumerate(record.rounds, start=1):
            history += [qa.question, qa.answer]
            vg = modules.vg_log_probs(feat, history)
            out["ids"].append(f"{record.id}#{n}")
            out["vg"]["hit"].append(int(int(np.argmax(vg)) == target))
            out["vg"]["chance"].append(1.0 / len(boxes))
            scores = aint(qa.question, qa.answer, [boxes[i] for i in candidates])
            out["aint"]["hit"].append(int(candidates[int(np.argmax(scores))] == target))
            out["aint"]["chance"].append(1.0 / len(candidates))
    return out


def check_split(clip_path: str, vg_path: str, qgen_path: str, aint_path: str, cfg: EvalConfig,
                split_path: str, features_path: str) -> dict:  # fmt: skip
    """:func:`grounding_check` on one split's files with the modules of these checkpoints."""
    torch.set_num_threads(1)
    modules = PrograspModules(clip_path, vg_path, qgen_path, aint_path, cfg)
    _, records = read_split(split_path)
    return grounding_check(modules, records, load_features(features_path))


check_split_task = ray.remote(num_cpus=1, max_retries=1)(check_split)


def split_files(data_dir: str | Path, split: str) -> str:
    """The split file of ``split`` under a generated IM-Dial-sim directory, checked to exist."""
    path = Path(data_dir) / f"{split}.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no {split} split in {data_dir}")
    return str(path)
