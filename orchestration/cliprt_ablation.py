"""The CLIP-RT ablation study (PAPER.md §5.4-5.5, Fig. 5.26) as one job:

    ray job submit --address "$(ela cluster address)" --working-dir . \
        --runtime-env-json "$(ela cluster runtime-env)" -- \
        python orchestration/cliprt_ablation.py [key=value ...]

Stages: collect teleoperated demonstrations of the study's tasks (or read ``dataset=<index>``) → STD
augments each (3 extra trajectories) → broad pretraining data from the Common tasks (7-D actions
converted to language) → pretrain CLIP-RT (``pretrain``) and, for CLIP-RT-Action, pretrain it on the
same data with opaque supervision (``pretrain_action``) → for each variant, finetune from its
pretraining checkpoint (every weight, the logit scale and bias) and evaluate in closed loop:

    cliprt          pretrained, finetuned on teleoperation + STD data
    cliprt_action   the same with actions as opaque tokens ("action 17"), in pretraining too
    cliprt_passive  the same as cliprt without STD (teleoperation only)
    cliprt_zero     pretraining only (the pretrain checkpoint itself)
    bc              the pretrained encoders with a classifier head over the 50 ids (models/cliprt/bc.py)

Each stage and each variant is an MLflow run nested under the study's run; a variant logs
``success/<family>/<task>``, ``success/common``, ``success/novel``, ``control_hz`` and its training
curves (``train/*`` per epoch). The study's run gets the Fig. 5.26 chart and the summary table.
State lives in the run store's ``state.json``; ``resume=<run_id>`` continues after the last finished
stage. A pretraining stage runs only when a chosen variant starts from it.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any

from ela.models.cliprt.bc import BCConfig, BCTrainConfig
from ela.models.cliprt.model import CLIPRTConfig
from ela.platform.bus import BusConfig
from ela.sim.tasks import TASKS
from ela.workers.cliprt.collect import CollectConfig
from ela.workers.cliprt.evaluator import EvalConfig
from ela.workers.cliprt.learner import LearnerConfig
from ela.workers.cliprt.pretrain_data import PretrainDataConfig
from ela.workers.cliprt.std import StdRunConfig


@dataclass(frozen=True)
class Variant:
    kind: str  # "cliprt" (match language actions) or "bc" (classifier head)
    action_text: str = "language"  # "opaque" for CLIP-RT-Action
    finetune: bool = True  # False: evaluate the pretrained model as is (CLIP-RT-Zero)
    std: bool = True  # finetune on STD data too (False: CLIP-RT-Passive)

    @property
    def pretrain_stage(self) -> str:
        """The pretraining stage this variant starts from: the one with its own action text."""
        return PRETRAIN_STAGES[self.action_text]


PRETRAIN_STAGES = {"language": "pretrain", "opaque": "pretrain_action"}  # action_text -> its stage


VARIANTS = {
    "cliprt": Variant("cliprt"),
    "cliprt_action": Variant("cliprt", action_text="opaque"),
    "cliprt_passive": Variant("cliprt", std=False),
    "cliprt_zero": Variant("cliprt", finetune=False),
    "bc": Variant("bc"),
}


@dataclass
class CliprtAblationConfig:
    preset: str = "default"  # orchestration/cliprt/conf/<preset>.yaml, merged under the command line
    resume: str = ""  # the MLflow run id of an interrupted study to continue
    experiment: str = "cliprt"  # MLflow experiment
    tasks: list[str] = field(
        default_factory=lambda: list(TASKS)
    )  # collected and evaluated (sets collect/eval)
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))  # names in VARIANTS
    image_size: int = 128  # px of every observation (sets collect, std, pretrain and eval image sizes)
    dataset: str = ""  # an existing dataset index (workers/cliprt/collect.py layout) instead of collecting
    collect: CollectConfig = field(default_factory=CollectConfig)  # teleoperated demonstrations
    std: StdRunConfig = field(default_factory=StdRunConfig)  # the STD fleet
    pretrain: PretrainDataConfig = field(default_factory=PretrainDataConfig)  # broad data
    pretrain_actors: int = 2  # actors writing the broad data
    model: CLIPRTConfig = field(default_factory=CLIPRTConfig)  # the CLIP-RT model (backbone, action text)
    pretrain_learner: LearnerConfig = field(default_factory=LearnerConfig)  # pretraining on broad data
    learner: LearnerConfig = field(default_factory=LearnerConfig)  # finetuning (init_checkpoint: per variant)
    bc: BCTrainConfig = field(default_factory=BCTrainConfig)  # the BC head's training loop
    eval: EvalConfig = field(default_factory=EvalConfig)  # closed-loop trials (tasks follow `tasks`)
    bus: BusConfig = field(default_factory=BusConfig)  # the driver's zenoh session (the hub)
    telemetry: bool = True  # publish progress and evaluation telemetry on the bus
    seed: int = 0  # learners and the BC head


def resolve(cfg: CliprtAblationConfig) -> CliprtAblationConfig:
    """Check names and push ``tasks`` and ``image_size`` into the sub-configs."""
    for name in cfg.tasks:
        if name not in TASKS:
            raise ValueError(f"tasks: unknown task {name!r}; known tasks: {sorted(TASKS)}")
    for name in cfg.variants:
        if name not in VARIANTS:
            raise ValueError(f"variants: unknown variant {name!r}; known: {list(VARIANTS)}")
    size = cfg.image_size
    return replace(
        cfg,
        collect=replace(cfg.collect, tasks=list(cfg.tasks), image_size=size),
        std=replace(cfg.std, image_size=size),
        pretrain=replace(cfg.pretrain, image_size=size),
        eval=replace(cfg.eval, tasks=list(cfg.tasks), image_size=size),
        learner=replace(cfg.learner, seed=cfg.seed),
        pretrain_learner=replace(cfg.pretrain_learner, seed=cfg.seed),
        bc=replace(cfg.bc, seed=cfg.seed),
    )


def parse(argv: list[str]) -> CliprtAblationConfig:
    """The preset named by ``preset=…`` (default: default) merged with the other overrides."""
    from ela.platform.config import load_config, preset_path

    preset = next((a.split("=", 1)[1] for a in argv if a.startswith("preset=")), "default")
    return resolve(
        load_config(CliprtAblationConfig, preset_path("cliprt", preset), [*argv, f"preset={preset}"])
    )


class CliprtStudy:
    """The study's stages; each result is kept in the run store's state.json (see the module docstring)."""

    def __init__(self, cfg: CliprtAblationConfig):
        from ela.platform.bus import open_bus
        from ela.platform.cluster import connect
        from ela.platform.store import RunStore
        from ela.platform.tracking import Tracker

        self.cfg = cfg
        connect(local_ok=True, log_to_driver=False)
        self.tracker = Tracker(cfg.experiment, run_id=cfg.resume or None, run_name=f"cliprt-{cfg.preset}")
        self.store = RunStore(self.tracker.run_id)
        self.state: dict[str, Any] = self.store.read_json("state.json", default={}) or {}
        self.bus = open_bus(cfg.bus, enabled=cfg.telemetry)
        self.hub = cfg.bus.listen[0] if cfg.telemetry and cfg.bus.listen else None
        self.say(f"run {self.tracker.run_id} in {self.store.root}" + (" (resumed)" if cfg.resume else ""))

    def __enter__(self) -> CliprtStudy:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.bus.close()
        status = "FINISHED" if exc_type is None else "KILLED" if exc_type is KeyboardInterrupt else "FAILED"
        self.tracker.end(status)

    def say(self, text: str, **fields: Any) -> None:
        """A progress line on stdout (the job log) and on the bus."""
        from ela.platform.bus import telemetry_key

        print(f"[cliprt] {text}", flush=True)
        self.bus.publish_json(
            telemetry_key(self.tracker.run_id, "driver", "cliprt", "progress"), {"text": text, **fields}
        )

    def stage(self, name: str, fn, curves: bool = False) -> dict:
        """Run ``fn`` as the nested MLflow run ``name`` unless a previous attempt finished it."""
        if name in self.state:
            self.say(f"{name}: done earlier, skipped")
            return self.state[name]
        self.say(f"{name}: started")
        start = time.perf_counter()
        with self.tracker.stage(name):
            result = fn()
            for row in result.pop("history", []):  # training curves, one step per epoch
                scalars = {
                    f"train/{k}": v for k, v in row.items() if isinstance(v, int | float) and k != "epoch"
                }
                self.tracker.log_metrics(scalars, step=int(row.get("epoch", 0)))
            result["seconds"] = round(time.perf_counter() - start, 2)
            self.tracker.log_metrics({k: v for k, v in result.items() if isinstance(v, int | float)})
        self.state[name] = result
        self.store.write_json("state.json", self.state)
        self.say(f"{name}: finished in {result['seconds']:.1f} s")
        return result

    # ---------------------------------------------------------------- the study

    def run(self) -> dict[str, dict]:
        from ela.orchestration.cliprt.report import log_report, task_order

        cfg = self.cfg
        if not cfg.resume:
            self.tracker.log_config(cfg)
        demos = self.stage("collect", self.collect)
        needs_std = any(VARIANTS[v].std and VARIANTS[v].finetune for v in cfg.variants)
        std = self.stage("std", lambda: self.augment(demos["index"])) if needs_std else {}
        self.stage("pretrain_data", self.pretrain_data)
        pretrained = {}
        for text, stage in PRETRAIN_STAGES.items():
            if any(VARIANTS[v].action_text == text for v in cfg.variants):
                pretrained[stage] = self.stage(stage, lambda t=text, s=stage: self.pretrain_model(t, s))
        results = {}
        for name in cfg.variants:
            results[name] = self.stage(name, lambda name=name: self.variant(name, demos, std, pretrained))
        order = task_order(list(cfg.tasks), demos.get("lengths", {}))
        if "report" not in self.state:
            log_report(self.tracker, results, order, self.say)
            self.state["report"] = {"tasks": order}
            self.store.write_json("state.json", self.state)
        return results

    def collect(self) -> dict:
        """Teleoperated demonstrations (or the given dataset index, checked); mean steps per task."""
        from ela.workers.cliprt.collect import collect_dataset, load_dataset, read_index

        index = self.cfg.dataset
        if not index:
            index, _ = collect_dataset(self.cfg.collect, self.store)
        samples = load_dataset(index, images="ref")  # a record pointing at missing episodes raises here
        records = read_index(index)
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
        from ela.workers.fleet import run_fleet

        cfg, stage = self.cfg.pretrain, "pretrain_data"
        actor = pretrain_data_actor()
        run_fleet(lambda slot: actor.remote(self.store, cfg, stage), "shard", range(len(cfg.tasks)),
                  self.cfg.pretrain_actors, is_done=lambda i: self.store.is_done(stage, i))  # fmt: skip
        return {"shards": len(cfg.tasks), "samples": len(self._broad())}

    def _broad(self) -> list[dict]:
        from ela.workers.cliprt.pretrain_data import read_sample_shards

        return read_sample_shards(self.store, "pretrain_data", list(range(len(self.cfg.pretrain.tasks))))

    def pretrain_model(self, action_text: str, name: str) -> dict:
        """CLIP-RT pretrained on the broad data with ``action_text`` supervision (opaque: "action 17"
        for the converted actions); with language, also its backbone alone, for BC to start from."""
        from ela.models.clip.model import save_checkpoint
        from ela.models.cliprt.model import load_cliprt
        from ela.orchestration.commands.pretrain_clip import resolve_clip
        from ela.sim.cliprt.actions import Vocabulary
        from ela.workers.cliprt.learner import train_cliprt

        learner = replace(self.cfg.pretrain_learner, storage_path=self.store.path("ray_train"), name=name)
        out = self.store.path("checkpoints", f"{name}.pt")
        clip = resolve_clip(self.cfg.model.clip)  # "ela-sim" -> its file
        model_cfg = replace(self.cfg.model, clip=clip, action_text=action_text)
        result = train_cliprt(self._broad(), Vocabulary.default().texts, model_cfg, learner, out_path=out)
        done = {"checkpoint": result.checkpoint, "history": result.history, **_scalars(result.metrics)}
        if action_text == "language":
            model = load_cliprt(result.checkpoint)
            done["backbone"] = self.store.path("checkpoints", f"{name}-backbone.pt")
            save_checkpoint(model.clip, model.cfg.clip, done["backbone"], meta={"from": result.checkpoint})
        return done

    def finetune_samples(self, demos: dict, std: dict, with_std: bool) -> list[dict]:
        from ela.workers.cliprt.collect import load_dataset

        samples = load_dataset(demos["index"], images="ref")
        if with_std:
            samples += load_dataset(std["index"], images="ref")
        return samples

    def variant(self, name: str, demos: dict, std: dict, pretrained: dict[str, dict]) -> dict:
        """Finetune (unless Zero) from the variant's pretraining stage and evaluate; metrics and curves."""
        from ela.workers.cliprt.evaluator import evaluate

        spec, cfg = VARIANTS[name], self.cfg
        base = pretrained[spec.pretrain_stage]
        checkpoint, history = base["checkpoint"], []
        if spec.finetune:
            samples = self.finetune_samples(demos, std, spec.std)
            model = replace(cfg.model, action_text=spec.action_text)
            out = self.store.path("checkpoints", f"{name}.pt")
            if spec.kind == "bc":  # a new head on the pretrained encoders
                model = replace(model, clip=replace(cfg.model.clip, pretrained=base["backbone"]))
                checkpoint, history = out, self.train_bc(samples, model, out)
            else:  # every weight of the pretrained CLIP-RT, its logit scale and bias included
                checkpoint, history = self.train_cliprt(samples, model, name, out, base["checkpoint"])
        bus = BusConfig.join(self.hub) if self.hub else None
        eval_cfg = replace(cfg.eval, telemetry=bool(self.hub))
        record = self.store.path("eval", name) if cfg.eval.record else None
        trials, metrics = evaluate(checkpoint, spec.kind, eval_cfg, bus, self.tracker.run_id, record, name)
        self.store.write_jsonl(f"trials/{name}", 0, trials)
        common, novel = (metrics.get(f"success/{f}", float("nan")) for f in ("common", "novel"))
        self.say(f"{name}: common {common:.2f} novel {novel:.2f} {metrics['control_hz']:.1f} Hz")
        return {"checkpoint": str(checkpoint), "from": base["checkpoint"], "history": history, **metrics}

    def train_cliprt(
        self, samples: list[dict], model: CLIPRTConfig, name: str, out: str, init: str
    ) -> tuple[str, list]:
        from ela.sim.cliprt.actions import Vocabulary
        from ela.workers.cliprt.learner import train_cliprt

        ray_train = self.store.path("ray_train")
        learner = replace(self.cfg.learner, storage_path=ray_train, name=name, init_checkpoint=init)
        result = train_cliprt(samples, Vocabulary.default().texts, model, learner, out_path=out)
        return result.checkpoint, result.history

    def train_bc(self, samples: list[dict], model: CLIPRTConfig, out: str) -> list[dict]:
        import ray

        task = ray.remote(num_cpus=self.cfg.bc.threads, num_gpus=self.cfg.bc.gpus)(_bc_task)
        return ray.get(task.remote(samples, BCConfig(encoder=model), self.cfg.bc, out))


def _bc_task(samples: list[dict], model_cfg: BCConfig, cfg: BCTrainConfig, out: str) -> list[dict]:
    from ela.models.cliprt.bc import train_and_save_bc
    from ela.workers.cliprt.samples import ImageLoader

    return train_and_save_bc(samples, model_cfg, cfg, out, ImageLoader())


def _scalars(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if isinstance(v, int | float) and not isinstance(v, bool)}


def main(argv: list[str] | None = None) -> int:
    cfg = parse(list(sys.argv[1:] if argv is None else argv))
    with CliprtStudy(cfg) as study:
        study.run()
    return 0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("overrides", nargs="*", help="key=value config overrides (e.g. preset=smoke)")


def run(args: argparse.Namespace) -> int:
    return main(list(args.overrides))


if __name__ == "__main__":
    sys.exit(main())
