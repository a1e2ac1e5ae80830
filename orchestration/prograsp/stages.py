"""The stages of the PROGrasp job (see prograsp_eval.py): each a method whose result is kept in the
run's ``state.json`` and whose MLflow run is nested under the job's, so a resumed job skips what
finished. Per-record evaluation rows and online episodes live in the run store (``eval/<split>`` and
``online/episodes`` shards), so a resumed stage skips the shards that finished."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import ray
import torch
from rich.console import Console

from ela.orchestration.prograsp.report import (
    accuracy_table,
    answer_shares,
    answers_table,
    efficiency_table,
    metric_name,
    online_metrics,
    online_table,
    split_results,
    sweep,
    sweep_figure,
)
from ela.orchestration.prograsp_eval import PrograspEvalConfig
from ela.platform.cluster import connect
from ela.platform.imdial import read_split
from ela.platform.store import RunStore
from ela.platform.tracking import Tracker
from ela.workers.fleet import run_fleet
from ela.workers.prograsp.evaluator import PrograspEvalActor, split_files
from ela.workers.prograsp.online import METHODS as ONLINE_METHODS
from ela.workers.prograsp.online import OnlineConfig, summarize
from ela.workers.prograsp.online_actors import STAGE as ONLINE_STAGE
from ela.workers.prograsp.online_actors import PrograspOnlineActor
from ela.workers.prograsp.train import MODULES, encode_split_task, train_module_task

EVAL_SPLITS = ("val", "test-seen", "test-unseen", "test-cluttered")
ONLINE_NAMES = dict(zip(ONLINE_METHODS, ("SilentGrasp", "LiteralGrasp", "PROGrasp"), strict=True))


@ray.remote(num_cpus=1, max_retries=1, max_calls=1)  # a fresh process: MuJoCo's EGL context goes with it
def generate_split(out_dir: str, split: str, n: int, seed: int, image_size: int) -> str:
    """One IM-Dial-sim split (JSON, PNGs, scenes) under ``out_dir``; returns the split file."""
    from ela.sim.prograsp.imdial_sim import generate_imdial_sim

    return str(generate_imdial_sim(out_dir, {split: n}, seed=seed, image_size=image_size)[split])


class PrograspJob:
    def __init__(self, cfg: PrograspEvalConfig):
        self.cfg = cfg
        connect(local_ok=True, log_to_driver=False)
        self.tracker = Tracker(cfg.experiment, run_id=cfg.resume or None, run_name=f"prograsp-{cfg.preset}")
        self.store = RunStore(self.tracker.run_id)
        self.state: dict[str, Any] = self.store.read_json("state.json", default={}) or {}
        self.say(f"run {self.tracker.run_id} in {self.store.root}" + (" (resumed)" if cfg.resume else ""))

    def __enter__(self) -> PrograspJob:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        status = "FINISHED" if exc_type is None else "KILLED" if exc_type is KeyboardInterrupt else "FAILED"
        self.tracker.end(status)

    def say(self, text: str) -> None:
        print(f"[prograsp] {text}", flush=True)

    def stage(self, name: str, fn: Callable[[], dict], params: dict | None = None) -> dict:
        """Run ``fn`` as the nested MLflow run ``name`` unless a previous attempt finished it."""
        if name in self.state:
            self.say(f"{name}: done earlier, skipped")
            return self.state[name]
        self.say(f"{name}: started")
        start = time.perf_counter()
        with self.tracker.stage(name, params):
            result = fn()
            result["seconds"] = round(time.perf_counter() - start, 2)
            self.tracker.log_metrics(
                {metric_name(k): v for k, v in result.items() if isinstance(v, int | float)}
            )
        self.state[name] = result
        self.store.write_json("state.json", self.state)
        self.say(f"{name}: finished in {result['seconds']:.1f} s")
        return result

    def split_path(self, split: str) -> str:
        return self.state["data"][split]

    def features_path(self, split: str) -> str:
        return self.store.path("features", f"{split}.pt")

    # ---------------------------------------------------------------- the job

    def run(self) -> None:
        if not self.cfg.resume:
            self.tracker.log_config(self.cfg)
        self.stage("data", self.generate)
        clip = self.stage("clip", self.clip_checkpoint)["checkpoint"]
        self.stage("features", lambda: self.encode(clip))
        ckpts = self.stage("train", lambda: self.train(clip))
        self.stage("evaluate", lambda: self.evaluate(clip, ckpts))
        results = {s: self.stage(f"eval-{s}", lambda s=s: self.summarize(s)) for s in self.splits()}
        if "val" in results:
            self.stage("sweep", self.sweep)
        online = None
        if self.cfg.online.episodes > 0:
            online = self.stage("online", lambda: self.online(clip, ckpts))["methods"]
        answers = {s: r["answers"] for s, r in results.items() if "answers" in r}
        self.report({s: r["methods"] for s, r in results.items()}, online, answers)

    def splits(self) -> list[str]:
        return [s for s in EVAL_SPLITS if self.cfg.sizes.as_splits()[s] > 0]

    def generate(self) -> dict:
        """IM-Dial-sim's split files, generated into the run (one task per split) or from ``data_dir``."""
        sizes = {s: n for s, n in self.cfg.sizes.as_splits().items() if n > 0}
        if self.cfg.data_dir:
            return {s: split_files(self.cfg.data_dir, s) for s in sizes}
        out = self.store.path("imdial")
        refs = {
            s: generate_split.remote(out, s, n, self.cfg.seed, self.cfg.image_size) for s, n in sizes.items()
        }
        return {s: ray.get(r) for s, r in refs.items()}

    def clip_checkpoint(self) -> dict:
        """The sim-pretrained tiny CLIP when ``clip_pretrain``, else ``clip`` as configured (a tag, a
        file or a seeded random init) saved into the run."""
        from ela.models.clip.model import create_clip, save_checkpoint

        if self.cfg.clip_pretrain and not self.cfg.clip.pretrained:
            from ela.orchestration.commands.pretrain_clip import PretrainConfig, ensure_pretrained_clip

            cached = ensure_pretrained_clip(PretrainConfig(clip=replace(self.cfg.clip, device="cpu")))
            path = self.store.path("checkpoints", "clip.pt")  # beside the modules: one folder has them all
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(cached, path)
            return {"checkpoint": path, "pretrained_from": str(cached)}
        torch.manual_seed(self.cfg.seed)
        model, _, _ = create_clip(self.cfg.clip)
        return {
            "checkpoint": str(
                save_checkpoint(model, self.cfg.clip, self.store.path("checkpoints", "clip.pt"))
            )
        }

    def encode(self, clip: str) -> dict:
        splits = ["train", *self.splits()]
        refs = [encode_split_task.remote(self.split_path(s), clip, self.features_path(s), self.cfg.features)
                for s in splits]  # fmt: skip
        return {f"crops_{s}": r["crops"] for s, r in zip(splits, ray.get(refs), strict=True)}

    def train(self, clip: str) -> dict:
        """VG, Q-gen and A-int at once (one task each); each module's metrics in its own nested run."""
        cfg = replace(self.cfg.train, seed=self.cfg.seed)
        paths = {m: self.store.path("checkpoints", f"{m}.pt") for m in MODULES}
        refs = {m: train_module_task.remote(m, cfg, self.split_path("train"), self.features_path("train"),
                                            clip, paths[m]) for m in MODULES}  # fmt: skip
        out = {}
        for module, ref in refs.items():
            metrics = ray.get(ref)
            with self.tracker.stage(module):
                self.tracker.log_metrics(metrics)
            self.say(f"train {module}: {metrics}")
            out[module] = paths[module]
        return out

    def evaluate(self, clip: str, ckpts: dict) -> dict:
        """Every split's records through Algorithm 1 on a fleet of evaluation actors, shard by shard."""
        jobs = []
        for split in self.splits():
            _, records = read_split(self.split_path(split))
            ids = [r.id for r in records]
            for k, i in enumerate(range(0, len(ids), self.cfg.shard_size)):
                jobs.append(
                    (
                        split,
                        k,
                        self.split_path(split),
                        self.features_path(split),
                        ids[i : i + self.cfg.shard_size],
                    )
                )
        cfg = replace(self.cfg.eval, seed=self.cfg.seed)
        args = (self.store, clip, ckpts["vg"], ckpts["qgen"], ckpts["aint"], cfg)

        def progress(index, result, finished, total):
            self.say(f"evaluate: {finished}/{total} shards")

        def done(k: int) -> bool:
            return self.store.is_done(f"eval/{jobs[k][0]}", jobs[k][1])

        make = lambda slot: PrograspEvalActor.remote(*args)  # noqa: E731
        shards = list(range(len(jobs)))
        report = run_fleet(
            make, "evaluate_shard", shards, self.cfg.actors, done, lambda k: jobs[k], on_result=progress
        )
        return {"shards": len(jobs), "restarts": report.restarts}

    def rows(self, split: str) -> list[dict]:
        return list(self.store.iter_jsonl(f"eval/{split}"))

    def summarize(self, split: str) -> dict:
        """One split's Table 4.1 / 4.4 numbers; each method is a run nested under the split's run."""
        rows = self.rows(split)
        methods = split_results(rows, self.cfg.eval.rounds, self.cfg.lam)
        for method, metrics in methods.items():
            with self.tracker.stage(method, {"split": split, "T": self.cfg.eval.rounds}):
                self.tracker.log_metrics({metric_name(k): v for k, v in metrics.items()})
        answers = answer_shares(rows)
        self.tracker.log_metrics({f"answers_{k}": v for k, v in answers.items()})
        self.tracker.log_text(_dialogs_text(rows[:10], self.cfg.lam), f"samples/{split}.txt")
        return {"records": len(rows), "methods": methods, "answers": answers}

    def sweep(self) -> dict:
        """Fig. 4.5 on val: Acc@0.9 over λ for T = 1..eval.rounds, with the upper bound per T."""
        Ts = list(range(1, self.cfg.eval.rounds + 1))
        result = sweep(self.rows("val"), self.cfg.sweep_lams, Ts)
        for T in Ts:
            for k, lam in enumerate(result["lams"]):
                self.tracker.log_metrics(
                    {f"acc_at_0.9_T{T}": result["acc"][T][k]}, step=int(round(100 * lam))
                )
            self.tracker.log_metrics({f"upper_bound_T{T}": result["upper"][T]})
        fig = sweep_figure(result)
        self.tracker.log_figure(fig, "report/fig4_5_sweep.png")
        plt.close(fig)
        return {"acc": {str(T): v for T, v in result["acc"].items()}, "lams": result["lams"],
                "upper": {str(T): v for T, v in result["upper"].items()}}  # fmt: skip

    def online(self, clip: str, ckpts: dict) -> dict:
        """Table 4.5: every method grasps the first ``online.episodes`` test-seen scenes on a fleet of
        online actors, the last ``online.non_ambiguous`` of them reduced to the target as the only
        candidate; each method's figures in a run nested under this stage's."""
        n = self.cfg.online.episodes
        split = self.split_path("test-seen")
        _, records = read_split(split)
        if n > len(records):
            raise ValueError(f"online.episodes={n}: {split} has only {len(records)} records")
        single = round(n * self.cfg.online.non_ambiguous)
        jobs = [
            (i, split, records[i].id, i >= n - single, self.cfg.eval.rounds, self.cfg.lam) for i in range(n)
        ]
        cfg = replace(self.cfg.eval, seed=self.cfg.seed)
        online = OnlineConfig(image_size=self.cfg.image_size)
        args = (self.store, clip, ckpts["vg"], ckpts["qgen"], ckpts["aint"], cfg, self.cfg.features, online,
                self.cfg.grasp)  # fmt: skip

        def progress(index, result, finished, total):
            self.say(f"online: {finished}/{total} scenes")

        make = lambda slot: PrograspOnlineActor.remote(*args)  # noqa: E731
        report = run_fleet(make, "run_scene", list(range(n)), self.cfg.actors,
                           lambda k: self.store.is_done(ONLINE_STAGE, k), lambda k: jobs[k],
                           on_result=progress)  # fmt: skip
        rows = [r for r in self.store.iter_jsonl(ONLINE_STAGE) if r["index"] < n]
        methods = {}
        for method, name in ONLINE_NAMES.items():
            methods[name] = summarize([r for r in rows if r["method"] == method])
            params = {"episodes": n, "non_ambiguous_scenes": single}
            if method != "silent":  # SilentGrasp asks nothing: neither T nor λ applies
                params.update(T=cfg.rounds, lam=0.0 if method == "literal" else self.cfg.lam)
            with self.tracker.stage(name, params):
                self.tracker.log_metrics(online_metrics(methods[name]))
        self.tracker.log_text(_episodes_text(rows), "samples/online.txt")
        return {
            "episodes": n,
            "non_ambiguous_scenes": single,
            "restarts": report.restarts,
            "methods": methods,
        }

    def report(self, results: dict[str, dict], online: dict[str, dict] | None = None,
               answers: dict[str, dict] | None = None) -> None:  # fmt: skip
        """Print Tables 4.1, 4.4 and 4.5 (rich) and log them to the job's run with the headline metrics."""
        console = Console(record=True, width=150)
        T, lam = self.cfg.eval.rounds, self.cfg.lam
        console.print(accuracy_table(results, f"Target discovery (Table 4.1): Acc@IoU, T = {T}, λ = {lam}"))
        console.print(efficiency_table(results, T))
        if answers:
            console.print(answers_table(answers))
        if online:
            console.print(online_table(online, T, lam))
        self.tracker.log_text(console.export_text(), "report/tables.txt")
        for split, methods in results.items():
            for method in ("PROGrasp", "LiteralGrasp"):
                if method in methods:
                    self.tracker.log_metrics({f"{split}_{method}_acc_at_0.5": methods[method]["acc@0.5"]})
        for method, figures in (online or {}).items():
            self.tracker.log_metrics({f"online_{method}_{k}": v for k, v in online_metrics(figures).items()
                                      if k in ("discovery", "grasp_success")})  # fmt: skip


def _episodes_text(rows: list[dict]) -> str:
    """One block per online episode: method, dialog, chosen box and the grasp's outcome."""
    lines = []
    for r in sorted(rows, key=lambda r: (r["index"], ONLINE_METHODS.index(r["method"]))):
        kind = "ambiguous" if r["ambiguous"] else "non-ambiguous"
        lines.append(f"{r['id']} ({kind}) {ONLINE_NAMES[r['method']]}: {r['dialog'][0]}")
        lines += [f"  Q: {q}  A: {a}" for q, a in zip(r["dialog"][1::2], r["dialog"][2::2], strict=False)]
        lines.append(f"  -> IoU {r['iou']:.2f}, discovered {r['discovered']}, grasp {r['grasp_success']}"
                     + (f" ({'; '.join(r['grasp_reasons'])})" if r["grasp_reasons"] else ""))  # fmt: skip
    return "\n".join(lines)


def _dialogs_text(rows: list[dict], lam: float) -> str:
    from ela.orchestration.prograsp.report import chosen_box

    lines = []
    for row in rows:
        lines.append(f"{row['id']}: target {row['target']}")
        for rnd in row["rounds"]:
            lines.append(
                f"  Q{rnd['round']}: {rnd['question']}  A: {rnd['answer']}  -> {chosen_box(rnd, lam)}"
            )
    return "\n".join(lines)
