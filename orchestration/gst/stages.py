"""The stages of the GST job (see gst_iter.py) on the staged-job base (orchestration/job.py): each a
method whose result is kept in the run's ``state.json`` and whose MLflow run is nested under the
job's, so a resumed job skips what finished."""

from __future__ import annotations

import dataclasses
import json
import random
import time
from pathlib import Path
from typing import Any

import ray
import torch

from ela.models.gst.iir import fit_gaussian, select_in_domain_with_scores
from ela.models.text import WordTokenizer
from ela.orchestration.commands.pretrain_clip import clip_checkpoint
from ela.orchestration.gst.config import GSTConfig, role_params
from ela.orchestration.gst.findings import (
    ABLATIONS,
    UNITS,
    FindingsReport,
    gst_findings,
    load_results,
    teacher_margin,
)
from ela.orchestration.gst.report import log_report, log_robustness, sample_figure
from ela.orchestration.gst.visdial_import import import_visdial
from ela.orchestration.job import StagedJob
from ela.platform.store import RunStore
from ela.platform.visdial import read_dense_rounds, write_dense, write_dialogs
from ela.workers.gst.actors import GenerationActor, evaluate_checkpoint, robustness_of, train_dialog_model
from ela.workers.gst.baselines import AnswerPrior, RandomRanking
from ela.workers.gst.data import GOLD_SPLITS, RegionWorker, SceneWorker, n_shards, read_regions, read_scenes
from ela.workers.gst.roles import (
    PerplexityFilter,
    Questioner,
    Teacher,
    generate_dialogs,
    judge_against_scenes,
    merge_units,
    silver_accuracy,
)

SPLITS = (*GOLD_SPLITS, "pool", "ood")
BASELINE_UNITS = "eval/baselines.json"  # the reference rankings' per-round units, val and test


class GSTJob(StagedJob):
    name = "gst"
    cfg: GSTConfig
    # resume=<run id> findings.no_ppl=<id> ...: a finished job recomputes its findings with other runs' ids
    resume_may_change = (*StagedJob.resume_may_change, "findings")

    def __init__(self, cfg: GSTConfig):
        super().__init__(cfg)
        self._regions_ref = None
        self._findings = ""  # the findings table the job's log ends with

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

    def stages(self) -> dict[str, dict]:
        """The plan of the module docstring; returns the VisDial rows of the teacher and each student
        (of the first training seed)."""
        cfg = self.cfg
        if cfg.visdial.train:  # real VisDial with precomputed features, through the same stages after this
            gold = self.stage("import", lambda: import_visdial(self.store, cfg.visdial, cfg.gold_fraction))
        else:
            self.stage("scenes", self.render_scenes)
            clip_path = self.store.path("checkpoints", "clip.pt")
            clip = self.stage("clip", lambda: clip_checkpoint(cfg.clip, clip_path, cfg.seed))
            self.stage("regions", lambda: self.encode_regions(clip["checkpoint"]))
            gold = self.stage("gold", self.gold_dialogs)
        self.stage("baselines", self.score_baselines)
        self.stage("iir", lambda: self.retrieve(gold["n_train"]))
        rows = self.models(0)
        for k in range(1, cfg.seeds):  # training seeds beyond the first: the same data, other inits
            self.stage(f"seed{k}", lambda k=k: _metric_view(list(self.models(k).values())[-1]), {"seed": k})
        return rows

    def models(self, k: int) -> dict[str, dict]:
        """Teacher, questioner, the GST iterations and the attacks with training seed ``seed + k`` (stage
        names prefixed ``seed<k>/`` beyond the first); returns the teacher's and students' VisDial rows."""
        cfg, p = self.cfg, _prefix(k)
        for role in ("teacher", "questioner"):
            self.stage(f"{p}{role}", lambda role=role: self.train(role, role, k), role_params(cfg, role, k))
        teacher = self.state[f"{p}teacher"]["checkpoint"]
        rows = {"teacher": self.stage(f"{p}eval/teacher", lambda: self.evaluate(teacher, f"{p}teacher"),
                                      {"model": "teacher", "iteration": 0})}  # fmt: skip
        self.stage(f"{p}check/teacher", lambda: self.offline_check(k))  # before the silver is generated
        for it in range(1, cfg.iterations + 1):
            params = {"iteration": it, "teacher": f"student-iter{it - 1}" if it > 1 else "teacher"}
            self.stage(f"{p}iter{it}", lambda it=it, t=teacher: self.iteration(it, t, k), params)
            rows[f"student-iter{it}"] = self.state[f"{p}iter{it}/evaluate"]
            teacher = self.state[f"{p}iter{it}/student"]["checkpoint"]
        if cfg.robustness:
            self.stage(f"{p}robustness", lambda: self.robustness(k))
        return rows

    def report(self, rows: dict[str, dict]) -> None:
        """The teacher-vs-students table, then the findings (report/findings.{json,md}, logged)."""
        log_report(self.tracker, rows, self.say)
        self._findings = self.findings().save(self.store, self.tracker)

    def summary(self) -> str:
        text = super().summary()
        if self._findings:  # the job's log ends with the findings table
            print(self._findings, end="", flush=True)
        return text

    def score_baselines(self) -> dict:
        """The reference rankings (workers/gst/baselines.py) on val and test: the text-only answer prior
        counted on the gold training dialogs, and a seeded random ranking; units in eval/baselines.json."""
        baselines = {"prior": AnswerPrior(self.gold("train")), "random": RandomRanking(self.cfg.seed)}
        out, units = {}, {}
        for split in self.eval_splits():
            dialogs, dense = self.gold(split), self.dense(split)
            for name, baseline in baselines.items():
                metrics = baseline.evaluate(dialogs, dense)
                units.setdefault(name, {})[split] = metrics.pop("units")
                out |= {f"{name}/{k if split == 'val' else f'test_{k}'}": v for k, v in metrics.items()}
        _write_compact(self.store, BASELINE_UNITS, units)
        return out

    def offline_check(self, k: int) -> dict:
        """The teacher's NDCG margin over the answer prior on val, with its interval, said and logged
        before any silver data is generated: a teacher that does not beat it has not learned to look."""
        teacher = self.store.read_json(self.state[f"{_prefix(k)}eval/teacher"]["units"])["val"]
        prior = self.store.read_json(BASELINE_UNITS)["prior"]["val"]
        if not any(v is not None for v in teacher["ndcg"]):
            self.say("offline check skipped: no dense relevance on val")
            return {}
        row = teacher_margin(teacher, prior, n_resamples=self.cfg.findings.resamples, seed=self.cfg.seed)
        f = row.finding
        interval = f"[{100 * f.low:+.2f}, {100 * f.high:+.2f}]"
        self.say(f"offline check: teacher - answer prior NDCG {100 * f.effect:+.2f} points {interval} over "
                 f"{f.n} rounds, p={f.p_value:.3g}: {f.verdict}", verdict=f.verdict)  # fmt: skip
        return {"ndcg_margin": f.effect, "ndcg_margin_low": f.low, "ndcg_margin_high": f.high,
                "p_value": f.p_value, "rounds": f.n, "verdict": f.verdict}  # fmt: skip

    def findings(self) -> FindingsReport:
        """This run's per-unit results (written to report/units.json for other runs to pair with), the
        runs named in ``findings.*`` for the ablation and low-data rows, and every claim's row."""
        cfg = self.cfg
        run = {"config": {"ppl": cfg.ppl, "mcr": cfg.dialog.mcr, "iir": cfg.iir.enabled, "tau": cfg.tau,
                          "gold_fraction": cfg.gold_fraction, "iterations": cfg.iterations, "seed": cfg.seed,
                          "seeds": cfg.seeds, "epsilons": list(cfg.epsilons)},
               "seeds": [self.seed_results(k) for k in range(cfg.seeds)]}  # fmt: skip
        _write_compact(self.store, UNITS, run)
        ablations = {}
        for key, (_, _, _, override) in ABLATIONS.items():
            field = key.replace("-", "_")  # no-ppl: findings.no_ppl
            ablations[key] = load_results(getattr(cfg.findings, field), f"findings.{field}", override)
        regime = load_results(cfg.findings.regime, "findings.regime", "another gold_fraction")
        baselines = {name: splits["val"] for name, splits in self.store.read_json(BASELINE_UNITS).items()}
        return gst_findings(run, baselines, ablations=ablations, regime=regime, epsilon=cfg.findings.epsilon,
                            n_resamples=cfg.findings.resamples, seed=cfg.seed)  # fmt: skip

    def seed_results(self, k: int) -> dict[str, Any]:
        """Training seed index ``k``'s per-unit results, as orchestration/gst/findings.py reads them."""
        cfg, p, read = self.cfg, _prefix(k), self.store.read_json
        stages = {"teacher": f"{p}eval/teacher"}
        stages |= {f"student-iter{i}": f"{p}iter{i}/evaluate" for i in range(1, cfg.iterations + 1)}
        evals = {model: read(self.state[stage]["units"])["val"] for model, stage in stages.items()}
        robust = read(self.state[f"{p}robustness"]["units"]) if cfg.robustness else None
        judged = [self.state[f"{p}iter{i}/judge"] for i in range(1, cfg.iterations + 1)]
        silver = judge = None  # real VisDial: no scene graph to judge against
        if judged and "second_right" in judged[0]:
            keys = ("kept_right", "kept_judged", "dropped_right", "dropped_judged")
            silver = {key: sum(j[key] for j in judged) for key in keys}  # every iteration's filter
            keys = ("judged", "win", "lose", "tie", "first_right", "second_right")
            judge = {key: judged[0][key] for key in keys}  # iteration 1 vs the first teacher (Table 3.5)
        return {"eval": evals, "robustness": robust, "silver": silver, "judge": judge}

    def robustness(self, k: int) -> dict:
        """§3.6: NDCG of the teacher and each student under FGSM, the random token attack (a dialog MLM
        trained on the gold corpus recovers the masked tokens) and the coreference attack, on one dense
        round (drawn by seed) of each of the first ``robustness_dialogs`` val dialogs; the per-round
        NDCGs land in eval/."""
        from ela.models.gst.mlm import train_mlm

        cfg, p = self.cfg, _prefix(k)
        vocab = self.store.read_json("gold/vocab.json")
        corpus = [" ".join([d["caption"], *(x for r in d["rounds"] for x in (r["question"], r["answer"]))])
                  for d in self.gold("train")]  # fmt: skip
        mlm = train_mlm(corpus, WordTokenizer(vocab), steps=cfg.mlm_steps, seed=cfg.seed)
        checkpoints = {"teacher": self.state[f"{p}teacher"]["checkpoint"]}
        checkpoints |= {f"student-iter{i}": self.state[f"{p}iter{i}/student"]["checkpoint"]
                        for i in range(1, cfg.iterations + 1)}  # fmt: skip
        dialogs = self.gold("val")[: cfg.robustness_dialogs or None]
        dense = self.dense("val", per_dialog=1)
        refs = {name: robustness_of.remote(path, dialogs, dense, self.regions, mlm.state_dict(), vocab,
                                           cfg.epsilons, cfg.mask_rates, cfg.attack_seeds)
                for name, path in checkpoints.items()}  # fmt: skip
        results = {name: ray.get(ref) for name, ref in refs.items()}
        units = f"eval/{p}robustness.json"
        _write_compact(self.store, units, {name: r.pop("units") for name, r in results.items()})
        log_robustness(self.tracker, results, cfg.epsilons, cfg.mask_rates, self.say)
        return {f"{name}/{key}": v for name, r in results.items() for key, v in r.items()} | {"units": units}

    def per_shard(self, label: str, worker: type, init: tuple, method: str, done_stage: str) -> None:
        """Run ``worker(*init).<method>(split, index)`` over every shard of every split, exactly once."""
        data = self.cfg.data
        jobs = [(split, i) for split in SPLITS for i in range(n_shards(data, split))]
        actor = ray.remote(num_cpus=1, max_restarts=0)(worker)

        def done(k: int) -> bool:
            return self.store.is_done(f"{done_stage}/{jobs[k][0]}", jobs[k][1])

        make = lambda slot: actor.remote(*init)  # noqa: E731
        self.fleet(label, make, method, list(range(len(jobs))), self.cfg.actors, done, lambda k: jobs[k])

    def render_scenes(self) -> dict:
        self.per_shard("scenes", SceneWorker, (self.store, self.cfg.data), "render_shard", "gst/images")
        return {split: getattr(self.cfg.data, split) for split in SPLITS}

    def encode_regions(self, checkpoint: str) -> dict:
        self.per_shard("regions", RegionWorker, (self.store, checkpoint), "encode_shard", "gst/features")
        return {"images": sum(len(read_scenes(self.store, s)) for s in SPLITS)}

    def gold_dialogs(self) -> dict:
        """SimDial dialogs for the gold splits, written as VisDial v1.0 files, with dense relevance on
        every round of every val/test dialog."""
        from ela.sim.gst.simdial import dense_annotations, make_dialog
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
                dense += dense_annotations(s["image_id"], truths, facts)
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

    def dense(self, split: str, per_dialog: int = 0) -> dict[int, list[dict]]:
        """Image id → its annotated rounds ``[{"round_id" (1-based), "relevance" [100]}]`` ({} without a
        dense file); ``per_dialog`` > 0 keeps that many rounds of each dialog, drawn by the job's seed."""
        path = self.store.path("gold", f"{split}_dense.json")
        if not Path(path).exists():
            return {}
        out: dict[int, list[dict]] = {}
        for (image_id, round_id), a in sorted(read_dense_rounds(path).items()):
            out.setdefault(image_id, []).append({"round_id": round_id, "relevance": a.relevance})
        if per_dialog > 0:
            seed = self.cfg.seed * 1_000_003
            out = {i: random.Random(seed + i).sample(rounds, min(per_dialog, len(rounds)))
                   for i, rounds in out.items()}  # fmt: skip
        return out

    def eval_splits(self) -> list[str]:
        """The evaluated gold splits: val, and test when the run has one (with dialogs)."""
        return [
            s for s in ("val", "test") if Path(self.store.path("gold", f"{s}.json")).exists() and self.gold(s)
        ]

    def train(self, role: str, name: str, k: int = 0, silver_stages: tuple[str, ...] = ()) -> dict:
        """Train ``role`` with training seed ``dialog.seed + k`` (dialog.seed is the job's, gst/config.py;
        dialog.mcr the MCR switch) into ``checkpoints/[seed<k>/]<name>.pt``."""
        cfg = dataclasses.replace(self.cfg.dialog, seed=self.cfg.dialog.seed + k)
        if role == "student" and self.cfg.student_epochs:
            cfg = dataclasses.replace(cfg, epochs=self.cfg.student_epochs)
        path = self.store.path("checkpoints", f"{_prefix(k)}{name}.pt")
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        gold = [{**d, "rounds": [{k: r[k] for k in ("question", "answer")} for r in d["rounds"]]}
                for d in self.gold("train")]  # fmt: skip
        vocab = self.store.read_json("gold/vocab.json")
        task = train_dialog_model.options(num_cpus=cfg.threads)
        metrics = ray.get(
            task.remote(cfg, vocab, role, gold, self.regions, path, self.store, list(silver_stages))
        )
        return {**metrics, "checkpoint": path}

    def evaluate(self, checkpoint: str, name: str) -> dict:
        """The VisDial protocol on val (and on test when the run has one), each split's dialogs over
        ``actors`` tasks; test metrics are prefixed. Both splits' per-round units (roles.visdial_protocol)
        go to ``eval/<name>.json``."""
        parts, splits = max(1, self.cfg.actors), self.eval_splits()
        jobs = [(split, dialogs[i::parts]) for split in splits
                for dialogs in [self.gold(split)] for i in range(min(parts, len(dialogs)))]  # fmt: skip
        dense = {split: ray.put(self.dense(split)) for split in splits}
        refs = [
            evaluate_checkpoint.remote(checkpoint, chunk, self.regions, dense[split]) for split, chunk in jobs
        ]
        results = ray.get(refs)
        out, units = {}, {}
        for split in splits:
            metrics = merge_units([r["units"] for (s, _), r in zip(jobs, results, strict=True) if s == split])
            units[split] = metrics.pop("units")
            out.update({(k if split == "val" else f"test_{k}"): v for k, v in metrics.items()})
        out["units"] = _write_compact(self.store, f"eval/{name}.json", units)
        return out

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
        self.store.write_json("iir.json", images)
        n_ood = sum(split == "ood" for _, split in pool)
        kept_ood = sum(split == "ood" for _, split in chosen)
        return {"retrieved": m, "pool": len(pool), "ood_in_pool": n_ood, "ood_rejected": n_ood - kept_ood,
                "in_domain_precision": 1 - kept_ood / max(1, m)}  # fmt: skip

    def iteration(self, it: int, teacher: str, k: int = 0) -> dict:
        """One GST iteration's stages (of training seed index ``k``), nested under its run; returns the
        student's headline metrics."""
        cfg, store, p = self.cfg, self.store, _prefix(k)
        images = store.read_json("iir.json")
        shards = [images[i : i + cfg.shard_size] for i in range(0, len(images), cfg.shard_size)]
        questioner = self.state[f"{p}questioner"]["checkpoint"]
        silver, filtered = f"silver/{p}iter{it}", f"filtered/{p}iter{it}"

        def generate() -> dict:
            make = lambda slot: GenerationActor.remote(store, questioner, teacher, cfg.sampling, self.regions)  # noqa: E731
            start = time.perf_counter()
            report = self.fleet(f"generate {p}iter{it}", make, "generate_shard", list(range(len(shards))),
                                cfg.actors, lambda i: store.is_done(silver, i),
                                lambda i: (silver, i, shards[i], cfg.rounds, seed))  # fmt: skip
            made = sum(r["dialogs"] for r in report.results.values())
            return {"silver_dialogs": len(images), "restarts": report.restarts,
                    "dialogs_per_second": made / max(1e-9, time.perf_counter() - start)}  # fmt: skip

        def filter_silver() -> dict:
            flt = PerplexityFilter(cfg.tau, enabled=cfg.ppl)
            kept = total = 0
            for index in store.done_indices(silver):
                store.write_jsonl(filtered, index, flt.apply(store.read_jsonl(silver, index)))
                kept, total = kept + flt.stats["kept"], total + flt.stats["total"]
            return {"kept": kept, "total": total, "kept_fraction": kept / max(1, total)}

        name, seed = f"{p}iter{it}", cfg.seed * 7919 + it * 104729 + k * 15_485_863
        generated = {"iteration": it, "images": len(images), "shards": len(shards), "rounds": cfg.rounds,
                     "seed": seed, "sampling": dataclasses.asdict(cfg.sampling)}  # fmt: skip
        self.stage(f"{name}/generate", generate, generated)
        self.stage(f"{name}/filter", filter_silver, {"iteration": it, "ppl": cfg.ppl, "tau": cfg.tau})
        so_far = tuple(f"filtered/{p}iter{i}" for i in range(1, it + 1))  # silver accumulates (§3.3)
        its, state = range(1, it + 1), self.state  # the silver so far: what the student learns from
        counts = {"silver_dialogs": sum(state[f"{p}iter{i}/generate"]["silver_dialogs"] for i in its),
                  "silver_rounds_kept": sum(state[f"{p}iter{i}/filter"]["kept"] for i in its)}  # fmt: skip
        self.stage(f"{name}/student", lambda: self.train("student", f"student-iter{it}", k, so_far),
                   role_params(cfg, "student", k, it) | counts)  # fmt: skip
        student = self.state[f"{name}/student"]["checkpoint"]
        self.stage(f"{name}/evaluate", lambda: self.evaluate(student, f"{p}student-iter{it}"),
                   {"model": f"student-iter{it}", "iteration": it})  # fmt: skip
        self.stage(f"{name}/samples", lambda: self.samples(it, teacher, k))
        self.stage(f"{name}/judge", lambda: self.judge(it, teacher, k))
        return _metric_view(self.state[f"{name}/evaluate"])

    def judge(self, it: int, teacher: str, k: int = 0) -> dict:
        """§3.7 automated: student vs its teacher on the same generated questions about validation
        scenes (win/lose/tie), and the accuracy of the silver answers the filter kept and dropped."""
        cfg, p = self.cfg, _prefix(k)
        images = [s for s in read_scenes(self.store, "val") if s["graph"]][: cfg.judge_images]
        if not images:  # real VisDial: no scene graph to judge against
            return {"judged": 0}
        regions = ray.get(self.regions)
        questioner = Questioner(self.state[f"{p}questioner"]["checkpoint"], cfg.sampling)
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
        q = Questioner(self.state[f"{_prefix(k)}questioner"]["checkpoint"], self.cfg.sampling)
        silver = generate_dialogs(q, Teacher(teacher), gold, regions, self.cfg.rounds, self.cfg.seed + it)
        images, ids = read_images(self.store, "val", 0)
        by_id = dict(zip(ids.tolist(), images, strict=True))
        fig = sample_figure([(by_id.get(g["image_id"]), g, s) for g, s in zip(gold, silver, strict=True)])
        self.tracker.log_figure(fig, f"samples/iter{it}.png")
        self.tracker.log_text("\n\n".join(_dialog_text(s) for s in silver), f"samples/iter{it}.txt")
        return {"samples": len(silver)}


def _prefix(k: int) -> str:
    """The stage-name and file prefix of training seed index ``k``: none for the first, else seed<k>/."""
    return f"seed{k}/" if k else ""


def _write_compact(store: RunStore, name: str, obj: Any) -> str:
    """``obj`` as one-line JSON at ``name`` in the run directory (per-unit lists stay small); returns name."""
    store.write_bytes(name, json.dumps(obj, allow_nan=False).encode())
    return name


def _as_dict(dialog) -> dict:
    rounds = [dataclasses.asdict(r) for r in dialog.rounds]
    return {"image_id": dialog.image_id, "caption": dialog.caption, "rounds": rounds}


def _metric_view(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k in ("ndcg", "mrr", "r@1", "r@5", "r@10", "mean")}


def _dialog_text(d: dict) -> str:
    lines = [f"image {d['image_id']}: {d['caption']}"]
    lines += [f"  Q: {r['question']}  A: {r['answer']}" + (f"  (ppl {r['ppl']:.1f})" if "ppl" in r else "")
              for r in d["rounds"]]  # fmt: skip
    return "\n".join(lines)
