"""The CLIP-RT ablation study's stages (see cliprt_ablation.py) on the staged-job base
(orchestration/job.py): collect, STD, the held-out split, broad pretraining data, the pretraining runs
each variant starts from, and each variant finetuned, checked offline and evaluated in closed loop;
the report ends with the findings (orchestration/cliprt/findings.py).

Training seeds (``seeds=N``): the data and the held-out split are made once; seed k >= 1 trains every
pretraining and variant again with seed ``seed + k`` as stages ``seed<k>/<name>`` (MLflow runs nested
under ``seed<k>``), checked on the same held-out steps and run on the same trials. The per-unit
outcomes the findings read are in the run directory: ``trials/[seed<k>/]<variant>`` (the trial
records), ``outcomes/[seed<k>/]<variant>.json`` (1/0 per held-out step) and ``outcomes/heldout.json``
(the held-out episodes and the majority-action baseline on their steps)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ela.models.cliprt.bc import BCConfig, BCTrainConfig
from ela.models.cliprt.model import CLIPRTConfig
from ela.orchestration.cliprt.config import (
    LABELS,
    PRETRAIN_STAGES,
    VARIANTS,
    CliprtAblationConfig,
    pretrain_params,
    variant_params,
)
from ela.orchestration.cliprt.findings import cliprt_findings, offline_check
from ela.orchestration.findings import FindingsReport
from ela.orchestration.job import StagedJob, metrics_of
from ela.platform.bus import BusConfig

HELDOUT = "outcomes/heldout.json"  # the held-out split and the majority baseline, in the run directory


class CliprtStudy(StagedJob):
    """The study's stages on the staged-job base; each result is kept in the run store's state.json."""

    name = "cliprt"
    cfg: CliprtAblationConfig
    findings_text: str = ""  # the findings table, printed last (after the stage summary)

    @staticmethod
    def prefix(k: int) -> str:
        """What training seed ``k``'s stage and outcome names start with ("" for the first)."""
        return f"seed{k}/" if k else ""

    @staticmethod
    def tag(k: int) -> str:
        """What training seed ``k``'s checkpoint files and Ray Train runs start with."""
        return f"seed{k}-" if k else ""

    # ---------------------------------------------------------------- the study

    def stages(self) -> dict[str, dict]:
        """The plan of cliprt_ablation.py's docstring; returns each variant's metrics (first seed)."""
        cfg = self.cfg
        demos = self.stage("collect", self.collect)
        needs_std = any(VARIANTS[v].std and VARIANTS[v].finetune for v in cfg.variants)
        std = self.stage("std", lambda: self.augment(demos["index"])) if needs_std else {}
        self.stage("heldout", lambda: self.split(demos["index"]))
        self.stage("pretrain_data", self.pretrain_data)
        results = self.train_and_evaluate(0, demos, std)
        for k in range(1, cfg.seeds):  # the findings pool the seeds; the tables show the first
            self.stage(f"seed{k}", lambda k=k: self.another_seed(k, demos, std), {"seed": cfg.seed + k})
        return results

    def train_and_evaluate(self, k: int, demos: dict, std: dict) -> dict[str, dict]:
        """Training seed ``k``'s pretraining stages (those a chosen variant starts from) and variants."""
        cfg, p = self.cfg, self.prefix(k)
        pretrained = {}
        for text, stage in PRETRAIN_STAGES.items():
            if any(VARIANTS[v].learned and VARIANTS[v].action_text == text for v in cfg.variants):
                pretrained[stage] = self.stage(
                    p + stage,
                    lambda t=text, s=stage: self.pretrain_model(t, s, k),
                    pretrain_params(text, cfg, k),
                )
        return {name: self.stage(p + name, lambda name=name: self.variant(name, demos, std, pretrained, k),
                                 variant_params(name, cfg, k))
                for name in cfg.variants}  # fmt: skip

    def another_seed(self, k: int, demos: dict, std: dict) -> dict:
        """Seed ``k`` >= 1 as stage ``seed<k>``, its own stages nested under it."""
        self.train_and_evaluate(k, demos, std)
        return {"seed": self.cfg.seed + k}

    def report(self, results: dict[str, dict]) -> None:
        """Fig. 5.26's chart and the summary table (first seed), tasks ordered by their demonstrations'
        length; then the findings over every seed (``report/findings.{json,md}`` in the run directory
        and on the run), whose table the log ends with."""
        from ela.orchestration.cliprt.report import log_report, task_order

        order = task_order(list(self.cfg.tasks), self.state["collect"].get("lengths", {}))
        log_report(self.tracker, results, order, self.say)
        findings = self.findings()
        findings.save(self.store, self.tracker)
        self.findings_text = findings.text(width=200)  # its ids and arms need more than the default width

    def findings(self) -> FindingsReport:
        """The findings of every seed's trials and held-out outcomes; an arm not run, or outcomes
        written before the findings existed, give missing rows that say why."""
        cfg, reasons = self.cfg, {}
        for v in VARIANTS:
            if v not in cfg.variants:
                reasons[v] = f"{LABELS[v]} ({v}) not in this preset's variants ({', '.join(cfg.variants)})"
        per_seed = []
        for k in range(cfg.seeds):
            trials, heldout, p = {}, {}, self.prefix(k)
            for v in cfg.variants:
                if self.store.is_done(f"trials/{p}{v}", 0):
                    trials[v] = self.store.read_jsonl(f"trials/{p}{v}", 0)
                else:
                    reasons.setdefault(v, f"no trials/{p}{v} in the run")
                outcome = self.store.read_json(f"outcomes/{p}{v}.json")
                if outcome is not None:
                    heldout[v] = outcome["heldout"]
                else:
                    reasons.setdefault(f"heldout/{v}", f"no outcomes/{p}{v}.json in the run")
            per_seed.append({"trials": trials, "heldout": heldout})
        split = self.store.read_json(HELDOUT)
        if split is None:
            reasons["heldout"] = f"no {HELDOUT} in the run (written before the findings existed?)"
        elif not split["majority"]:
            reasons["heldout"] = f"learner.heldout_fraction={cfg.learner.heldout_fraction}: no held-out steps"
        majority = split["majority"] if split else None
        return cliprt_findings(per_seed, majority, reasons, seed=cfg.seed)

    def summary(self) -> str:
        """The stage summary, then the findings table: the last thing in the job's log."""
        text = super().summary()
        if self.findings_text:
            print(self.findings_text, flush=True)
        return text

    def collect(self) -> dict:
        """Teleoperated demonstrations (or the given dataset index, checked); mean steps per task."""
        from ela.workers.cliprt.collect import collect_dataset, load_dataset, read_index

        index = self.cfg.dataset
        if not index:
            index, _ = collect_dataset(self.cfg.collect, self.store)
        records = read_index(index)
        for r in records:  # the policy is evaluated from cfg.camera: its demonstrations must be too
            camera = r.get("camera", "front")  # records before the key are all from the front camera
            if camera != self.cfg.camera:
                raise ValueError(
                    f"dataset={index}: episode {r['episode']} ({r['task']}) was recorded from camera "
                    f"{camera!r}, but this study's camera={self.cfg.camera!r}; collect with "
                    f"camera={self.cfg.camera} or set camera={camera}"
                )
        samples = load_dataset(index, images="ref")  # a record pointing at missing episodes raises here
        lengths: dict[str, list[int]] = {}
        for r in records:
            lengths.setdefault(r["task"], []).append(int(r["steps"]))
        return {
            "index": str(index),
            "episodes": len(records),
            "samples": len(samples),
            "demo_success": sum(bool(r["success"]) for r in records) / max(1, len(records)),
            "lengths": {t: sum(v) / len(v) for t, v in lengths.items()},
        }

    def augment(self, index: str) -> dict:
        """STD trajectories for every demonstration."""
        from ela.workers.cliprt.std import run_std

        report = run_std(index, self.store, replace(self.cfg.std, hub=self.hub))
        n = sum(a["samples"] for a in report.per_task.values())
        return {"index": report.index_path, "samples": n}

    def pretrain_data(self) -> dict:
        """Broad data (Common tasks only), one shard per task, over actors."""
        from ela.workers.cliprt.pretrain_data import pretrain_data_actor

        cfg, stage = self.cfg.pretrain, "pretrain_data"
        actor = pretrain_data_actor()
        self.fleet(stage, lambda slot: actor.remote(self.store, cfg, stage), "shard", range(len(cfg.tasks)),
                   self.cfg.pretrain_actors, lambda i: self.store.is_done(stage, i))  # fmt: skip
        return {"shards": len(cfg.tasks), "samples": len(self._broad())}

    def _broad(self) -> list[dict]:
        from ela.workers.cliprt.pretrain_data import read_sample_shards

        return read_sample_shards(self.store, "pretrain_data", list(range(len(self.cfg.pretrain.tasks))))

    def split(self, index: str) -> dict:
        """The held-out split every variant shares: whole demonstration episodes (``learner.
        heldout_fraction`` of them, drawn with the job's seed) kept out of every finetuning, their STD
        trajectories too, and the majority-action baseline on their teleoperated steps (``HELDOUT``)."""
        from ela.workers.cliprt.collect import load_dataset
        from ela.workers.cliprt.samples import majority_actions, majority_correct, split_heldout

        samples = load_dataset(index, images="ref")
        train, held = split_heldout(samples, self.cfg.learner.heldout_fraction, self.cfg.seed)
        majority, episodes = majority_correct(train, held), sorted({s["episode"] for s in held})
        self.store.write_json(HELDOUT, {"episodes": episodes, "majority": majority.tolist(),
                                        "actions": majority_actions(train)})  # fmt: skip
        done = {"episodes": episodes, "steps": len(held), "train_steps": len(train)}
        if held:
            done["majority_accuracy"] = float(majority.mean())
            self.say(f"heldout: {len(episodes)} episodes ({len(held)} steps) kept out of every finetuning; "
                     f"each task's majority action gets {majority.mean():.1%} of their steps")  # fmt: skip
        return done

    def pretrain_model(self, action_text: str, name: str, k: int = 0) -> dict:
        """CLIP-RT pretrained on the broad data with ``action_text`` supervision (opaque: "action 17"
        for the converted actions), training seed ``k``; with language, also its backbone alone, for
        BC to start from."""
        from ela.models.clip.model import save_checkpoint
        from ela.models.cliprt.model import load_cliprt
        from ela.orchestration.commands.pretrain_clip import resolve_clip
        from ela.sim.cliprt.actions import load_vocabulary
        from ela.workers.cliprt.learner import train_cliprt

        cfg, tag = self.cfg.pretrain_learner, self.tag(k)
        learner = replace(cfg, storage_path=self.store.path("ray_train"), name=tag + name, seed=cfg.seed + k)
        out = self.store.path("checkpoints", f"{tag}{name}.pt")
        clip = resolve_clip(self.cfg.model.clip)  # "ela-sim" -> its file
        model_cfg = replace(self.cfg.model, clip=clip, action_text=action_text)
        vocabulary = load_vocabulary(self.cfg.actions)
        result = train_cliprt(
            self._broad(), vocabulary, model_cfg, learner, out_path=out, progress=self._progress(tag + name)
        )
        done = {"checkpoint": result.checkpoint, "history": result.history, **metrics_of(result.metrics)}
        if action_text == "language":
            model = load_cliprt(result.checkpoint)
            done["backbone"] = self.store.path("checkpoints", f"{tag}{name}-backbone.pt")
            save_checkpoint(model.clip, model.cfg.clip, done["backbone"], meta={"from": result.checkpoint})
        return done

    def finetune_samples(self, demos: dict, std: dict, with_std: bool) -> tuple[list[dict], list[dict]]:
        """(the finetuning samples: the demonstrations and, ``with_std``, their STD trajectories, all
        outside the held-out episodes; the held-out teleoperated steps, in the split's order)."""
        from ela.workers.cliprt.collect import load_dataset

        held_out = set(self.state["heldout"]["episodes"])
        samples = load_dataset(demos["index"], images="ref")
        train, held = (
            [s for s in samples if s["episode"] not in held_out],
            [s for s in samples if s["episode"] in held_out],
        )
        if with_std:
            train += [s for s in load_dataset(std["index"], images="ref") if s["episode"] not in held_out]
        return train, held

    def variant(self, name: str, demos: dict, std: dict, pretrained: dict[str, dict], k: int = 0) -> dict:
        """Finetune (unless Zero) from the variant's pretraining stage of training seed ``k``, check it
        offline (before its trials) and evaluate it in closed loop; metrics and curves. The random
        baseline only runs the trials, on the same scene seeds."""
        from ela.workers.cliprt.evaluator import evaluate

        spec, cfg, p = VARIANTS[name], self.cfg, self.prefix(k)
        done: dict = {"history": []}
        if spec.learned:
            base = pretrained[spec.pretrain_stage]
            checkpoint, done["from"] = base["checkpoint"], base["checkpoint"]
            train, held = self.finetune_samples(demos, std, spec.std and spec.finetune)
            if spec.finetune:
                model = replace(cfg.model, action_text=spec.action_text, fusion=spec.fusion)
                out = self.store.path("checkpoints", f"{self.tag(k)}{name}.pt")
                if spec.kind == "bc":  # a new head on the pretrained encoders
                    model = replace(model, clip=replace(cfg.model.clip, pretrained=base["backbone"]))
                    checkpoint, done["history"] = out, self.train_bc(train, model, out, k)
                else:  # every weight of the pretrained CLIP-RT, its logit scale and bias included
                    checkpoint, done["history"] = self.train_cliprt(train, held, model, name, out,
                                                                    base["checkpoint"], k)  # fmt: skip
            done |= self.check(p + name, spec.kind, checkpoint, held)
        else:
            checkpoint = actions_file(cfg.actions)  # the random policy draws from the vocabulary alone
        bus = BusConfig.join(self.hub) if self.hub else None
        eval_cfg = replace(cfg.eval, telemetry=bool(self.hub), policy_seed=cfg.seed + k)
        record = self.store.path("eval", p + name) if cfg.eval.record else None
        trials, metrics = evaluate(checkpoint, spec.kind, eval_cfg, bus, self.tracker.run_id, record, name)
        self.store.write_jsonl(f"trials/{p}{name}", 0, trials, overwrite=True)  # this attempt's trials
        common, novel = (metrics.get(f"success/{f}", float("nan")) for f in ("common", "novel"))
        self.say(f"{p}{name}: common {common:.2f} novel {novel:.2f} {metrics['control_hz']:.1f} Hz")
        return {"checkpoint": str(checkpoint), **done, **metrics}

    def check(self, stage: str, kind: str, checkpoint: str, held: list[dict]) -> dict:
        """The offline check of the variant of ``stage``: its top-1 accuracy on the held-out steps
        beside the majority action's, with the paired interval, said in the log before the trials;
        the per-step outcomes go to ``outcomes/<stage>.json``. Returns its ``heldout/*`` metrics."""
        import ray

        from ela.sim.cliprt.actions import load_vocabulary
        from ela.workers.cliprt.offline import heldout_correct

        if not held:
            self.say(f"{stage}: offline check skipped: no held-out steps "
                     f"(learner.heldout_fraction={self.cfg.learner.heldout_fraction})")  # fmt: skip
            return {}
        ev = self.cfg.eval
        task = ray.remote(num_cpus=ev.cpus_per_actor, num_gpus=ev.gpus_per_actor)(heldout_correct)
        batch = self.cfg.learner.eval_batch_size
        correct = ray.get(task.remote(checkpoint, kind, held, ev.device, batch, ev.threads))
        self.store.write_json(f"outcomes/{stage}.json", {"heldout": correct})
        majority = self.store.read_json(HELDOUT)["majority"]
        actions = len(load_vocabulary(self.cfg.actions))
        row, line = offline_check(stage.rsplit("/", 1)[-1], correct, majority, actions, seed=self.cfg.seed)
        self.say(f"{stage}: {line}")
        f = row.finding
        return {"heldout/accuracy": row.mean_a, "heldout/majority": row.mean_b, "heldout/margin": f.effect,
                "heldout/margin_low": f.low, "heldout/margin_high": f.high, "heldout/steps": f.n}  # fmt: skip

    def train_cliprt(
        self,
        samples: list[dict],
        held: list[dict],
        model: CLIPRTConfig,
        name: str,
        out: str,
        init: str,
        k: int,
    ) -> tuple[str, list]:
        from ela.sim.cliprt.actions import load_vocabulary
        from ela.workers.cliprt.learner import train_cliprt

        cfg, ray_train = self.cfg.learner, self.store.path("ray_train")
        learner = replace(cfg, storage_path=ray_train, name=self.tag(k) + name, init_checkpoint=init,
                          seed=cfg.seed + k)  # fmt: skip
        vocabulary = load_vocabulary(self.cfg.actions)
        result = train_cliprt(
            samples,
            vocabulary,
            model,
            learner,
            heldout=held,
            out_path=out,
            progress=self._progress(self.tag(k) + name),
            majority=self.state["heldout"].get("majority_accuracy"),  # the offline check's, on the demos
        )
        return result.checkpoint, result.history

    def _progress(self, name: str) -> dict:
        """Where a learner publishes its epochs: this driver's bus, under the training's name."""
        return {"hub": self.hub, "run_id": self.tracker.run_id, "name": name}

    def train_bc(self, samples: list[dict], model: CLIPRTConfig, out: str, k: int = 0) -> list[dict]:
        import ray

        from ela.sim.cliprt.actions import load_vocabulary

        actions = load_vocabulary(self.cfg.actions).records()  # the head's classes, stored with it
        cfg = replace(self.cfg.bc, seed=self.cfg.bc.seed + k)
        task = ray.remote(num_cpus=cfg.threads, num_gpus=cfg.gpus)(_bc_task)
        progress = self._progress(self.tag(k) + "bc")
        return ray.get(task.remote(samples, BCConfig(encoder=model), cfg, out, actions, progress))


def actions_file(actions: str) -> str:
    """The actions file the random policy draws from: ``actions`` (the config key) as an absolute
    path, or "" for the shipped one (each evaluator reads its own copy)."""
    return str(Path(actions).expanduser().resolve()) if actions else ""


def _bc_task(
    samples: list[dict],
    model_cfg: BCConfig,
    cfg: BCTrainConfig,
    out: str,
    actions: list[dict],
    progress: dict,
) -> list[dict]:
    """Train BC in a Ray task; each epoch goes to the driver's bus (``progress``: ``_progress``)."""
    from ela.models.cliprt.bc import train_and_save_bc
    from ela.platform.progress import epochs_reported_to
    from ela.workers.cliprt.learner import epoch_progress
    from ela.workers.cliprt.samples import ImageLoader

    sink = epoch_progress(progress, cfg.epochs)  # as CLIP-RT's own learner publishes its epochs
    try:
        with epochs_reported_to(sink):
            return train_and_save_bc(samples, model_cfg, cfg, out, ImageLoader(), actions=actions)
    finally:
        sink.close()
