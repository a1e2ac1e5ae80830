"""The stages of the GST job (see gst_iter.py): each a method whose result is kept in the run's
``state.json`` and whose MLflow run is nested under the job's, so a resumed job skips what finished."""

from __future__ import annotations

import dataclasses
import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import ray
import torch

from ela.models.gst.iir import fit_gaussian, select_in_domain_with_scores
from ela.models.text import WordTokenizer
from ela.orchestration.gst.report import log_report, log_robustness, sample_figure
from ela.orchestration.gst.visdial_import import import_visdial
from ela.orchestration.gst_iter import GSTConfig
from ela.platform.bus import open_bus, telemetry_key
from ela.platform.cluster import connect
from ela.platform.store import RunStore
from ela.platform.tracking import Tracker
from ela.platform.visdial import write_dense, write_dialogs
from ela.workers.fleet import run_fleet
from ela.workers.gst.actors import GenerationActor, evaluate_checkpoint, robustness_of, train_dialog_model
from ela.workers.gst.data import GOLD_SPLITS, RegionWorker, SceneWorker, n_shards, read_regions, read_scenes
from ela.workers.gst.roles import (
    PerplexityFilter,
    Questioner,
    Teacher,
    generate_dialogs,
    judge_against_scenes,
    silver_accuracy,
)

SPLITS = (*GOLD_SPLITS, "pool", "ood")


class GSTJob:
    def __init__(self, cfg: GSTConfig):
        self.cfg = cfg
        connect(local_ok=True, log_to_driver=False)
        self.tracker = Tracker(cfg.experiment, run_id=cfg.resume or None, run_name=f"gst-{cfg.preset}")
        self.store = RunStore(self.tracker.run_id)
        self.state: dict[str, Any] = self.store.read_json("state.json", default={}) or {}
        self.bus = open_bus(cfg.bus, enabled=cfg.telemetry)
        self._regions_ref = None
        self.say(f"run {self.tracker.run_id} in {self.store.root}" + (" (resumed)" if cfg.resume else ""))

    def __enter__(self) -> GSTJob:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.bus.close()
        status = "FINISHED" if exc_type is None else "KILLED" if exc_type is KeyboardInterrupt else "FAILED"
        self.tracker.end(status)

    # ---------------------------------------------------------------- plumbing

    def say(self, text: str, **fields: Any) -> None:
        """A progress line on stdout (the job log) and on the bus."""
        print(f"[gst] {text}", flush=True)
        key = telemetry_key(self.tracker.run_id, "driver", "gst", "progress")
        self.bus.publish_json(key, {"text": text, **fields})

    def stage(self, name: str, fn: Callable[[], dict], params: dict | None = None) -> dict:
        """Run ``fn`` as the nested MLflow run ``name`` unless a previous attempt finished it."""
        if name in self.state:
            self.say(f"{name}: done earlier, skipped")
            return self.state[name]
        self.say(f"{name}: started")
        start = time.perf_counter()
        # an iteration's steps nest under the iteration's run; other names keep their words
        run_name = name.split("/", 1)[1] if name.startswith("iter") else name.replace("/", "-")
        with self.tracker.stage(run_name, params):
            result = fn()
            result["seconds"] = round(time.perf_counter() - start, 2)
            self.tracker.log_metrics(_numeric(result))
        self.state[name] = result
        self.store.write_json("state.json", self.state)
        self.say(f"{name}: finished in {result['seconds']:.1f} s", **{k: v for k, v in result.items()
                 if isinstance(v, int | float)})  # fmt: skip
        return result

    def fleet(self, label: str, make_actor, method: str, shards: list, args, is_done) -> Any:
        def progress(index, result, finished, total):
            self.say(f"{label}: {finished}/{total} shards", finished=finished, total=total)

        return run_fleet(
            make_actor, method, shards, self.cfg.actors, is_done=is_done, args=args, on_result=progress
        )

    @property
    def regions(self):
        """One object-store copy of every image's regions, passed to actors by reference."""
        if self._regions_ref is None:
            regions = {}
            for split in SPLITS:
                regions.update(read_regions(self.store, split))
            self._regions_ref = ray.put(regions)
        return self._regions_ref

    # ---------------------------------------------------------------- the job

    def run(self) -> None:
        cfg = self.cfg
        if not cfg.resume:
            self.tracker.log_config(cfg)
        if cfg.visdial.train:  # real VisDial with precomputed features, through the same stages after this
            gold = self.stage("import", lambda: import_visdial(self.store, cfg.visdial, cfg.gold_fraction))
        else:
            self.stage("scenes", self.render_scenes)
            clip = self.stage("clip", self.clip_checkpoint)
            self.stage("regions", lambda: self.encode_regions(clip["checkpoint"]))
            gold = self.stage("gold", self.gold_dialogs)
        self.stage("teacher", lambda: self.train("teacher", "teacher"))
        self.stage("questioner", lambda: self.train("questioner", "questioner"))
        rows = {
            "teacher": self.stage("eval/teacher", lambda: self.evaluate(self.state["teacher"]["checkpoint"]))
        }
        self.stage("iir", lambda: self.retrieve(gold["n_train"]))
        teacher = self.state["teacher"]["checkpoint"]
        for it in range(1, cfg.iterations + 1):
            with self.tracker.stage(f"iter{it}", {"iteration": it}):
                self.iteration(it, teacher)
                rows[f"student-iter{it}"] = self.state[f"iter{it}/evaluate"]
                self.tracker.log_metrics(_numeric(_metric_view(rows[f"student-iter{it}"])), step=it)
            teacher = self.state[f"iter{it}/student"]["checkpoint"]
        log_report(self.tracker, rows, self.say)
        if cfg.robustness:
            self.stage("robustness", lambda: self.robustness(rows))

    def robustness(self, rows: dict) -> dict:
        """§3.6: NDCG of the teacher and each student under FGSM, the random token attack (a dialog MLM
        trained on the gold corpus recovers the masked tokens) and the coreference attack."""
        from ela.models.gst.mlm import train_mlm

        cfg = self.cfg
        vocab = self.store.read_json("gold/vocab.json")
        corpus = [" ".join([d["caption"], *(x for r in d["rounds"] for x in (r["question"], r["answer"]))])
                  for d in self.gold("train")]  # fmt: skip
        mlm = train_mlm(corpus, WordTokenizer(vocab), steps=cfg.mlm_steps, seed=cfg.seed)
        checkpoints = {"teacher": self.state["teacher"]["checkpoint"]}
        checkpoints |= {f"student-iter{i}": self.state[f"iter{i}/student"]["checkpoint"]
                        for i in range(1, cfg.iterations + 1)}  # fmt: skip
        dialogs, dense = self.gold("val"), self.dense("val")
        refs = {name: robustness_of.remote(path, dialogs, dense, self.regions, mlm.state_dict(), vocab,
                                           cfg.epsilons, cfg.mask_rates, cfg.attack_seeds)
                for name, path in checkpoints.items()}  # fmt: skip
        results = {name: ray.get(ref) for name, ref in refs.items()}
        log_robustness(self.tracker, results, cfg.epsilons, cfg.mask_rates, self.say)
        return {f"{name}/{k}": v for name, r in results.items() for k, v in r.items()}

    def per_shard(self, label: str, worker: type, init: tuple, method: str, done_stage: str) -> None:
        """Run ``worker(*init).<method>(split, index)`` over every shard of every split, exactly once."""
        data = self.cfg.data
        jobs = [(split, i) for split in SPLITS for i in range(n_shards(data, split))]
        actor = ray.remote(num_cpus=1, max_restarts=0)(worker)

        def done(k: int) -> bool:
            return self.store.is_done(f"{done_stage}/{jobs[k][0]}", jobs[k][1])

        self.fleet(
            label, lambda slot: actor.remote(*init), method, list(range(len(jobs))), lambda k: jobs[k], done
        )

    def render_scenes(self) -> dict:
        self.per_shard("scenes", SceneWorker, (self.store, self.cfg.data), "render_shard", "gst/images")
        return {split: getattr(self.cfg.data, split) for split in SPLITS}

    def clip_checkpoint(self) -> dict:
        """The CLIP that gives image regions: the cached sim-pretrained tiny CLIP by default, else
        ``clip.name`` with ``clip.pretrained`` (a tag, a file, or none = random) saved into the run."""
        from ela.models.clip.model import create_clip, save_checkpoint

        if self.cfg.clip_pretrain and not self.cfg.clip.pretrained:
            from ela.orchestration.commands.pretrain_clip import PretrainConfig, ensure_pretrained_clip

            pretrain = PretrainConfig(clip=dataclasses.replace(self.cfg.clip, device="cpu"))
            return {"checkpoint": ensure_pretrained_clip(pretrain)}
        torch.manual_seed(self.cfg.seed)
        model, _, _ = create_clip(self.cfg.clip)
        path = save_checkpoint(model, self.cfg.clip, self.store.path("checkpoints", "clip.pt"))
        return {"checkpoint": str(path)}

    def encode_regions(self, checkpoint: str) -> dict:
        self.per_shard("regions", RegionWorker, (self.store, checkpoint), "encode_shard", "gst/features")
        return {"images": sum(len(read_scenes(self.store, s)) for s in SPLITS)}

    def gold_dialogs(self) -> dict:
        """SimDial dialogs for the gold splits, written as VisDial v1.0 files (+ dense for val/test)."""
        from ela.sim.gst.simdial import dense_annotation, make_dialog
        from ela.sim.world.objects import CATEGORIES

        cfg, out = self.cfg, {}
        texts = []
        for split in GOLD_SPLITS:
            scenes = read_scenes(self.store, split)
            if split == "train":  # the low-data regime keeps a fraction of the gold dialogs
                keep = max(2, round(cfg.gold_fraction * len(scenes)))
                scenes = scenes[:keep]
            dialogs, dense = [], []
            for s in scenes:
                seed = cfg.seed * 1_000_003 + s["image_id"]
                dialog, truths, facts = make_dialog(
                    s["graph"], s["image_id"], s["caption"], sorted(CATEGORIES), seed, cfg.data.rounds
                )
                dialogs.append(dialog)
                t = random.Random(seed).randrange(len(dialog.rounds))
                dense.append(dense_annotation(s["image_id"], t, truths[t], facts[t]))
                texts += [dialog.caption] + [x for r in dialog.rounds for x in (r.question, *r.options)]
            write_dialogs(self.store.path("gold", f"{split}.json"), dialogs, split=split)
            if split != "train":
                write_dense(self.store.path("gold", f"{split}_dense.json"), dense)
            out[f"n_{split}"] = len(dialogs)
        texts += [s["caption"] for split in ("pool", "ood") for s in read_scenes(self.store, split)]
        vocab = WordTokenizer.build(texts).vocab
        self.store.write_json("gold/vocab.json", vocab)
        out["vocab"] = len(vocab)
        return out

    def gold(self, split: str) -> list[dict]:
        from ela.platform.visdial import read_dialogs

        return [_as_dict(d) for d in read_dialogs(self.store.path("gold", f"{split}.json"))]

    def dense(self, split: str) -> dict:
        from ela.platform.visdial import read_dense

        if not Path(self.store.path("gold", f"{split}_dense.json")).exists():
            return {}
        dense = read_dense(self.store.path("gold", f"{split}_dense.json"))
        return {i: {"round_id": a.round_id, "relevance": a.relevance} for i, a in dense.items()}

    def train(self, role: str, name: str, silver_stages: tuple[str, ...] = ()) -> dict:
        cfg = dataclasses.replace(self.cfg.dialog, mcr=self.cfg.mcr, seed=self.cfg.seed)
        if role == "student" and self.cfg.student_epochs:
            cfg = dataclasses.replace(cfg, epochs=self.cfg.student_epochs)
        path = self.store.path("checkpoints", f"{name}.pt")
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        gold = [{**d, "rounds": [{k: r[k] for k in ("question", "answer")} for r in d["rounds"]]}
                for d in self.gold("train")]  # fmt: skip
        vocab = self.store.read_json("gold/vocab.json")
        task = train_dialog_model.options(num_cpus=cfg.threads)
        metrics = ray.get(
            task.remote(cfg, vocab, role, gold, self.regions, path, self.store, list(silver_stages))
        )
        return {**metrics, "checkpoint": path}

    def evaluate(self, checkpoint: str) -> dict:
        """The VisDial protocol on val (and on test when the run has one); test metrics are prefixed."""
        splits = [s for s in ("val", "test") if Path(self.store.path("gold", f"{s}.json")).exists()]
        refs = [
            evaluate_checkpoint.remote(checkpoint, self.gold(s), self.regions, self.dense(s)) for s in splits
        ]
        out = {}
        for split, metrics in zip(splits, ray.get(refs), strict=True):
            out.update({(k if split == "val" else f"test_{k}"): v for k, v in metrics.items()})
        return out

    def retrieve(self, n_gold: int) -> dict:
        """IIR: a Gaussian over the gold images' CLIP features; keep the M most likely unlabeled images."""
        cfg = self.cfg
        regions = ray.get(self.regions)
        gold_ids = [d["image_id"] for d in self.gold("train")]
        pool = [(s["image_id"], split) for split in ("pool", "ood") for s in read_scenes(self.store, split)]
        m = min(len(pool), round(cfg.silver_per_gold * n_gold) if cfg.silver_per_gold > 0 else cfg.retrieve)
        if cfg.iir:
            model = fit_gaussian(torch.stack([regions[i][0] for i in gold_ids]).double())
            order, _ = select_in_domain_with_scores(
                model, torch.stack([regions[i][0] for i, _ in pool]).double(), m
            )
            chosen = [pool[i] for i in order.tolist()]
        else:
            chosen = random.Random(cfg.seed).sample(pool, m)
        captions = {
            s["image_id"]: s["caption"] for split in ("pool", "ood") for s in read_scenes(self.store, split)
        }
        images = [{"image_id": i, "caption": captions[i]} for i, _ in chosen]
        self.store.write_json("iir.json", images)
        n_ood = sum(split == "ood" for _, split in pool)
        kept_ood = sum(split == "ood" for _, split in chosen)
        return {"retrieved": m, "pool": len(pool), "ood_in_pool": n_ood, "ood_rejected": n_ood - kept_ood,
                "in_domain_precision": 1 - kept_ood / max(1, m)}  # fmt: skip

    def iteration(self, it: int, teacher: str) -> None:
        cfg, store = self.cfg, self.store
        images = store.read_json("iir.json")
        shards = [images[i : i + cfg.shard_size] for i in range(0, len(images), cfg.shard_size)]
        questioner = self.state["questioner"]["checkpoint"]

        def generate() -> dict:
            stage = f"silver/iter{it}"
            make = lambda slot: GenerationActor.remote(store, questioner, teacher, cfg.sampling, self.regions)  # noqa: E731
            start = time.perf_counter()
            seed = cfg.seed * 7919 + it * 104729
            report = self.fleet(f"generate iter{it}", make, "generate_shard", list(range(len(shards))),
                                lambda k: (stage, k, shards[k], cfg.rounds, seed),
                                lambda k: store.is_done(stage, k))  # fmt: skip
            made = sum(r["dialogs"] for r in report.results.values())
            return {"silver_dialogs": len(images), "restarts": report.restarts,
                    "dialogs_per_second": made / max(1e-9, time.perf_counter() - start)}  # fmt: skip

        def filter_silver() -> dict:
            flt = PerplexityFilter(cfg.tau, enabled=cfg.ppl)
            kept = total = 0
            for index in store.done_indices(f"silver/iter{it}"):
                store.write_jsonl(
                    f"filtered/iter{it}", index, flt.apply(store.read_jsonl(f"silver/iter{it}", index))
                )
                kept, total = kept + flt.stats["kept"], total + flt.stats["total"]
            return {"kept": kept, "total": total, "kept_fraction": kept / max(1, total)}

        self.stage(f"iter{it}/generate", generate)
        self.stage(f"iter{it}/filter", filter_silver)
        silver = tuple(f"filtered/iter{i}" for i in range(1, it + 1))  # silver accumulates (§3.3)
        self.stage(f"iter{it}/student", lambda: self.train("student", f"student-iter{it}", silver))
        self.stage(f"iter{it}/evaluate", lambda: self.evaluate(self.state[f"iter{it}/student"]["checkpoint"]))
        self.stage(f"iter{it}/samples", lambda: self.samples(it, teacher))
        self.stage(f"iter{it}/judge", lambda: self.judge(it, teacher))

    def judge(self, it: int, teacher: str) -> dict:
        """§3.7 automated: student vs its teacher on the same generated questions about validation
        scenes (win/lose/tie), and the accuracy of the silver answers the filter kept and dropped."""
        cfg = self.cfg
        images = [s for s in read_scenes(self.store, "val") if s["graph"]][: cfg.judge_images]
        if not images:  # real VisDial: no scene graph to judge against
            return {"judged": 0}
        regions = ray.get(self.regions)
        questioner = Questioner(self.state["questioner"]["checkpoint"], cfg.sampling)
        student = Teacher(self.state[f"iter{it}/student"]["checkpoint"])
        result = judge_against_scenes(
            questioner, Teacher(teacher), student, images, regions, cfg.rounds, cfg.seed
        )
        graphs = {s["image_id"]: s["graph"] for s in read_scenes(self.store, "pool")}
        result.update(silver_accuracy(self.store.iter_jsonl(f"filtered/iter{it}"), graphs))
        return result

    def samples(self, it: int, teacher: str) -> dict:
        """Fig. 3.5: validation scenes beside their gold dialog and a silver one by this iteration's pair."""
        from ela.workers.gst.data import read_images

        gold = self.gold("val")[: self.cfg.samples]
        regions = ray.get(self.regions)
        q, t = Questioner(self.state["questioner"]["checkpoint"], self.cfg.sampling), Teacher(teacher)
        silver = generate_dialogs(q, t, gold, regions, self.cfg.rounds, seed=self.cfg.seed + it)
        images, ids = read_images(self.store, "val", 0)
        by_id = dict(zip(ids.tolist(), images, strict=True))
        fig = sample_figure([(by_id.get(g["image_id"]), g, s) for g, s in zip(gold, silver, strict=True)])
        self.tracker.log_figure(fig, f"samples/iter{it}.png")
        self.tracker.log_text("\n\n".join(_dialog_text(s) for s in silver), f"samples/iter{it}.txt")
        return {"samples": len(silver)}


def _as_dict(dialog) -> dict:
    rounds = [dataclasses.asdict(r) for r in dialog.rounds]
    return {"image_id": dialog.image_id, "caption": dialog.caption, "rounds": rounds}


def _numeric(result: dict) -> dict:
    """The numbers of a stage's result, under MLflow-legal names (``r@1`` → ``r_at_1``)."""
    return {k.replace("@", "_at_"): v for k, v in result.items() if isinstance(v, int | float)}


def _metric_view(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k in ("ndcg", "mrr", "r@1", "r@5", "r@10", "mean")}


def _dialog_text(d: dict) -> str:
    lines = [f"image {d['image_id']}: {d['caption']}"]
    lines += [f"  Q: {r['question']}  A: {r['answer']}" + (f"  (ppl {r['ppl']:.1f})" if "ppl" in r else "")
              for r in d["rounds"]]  # fmt: skip
    return "\n".join(lines)
