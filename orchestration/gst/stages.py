"""The stages of the GST job (see gst_iter.py) on the staged-job base (orchestration/job.py): each a
method whose result is kept in the run's ``state.json`` and whose MLflow run is nested under the
job's, so a resumed job skips what finished. The iterations' stages are in
orchestration/gst/iteration.py."""

from __future__ import annotations

import dataclasses
import random
from typing import Any

import ray

from ela.models.text import WordTokenizer
from ela.orchestration.commands.pretrain_clip import clip_checkpoint
from ela.orchestration.gst.config import GSTConfig, role_params
from ela.orchestration.gst.findings import (
    ABLATIONS,
    UNITS,
    FindingsReport,
    gst_findings,
    image_margin,
    load_results,
    teacher_margin,
)
from ela.orchestration.gst.iteration import IterationStages, metric_view, write_compact
from ela.orchestration.gst.report import log_kinds, log_report, log_robustness
from ela.orchestration.gst.sweep import SweepStages
from ela.orchestration.gst.visdial_import import import_visdial
from ela.orchestration.job import StagedJob
from ela.platform.visdial import read_dense_rounds, write_dense, write_dialogs
from ela.workers.gst.actors import evaluate_checkpoint, robustness_of, train_dialog_model, train_mlm_state
from ela.workers.gst.baselines import AnswerPrior, RandomRanking
from ela.workers.gst.data import GOLD_SPLITS, RegionWorker, SceneWorker, n_shards, read_regions, read_scenes
from ela.workers.gst.roles import merge_units

SPLITS = (*GOLD_SPLITS, "pool", "ood")


class GSTJob(SweepStages, IterationStages, StagedJob):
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
            self.stage(f"seed{k}", lambda k=k: metric_view(list(self.models(k).values())[-1]), {"seed": k})
        self.run_sweep()  # the ablation and low-data arms (sweep.*), orchestration/gst/sweep.py
        return rows

    def models(self, k: int) -> dict[str, dict]:
        """Teacher, questioner, the GST iterations and the attacks with training seed ``seed + k`` (stage
        names prefixed ``seed<k>/`` beyond the first, after a sweep arm's prefix, ``prefix(k)``); returns
        the teacher's and students' VisDial rows."""
        cfg, p = self.cfg, self.prefix(k)
        for role in ("teacher", "questioner"):
            self.stage(f"{p}{role}", lambda role=role: self.train(role, role, k), role_params(cfg, role, k))
        teacher = self.state[f"{p}teacher"]["checkpoint"]
        rows = {"teacher": self.stage(f"{p}eval/teacher", lambda: self.evaluate(teacher, f"{p}teacher"),
                                      {"model": "teacher", "iteration": 0})}  # fmt: skip
        # the same teacher on other images' regions: what the image adds, before the check says it
        other = f"{p}teacher-other-image"
        self.stage(f"{p}eval/teacher-other-image", lambda: self.evaluate(teacher, other, True),
                   {"model": "teacher", "regions": "another val image's"})  # fmt: skip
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
        seeds = [self.seed_results(k) for k in range(self.cfg.seeds)]
        if not self.cfg.visdial.train:  # SimDial's question kinds (sim/gst/question_forms.py)
            units = {"answer prior": self.store.read_json(self.baseline_units)["prior"]["val"],
                     **seeds[0]["eval"]}  # fmt: skip
            self.say("NDCG by question kind (report/kinds.txt):")
            log_kinds(self.tracker, units, self.kinds())  # prints the table to the log too
        self._findings = self.findings(seeds).save(self.store, self.tracker)

    def summary(self) -> str:
        text = super().summary()
        if self._findings:  # the job's log ends with the findings table
            print(self._findings, end="", flush=True)
        return text

    def other_image_regions(self):
        """Each val image's regions replaced by another val image's (a cycle through an order drawn by
        the job's seed, so none keeps its own): what a model scores on them is what it knows without
        looking, and the row ``baseline/teacher/other-image/ndcg`` is what the image adds."""
        regions = read_regions(self.store, "val")
        order = sorted(regions)
        random.Random(self.cfg.seed).shuffle(order)
        return ray.put({i: regions[order[(n + 1) % len(order)]] for n, i in enumerate(order)})

    def kinds(self) -> dict[tuple[int, int], str]:
        """(image_id, round 1-based) → the kind of each val round's question (``other`` outside SimDial's)."""
        from ela.sim.gst.question_forms import question_kind
        from ela.sim.world.objects import CATEGORIES

        categories = tuple(sorted(CATEGORIES))
        return {(d["image_id"], t + 1): question_kind(r["question"], categories) or "other"
                for d in self.gold("val") for t, r in enumerate(d["rounds"])}  # fmt: skip

    def score_baselines(self) -> dict:
        """The reference rankings (workers/gst/baselines.py) on val and test: the text-only answer prior
        counted on the gold training dialogs, and a seeded random ranking; units in ``baseline_units``
        (eval/baselines.json, a sweep's regime arm eval/regime/baselines.json)."""
        baselines = {"prior": AnswerPrior(self.gold("train")), "random": RandomRanking(self.cfg.seed)}
        out, units = {}, {}
        for split in self.eval_splits():
            dialogs, dense = self.gold(split), self.dense(split)
            for name, baseline in baselines.items():
                metrics = baseline.evaluate(dialogs, dense)
                units.setdefault(name, {})[split] = metrics.pop("units")
                out |= {f"{name}/{k if split == 'val' else f'test_{k}'}": v for k, v in metrics.items()}
        write_compact(self.store, self.baseline_units, units)
        return out

    def offline_check(self, k: int) -> dict:
        """The teacher's NDCG margin over the answer prior on val, with its interval, said and logged
        before any silver data is generated: a teacher that does not beat it has not learned to look."""
        teacher = self.store.read_json(self.state[f"{self.prefix(k)}eval/teacher"]["units"])["val"]
        prior = self.store.read_json(self.baseline_units)["prior"]["val"]
        if not any(v is not None for v in teacher["ndcg"]):
            self.say("offline check skipped: no dense relevance on val")
            return {}
        settings = {"n_resamples": self.cfg.findings.resamples, "seed": self.cfg.seed}
        row = teacher_margin(teacher, prior, **settings)
        f = row.finding
        interval = f"[{100 * f.low:+.2f}, {100 * f.high:+.2f}]"
        self.say(f"offline check: teacher - answer prior NDCG {100 * f.effect:+.2f} points {interval} over "
                 f"{f.n} rounds, p={f.p_value:.3g}: {f.verdict}", verdict=f.verdict)  # fmt: skip
        other = self.store.read_json(self.state[f"{self.prefix(k)}eval/teacher-other-image"]["units"])["val"]
        g = image_margin([teacher], [other], **settings).finding
        interval = f"[{100 * g.low:+.2f}, {100 * g.high:+.2f}]"
        self.say(f"offline check: teacher on its own image - on another image's regions NDCG "
                 f"{100 * g.effect:+.2f} points {interval}: {g.verdict}", image=g.verdict)  # fmt: skip
        return {"ndcg_margin": f.effect, "ndcg_margin_low": f.low, "ndcg_margin_high": f.high,
                "p_value": f.p_value, "rounds": f.n, "verdict": f.verdict}  # fmt: skip

    def findings(self, seeds: list[dict]) -> FindingsReport:
        """This run's per-unit results (``seeds``: each training seed's ``seed_results``; written to
        report/units.json for other runs to pair with), the ablation and low-data rows' arms from this
        job's sweep or the runs named in ``findings.*``, and every claim's row."""
        cfg = self.cfg
        run = {"config": self.run_config(), "seeds": seeds}
        write_compact(self.store, UNITS, run)
        arms = self.sweep_results()  # the arms this job ran itself; the others from the runs named
        ablations = {}
        for key, (_, _, _, override) in ABLATIONS.items():
            field = key.replace("-", "_")  # no-ppl: findings.no_ppl
            ablations[key] = arms.get(key) or load_results(getattr(cfg.findings, field), f"findings.{field}",
                                                           override)  # fmt: skip
        regime = arms.get("regime") or load_results(cfg.findings.regime, "findings.regime",
                                                    "another gold_fraction")  # fmt: skip
        baselines = {
            name: splits["val"] for name, splits in self.store.read_json(self.baseline_units).items()
        }
        return gst_findings(run, baselines, ablations=ablations, regime=regime, epsilon=cfg.findings.epsilon,
                            n_resamples=cfg.findings.resamples, seed=cfg.seed)  # fmt: skip

    def run_config(self) -> dict[str, Any]:
        """The settings the findings compare runs by (``config`` of report/units.json)."""
        cfg = self.cfg
        return {"ppl": cfg.ppl, "mcr": cfg.dialog.mcr, "iir": cfg.iir.enabled, "copy": cfg.dialog.copy,
                "tau": self.tau(1),
                "gold_fraction": cfg.gold_fraction, "iterations": cfg.iterations, "seed": cfg.seed,
                "seeds": cfg.seeds, "epsilons": list(cfg.epsilons)}  # fmt: skip

    def seed_results(self, k: int) -> dict[str, Any]:
        """Training seed index ``k``'s per-unit results, as orchestration/gst/findings.py reads them."""
        cfg, p, read = self.cfg, self.prefix(k), self.store.read_json
        stages = {"teacher": f"{self.model_prefix(k)}eval/teacher"}
        stages |= {f"student-iter{i}": f"{p}iter{i}/evaluate" for i in range(1, cfg.iterations + 1)}
        evals = {model: read(self.state[stage]["units"])["val"] for model, stage in stages.items()}
        other = self.state.get(f"{self.model_prefix(k)}eval/teacher-other-image")  # absent in older runs
        robust = read(self.state[f"{p}robustness"]["units"]) if cfg.robustness else None
        judged = [self.state[f"{p}iter{i}/judge"] for i in range(1, cfg.iterations + 1)]
        silver = judge = None  # real VisDial: no scene graph to judge against
        if judged and "second_right" in judged[0]:
            keys = ("kept_right", "kept_judged", "dropped_right", "dropped_judged")
            silver = {key: sum(j[key] for j in judged) for key in keys}  # every iteration's filter
            keys = ("judged", "win", "lose", "tie", "first_right", "second_right")
            judge = {key: judged[0][key] for key in keys}  # iteration 1 vs the first teacher (Table 3.5)
        return {"eval": evals, "robustness": robust, "silver": silver, "judge": judge,
                "other_image": read(other["units"])["val"] if other else None}  # fmt: skip

    def robustness(self, k: int) -> dict:
        """§3.6: NDCG of the teacher and each student under FGSM, the random token attack (a dialog MLM
        trained on the gold corpus recovers the masked tokens) and the coreference attack, on one dense
        round (drawn by seed) of each of the first ``robustness_dialogs`` val dialogs; the per-round
        NDCGs land in eval/."""
        cfg, p = self.cfg, self.prefix(k)
        vocab = self.store.read_json("gold/vocab.json")
        corpus = [" ".join([d["caption"], *(x for r in d["rounds"] for x in (r["question"], r["answer"]))])
                  for d in self.gold("train")]  # fmt: skip
        # the MLM trains on one core while the attack tasks run those that need none (actors.py)
        mlm = [train_mlm_state.remote(corpus, vocab, cfg.mlm_steps, cfg.seed)]
        checkpoints = {"teacher": self.state[f"{p}teacher"]["checkpoint"]}
        checkpoints |= {f"student-iter{i}": self.state[f"{p}iter{i}/student"]["checkpoint"]
                        for i in range(1, cfg.iterations + 1)}  # fmt: skip
        dialogs = self.gold("val")[: cfg.robustness_dialogs or None]
        dense = self.dense("val", per_dialog=1)
        refs = {name: robustness_of.remote(path, dialogs, dense, self.regions, mlm, vocab,
                                           cfg.epsilons, cfg.mask_rates, cfg.attack_seeds)
                for name, path in checkpoints.items()}  # fmt: skip
        results = {name: ray.get(ref) for name, ref in refs.items()}
        units = f"eval/{p}robustness.json"
        write_compact(self.store, units, {name: r.pop("units") for name, r in results.items()})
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

        return [_as_dict(d) for d in read_dialogs(self.gold_path(split))]

    def dense(self, split: str, per_dialog: int = 0) -> dict[int, list[dict]]:
        """Image id → its annotated rounds ``[{"round_id" (1-based), "relevance" [100]}]`` ({} without a
        dense file); ``per_dialog`` > 0 keeps that many rounds of each dialog, drawn by the job's seed."""
        path = self.store.path("gold", f"{split}_dense.json")
        if not self.store.exists(f"gold/{split}_dense.json"):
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
        return [s for s in ("val", "test") if self.store.exists(f"gold/{s}.json") and self.gold(s)]

    def train(
        self, role: str, name: str, k: int = 0, silver_stages: tuple[str, ...] = (), init: str = ""
    ) -> dict:
        """Train ``role`` with training seed ``dialog.seed + k`` (dialog.seed is the job's, gst/config.py;
        dialog.mcr the MCR switch) into ``checkpoints/<prefix(k)><name>.pt`` (``[<arm>/][seed<k>/]``), from
        checkpoint ``init``'s weights if given."""
        cfg = dataclasses.replace(self.cfg.dialog, seed=self.cfg.dialog.seed + k)
        if role == "student" and self.cfg.student_epochs:
            cfg = dataclasses.replace(cfg, epochs=self.cfg.student_epochs)
        path = self.store.path("checkpoints", f"{self.prefix(k)}{name}.pt")  # its writer makes the folder
        gold = [{**d, "rounds": [{k: r[k] for k in ("question", "answer")} for r in d["rounds"]]}
                for d in self.gold("train")]  # fmt: skip
        vocab = self.store.read_json("gold/vocab.json")
        task = train_dialog_model.options(num_cpus=cfg.threads)
        metrics = ray.get(
            task.remote(
                cfg,
                vocab,
                role,
                gold,
                self.regions,
                path,
                self.store,
                list(silver_stages),
                init,
                self.hub,
                f"{self.prefix(k)}{name}",
            )
        )
        return {**metrics, "checkpoint": path}

    def evaluate(self, checkpoint: str, name: str, other_image: bool = False) -> dict:
        """The VisDial protocol on val (and on test when the run has one), each split's dialogs over
        ``actors`` tasks; test metrics are prefixed. Both splits' per-round units (roles.visdial_protocol)
        go to ``eval/<name>.json``. ``other_image``: val only, each dialog read with another val image's
        regions (``other_image_regions``)."""
        parts, splits = max(1, self.cfg.actors), ["val"] if other_image else self.eval_splits()
        regions = self.other_image_regions() if other_image else self.regions
        jobs = [(split, dialogs[i::parts]) for split in splits
                for dialogs in [self.gold(split)] for i in range(min(parts, len(dialogs)))]  # fmt: skip
        dense = {split: ray.put(self.dense(split)) for split in splits}
        refs = [evaluate_checkpoint.remote(checkpoint, chunk, regions, dense[split]) for split, chunk in jobs]
        results = ray.get(refs)
        out, units = {}, {}
        for split in splits:
            metrics = merge_units([r["units"] for (s, _), r in zip(jobs, results, strict=True) if s == split])
            units[split] = metrics.pop("units")
            out.update({(k if split == "val" else f"test_{k}"): v for k, v in metrics.items()})
        out["units"] = write_compact(self.store, f"eval/{name}.json", units)
        return out


def _as_dict(dialog) -> dict:
    rounds = [dataclasses.asdict(r) for r in dialog.rounds]
    return {"image_id": dialog.image_id, "caption": dialog.caption, "rounds": rounds}
