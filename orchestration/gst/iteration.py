"""The GST job's iterations (§3.3), as the stages of orchestration/gst/stages.py run them: in-domain
image retrieval once, then per iteration the silver dialogs, the perplexity filter, the student, its
evaluation, the Fig. 3.5 samples and the §3.7 judge. :class:`IterationStages` is the part of
``GSTJob`` that holds them; it uses the job's stage runner, store, state and regions."""

from __future__ import annotations

import dataclasses
import json
import random
import time
from typing import Any

import numpy as np
import ray
import torch

from ela.models.gst.iir import fit_gaussian, select_in_domain_with_scores
from ela.orchestration.gst.config import role_params
from ela.orchestration.gst.report import sample_figure
from ela.platform.store import RunStore
from ela.workers.gst.actors import GenerationActor, simdial_questioner
from ela.workers.gst.data import read_scenes
from ela.workers.gst.roles import (
    PerplexityFilter,
    Teacher,
    generate_dialogs,
    judge_against_scenes,
    silver_accuracy,
)


class IterationStages:
    """IIR and the GST iterations of a ``GSTJob`` (the methods below are its stages' bodies)."""

    def retrieve(self, n_gold: int) -> dict:
        """IIR: a Gaussian over the gold images' CLIP features; keep the M most likely unlabeled images."""
        cfg = self.cfg
        regions = ray.get(self.regions)
        gold_ids = [d["image_id"] for d in self.gold("train")]
        pool = [(s["image_id"], split) for split in ("pool", "ood") for s in read_scenes(self.store, split)]
        m = min(len(pool), round(cfg.silver_per_gold * n_gold) if cfg.silver_per_gold > 0 else cfg.iir.top_m)
        if cfg.iir.enabled:
            model = fit_gaussian(torch.stack([regions[i][0] for i in gold_ids]).double(), cfg.iir)
            pool_features = torch.stack([regions[i][0] for i, _ in pool]).double()
            order, _ = select_in_domain_with_scores(model, pool_features, m, cfg.iir.chunk_size)
            chosen = [pool[i] for i in order.tolist()]
        else:
            chosen = random.Random(cfg.seed).sample(pool, m)
        captions = {
            s["image_id"]: s["caption"] for split in ("pool", "ood") for s in read_scenes(self.store, split)
        }
        images = [{"image_id": i, "caption": captions[i]} for i, _ in chosen]
        self.store.write_json(self.retrieval_file, images)
        n_ood = sum(split == "ood" for _, split in pool)
        kept_ood = sum(split == "ood" for _, split in chosen)
        return {"retrieved": m, "pool": len(pool), "ood_in_pool": n_ood, "ood_rejected": n_ood - kept_ood,
                "in_domain_precision": 1 - kept_ood / max(1, m)}  # fmt: skip

    def iteration(self, it: int, teacher: str, k: int = 0) -> dict:
        """One GST iteration's stages (of training seed index ``k``), nested under its run; returns the
        student's headline metrics."""
        cfg, store, p = self.cfg, self.store, self.prefix(k)
        src = self.silver_prefix(k)  # p, or the main path's for an arm that reads its silver (sweep.py)
        images = store.read_json(self.retrieval_file)
        shards = [images[i : i + cfg.shard_size] for i in range(0, len(images), cfg.shard_size)]
        questioner = self.state[f"{self.model_prefix(k)}questioner"]["checkpoint"]
        silver, filtered = f"silver/{src}iter{it}", f"filtered/{p}iter{it}"

        def generate() -> dict:
            make = lambda slot: GenerationActor.remote(store, questioner, teacher, cfg.sampling, self.regions,  # noqa: E731
                                                       self.reask)  # fmt: skip
            start = time.perf_counter()
            report = self.fleet(f"generate {p}iter{it}", make, "generate_shard", list(range(len(shards))),
                                cfg.actors, lambda i: store.is_done(silver, i),
                                lambda i: (silver, i, shards[i], cfg.rounds, seed))  # fmt: skip
            made = sum(r["dialogs"] for r in report.results.values())
            asked = {
                k: sum(r.get(k, 0) for r in report.results.values())
                for k in ("asked", "reasked", "malformed")
            }
            return {"silver_dialogs": len(images), "restarts": report.restarts,
                    "dialogs_per_second": made / max(1e-9, time.perf_counter() - start),
                    **asked, "malformed_share": asked["malformed"] / max(1, asked["asked"])}  # fmt: skip

        def filter_silver() -> dict:
            tau = self.tau(it, k)
            flt = PerplexityFilter(tau, enabled=cfg.ppl)
            kept = total = 0
            for index in store.done_indices(silver):
                store.write_jsonl(filtered, index, flt.apply(store.read_jsonl(silver, index)))
                kept, total = kept + flt.stats["kept"], total + flt.stats["total"]
            return {"kept": kept, "total": total, "kept_fraction": kept / max(1, total), "tau": tau}

        name, seed = f"{p}iter{it}", cfg.seed * 7919 + it * 104729 + k * 15_485_863
        generated = {"iteration": it, "images": len(images), "shards": len(shards), "rounds": cfg.rounds,
                     "reask": self.reask,
                     "seed": seed, "sampling": dataclasses.asdict(cfg.sampling)}  # fmt: skip
        if src == p:
            self.stage(f"{name}/generate", generate, generated)
        self.stage(f"{name}/filter", filter_silver,
                   {"iteration": it, "ppl": cfg.ppl, "tau": cfg.tau, "tau_keep": cfg.tau_keep})  # fmt: skip
        so_far = tuple(f"filtered/{p}iter{i}" for i in range(1, it + 1))  # silver accumulates (§3.3)
        its, state = range(1, it + 1), self.state  # the silver so far: what the student learns from
        counts = {"silver_dialogs": sum(state[f"{src}iter{i}/generate"]["silver_dialogs"] for i in its),
                  "silver_rounds_kept": sum(state[f"{p}iter{i}/filter"]["kept"] for i in its)}  # fmt: skip
        init = teacher if cfg.student_warm_start else ""  # the student starts where its teacher is
        self.stage(f"{name}/student", lambda: self.train("student", f"student-iter{it}", k, so_far, init),
                   role_params(cfg, "student", k, it) | counts)  # fmt: skip
        student = self.state[f"{name}/student"]["checkpoint"]
        self.stage(f"{name}/evaluate", lambda: self.evaluate(student, f"{p}student-iter{it}"),
                   {"model": f"student-iter{it}", "iteration": it})  # fmt: skip
        self.stage(f"{name}/samples", lambda: self.samples(it, teacher, k))
        self.stage(f"{name}/judge", lambda: self.judge(it, teacher, k))
        return metric_view(self.state[f"{name}/evaluate"])

    @property
    def reask(self) -> int:
        """How often a generated question outside SimDial's forms is asked again (0 on real VisDial)."""
        return 0 if self.cfg.visdial.train else self.cfg.reask

    def tau(self, it: int, k: int = 0) -> float:
        """The PPL threshold of iteration ``it``: ``tau``, or with ``tau_keep`` > 0 the perplexity below
        which that share of iteration 1's silver answers lies (fitted once, then kept)."""
        cfg, p = self.cfg, self.prefix(k)
        if cfg.tau_keep <= 0:
            return cfg.tau
        fitted = self.state.get(f"{p}iter1/filter", {}).get("tau")
        if fitted is not None:
            return fitted
        if it > 1:
            raise RuntimeError(f"tau_keep={cfg.tau_keep}: iteration {it} needs the tau fitted on "
                               f"iteration 1, which {p}iter1/filter did not record")  # fmt: skip
        ppl = [
            r["ppl"]
            for d in self.store.iter_jsonl(f"silver/{self.silver_prefix(k)}iter1")
            for r in d["rounds"]
        ]
        return fitted_tau(ppl, cfg.tau_keep)

    def judge(self, it: int, teacher: str, k: int = 0) -> dict:
        """§3.7 automated: student vs its teacher on the same generated questions about validation
        scenes (win/lose/tie), and the accuracy of the silver answers the filter kept and dropped."""
        cfg, p = self.cfg, self.prefix(k)
        images = [s for s in read_scenes(self.store, "val") if s["graph"]][: cfg.judge_images]
        if not images:  # real VisDial: no scene graph to judge against
            return {"judged": 0}
        regions = ray.get(self.regions)
        questioner = simdial_questioner(
            self.state[f"{self.model_prefix(k)}questioner"]["checkpoint"], cfg.sampling, self.reask
        )
        student = Teacher(self.state[f"{p}iter{it}/student"]["checkpoint"])
        result = judge_against_scenes(
            questioner, Teacher(teacher), student, images, regions, cfg.rounds, cfg.seed + k
        )
        graphs = {s["image_id"]: s["graph"] for s in read_scenes(self.store, "pool")}
        result.update(silver_accuracy(self.store.iter_jsonl(f"filtered/{p}iter{it}"), graphs))
        return result

    def samples(self, it: int, teacher: str, k: int = 0) -> dict:
        """Fig. 3.5: validation scenes beside their gold dialog and a silver one by this iteration's pair."""
        from ela.workers.gst.data import read_images

        gold = self.gold("val")[: self.cfg.samples]
        regions = ray.get(self.regions)
        q = simdial_questioner(
            self.state[f"{self.model_prefix(k)}questioner"]["checkpoint"], self.cfg.sampling, self.reask
        )
        silver = generate_dialogs(q, Teacher(teacher), gold, regions, self.cfg.rounds, self.cfg.seed + it)
        images, ids = read_images(self.store, "val", 0)
        by_id = dict(zip(ids.tolist(), images, strict=True))
        fig = sample_figure([(by_id.get(g["image_id"]), g, s) for g, s in zip(gold, silver, strict=True)])
        self.tracker.log_figure(fig, f"samples/iter{it}.png")
        self.tracker.log_text("\n\n".join(_dialog_text(s) for s in silver), f"samples/iter{it}.txt")
        return {"samples": len(silver)}


def seed_prefix(k: int) -> str:
    """The stage-name and file prefix of training seed index ``k``: none for the first, else seed<k>/."""
    return f"seed{k}/" if k else ""


def write_compact(store: RunStore, name: str, obj: Any) -> str:
    """``obj`` as one-line JSON at ``name`` in the run directory (per-unit lists stay small); returns name."""
    store.write_bytes(name, json.dumps(obj, allow_nan=False).encode())
    return name


def _dialog_text(d: dict) -> str:
    lines = [f"image {d['image_id']}: {d['caption']}"]
    lines += [f"  Q: {r['question']}  A: {r['answer']}" + (f"  (ppl {r['ppl']:.1f})" if "ppl" in r else "")
              for r in d["rounds"]]  # fmt: skip
    return "\n".join(lines)


def metric_view(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k in ("ndcg", "mrr", "r@1", "r@5", "r@10", "mean")}


def fitted_tau(perplexities: list[float], keep: float) -> float:
    """The threshold under which (PPL < τ) the ``keep`` share of ``perplexities`` lies: the smallest τ
    that keeps at least that share, just above one of the perplexities."""
    if not perplexities:
        raise ValueError(f"tau_keep={keep}: iteration 1 made no silver answers to fit tau on")
    k = max(1, int(np.ceil(keep * len(perplexities) - 1e-9)))  # how many answers to keep
    return float(np.nextafter(np.sort(perplexities)[k - 1], np.inf))
