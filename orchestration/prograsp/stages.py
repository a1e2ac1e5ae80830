"""The stages of the PROGrasp job (see prograsp_eval.py) on the staged-job base (orchestration/job.py):
each a method whose result is kept in the run's ``state.json`` and whose MLflow run is nested under
the job's, so a resumed job skips what finished. Per-record evaluation rows and online episodes live
in the run store (``eval/<split>`` and ``online/episodes`` shards), so a resumed stage skips the shards
that finished.

Training seeds (``seeds=N``): the data, the CLIP and the features are made once; each seed k trains
the modules with seed ``seed + k`` and runs the offline check, the evaluation and the online episodes
with them. The first seed's stages, checkpoints and shards have the plain names (``train``,
``checkpoints/vg.pt``, ``eval/<split>``); seed k >= 1 runs inside stage ``seed<k>`` with its own
(``seed1/train``, ``checkpoints/seed1/vg.pt``, ``eval/seed1/<split>``, ``online/seed1/episodes``).
Every seed's per-unit outcomes go to ``outcomes/[seed<k>/]{<split>,online,check}.json``, and the
report pools them into the findings (orchestration/prograsp/findings.py)."""

from __future__ import annotations

import json
from dataclasses import replace

import matplotlib.pyplot as plt
import numpy as np
import ray
from rich.console import Console

from ela.orchestration.commands.pretrain_clip import clip_checkpoint
from ela.orchestration.findings import FindingsReport
from ela.orchestration.job import StagedJob
from ela.orchestration.prograsp.config import EVAL_SPLITS, SIZE_KEYS, PrograspEvalConfig, module_params
from ela.orchestration.prograsp.findings import check_text, prograsp_findings
from ela.orchestration.prograsp.report import (
    ONLINE_NAMES,
    PRAGMATIC,
    accuracy_table,
    answer_shares,
    answers_table,
    efficiency_table,
    online_metrics,
    online_outcomes,
    online_table,
    record_outcomes,
    split_results,
    sweep,
    sweep_figure,
)
from ela.platform.imdial import read_split
from ela.workers.prograsp.evaluator import PrograspEvalActor, check_split_task, split_files
from ela.workers.prograsp.features import encode_split_task
from ela.workers.prograsp.online import METHODS as ONLINE_METHODS
from ela.workers.prograsp.online import OnlineConfig, summarize
from ela.workers.prograsp.online_actors import STAGE as ONLINE_STAGE
from ela.workers.prograsp.online_actors import PrograspOnlineActor
from ela.workers.prograsp.train import MODULES, train_module_task


@ray.remote(num_cpus=1, max_retries=1, max_calls=1)  # a fresh process: MuJoCo's EGL context goes with it
def generate_split(out_dir: str, split: str, n: int, seed: int, image_size: int) -> str:
    """One IM-Dial-sim split (JSON, PNGs, scenes) under ``out_dir``; returns the split file."""
    from ela.sim.prograsp.imdial_sim import generate_imdial_sim

    return str(generate_imdial_sim(out_dir, {split: n}, seed=seed, image_size=image_size)[split])


class PrograspJob(StagedJob):
    name = "prograsp"
    cfg: PrograspEvalConfig
    findings_text: str = ""  # the findings table, printed last (after the stage summary)

    def split_path(self, split: str) -> str:
        return self.state["data"][split]

    def features_path(self, split: str) -> str:
        return self.store.path("features", f"{split}.pt")

    @staticmethod
    def prefix(k: int) -> str:
        """What seed ``k``'s stage, checkpoint, shard and outcome names start with ("" for the first)."""
        return f"seed{k}/" if k else ""

    def eval_stage(self, k: int) -> str:
        """The run store's stage of seed ``k``'s evaluation shards (``eval/<split>`` below it)."""
        return f"eval/seed{k}" if k else "eval"

    def online_stage(self, k: int) -> str:
        return f"online/seed{k}/episodes" if k else ONLINE_STAGE

    # ---------------------------------------------------------------- the job

    def stages(self) -> tuple[dict, dict | None, dict]:
        """The plan of prograsp_eval.py's docstring; returns what ``report`` tabulates."""
        self.stage("data", self.generate)
        clip_path = self.store.path("checkpoints", "clip.pt")  # beside the modules: one folder has them all
        clip = self.stage("clip", lambda: clip_checkpoint(self.cfg.clip, clip_path, self.cfg.seed))
        clip = clip["checkpoint"]
        self.stage("features", lambda: self.encode(clip))
        tables = self.train_and_evaluate(0, clip)
        for k in range(1, self.cfg.seeds):  # the findings pool the seeds; the tables show the first
            self.stage(f"seed{k}", lambda k=k: self.another_seed(k, clip))
        return tables

    def another_seed(self, k: int, clip: str) -> dict:
        """Seed ``k`` >= 1 as stage ``seed<k>``, its own stages nested under it."""
        self.train_and_evaluate(k, clip)
        return {"seed": self.cfg.seed + k}

    def train_and_evaluate(self, k: int, clip: str) -> tuple[dict, dict | None, dict]:
        """Training seed ``k``'s stages: train → check → evaluate → eval-<split> (→ sweep, first seed
        only) → online; returns its tables (``report``'s input)."""
        p, seed = self.prefix(k), {"seed": self.cfg.seed + k}
        ckpts = self.stage(f"{p}train", lambda: self.train(clip, k), seed)
        if "val" in self.splits():
            self.stage(f"{p}check", lambda: self.check(clip, ckpts, k), seed)
        self.stage(f"{p}evaluate", lambda: self.evaluate(clip, ckpts, k), seed)
        results = {s: self.stage(f"{p}eval-{s}", lambda s=s: self.summarize(s, k), {"split": s, **seed})
                   for s in self.splits()}  # fmt: skip
        if k == 0 and "val" in results:
            self.stage("sweep", self.sweep, {"split": "val", "T": self.cfg.pragmatic.rounds})
        online = None
        if self.cfg.online.episodes > 0:
            online = self.stage(f"{p}online", lambda: self.online(clip, ckpts, k), seed)["methods"]
        answers = {s: r["answers"] for s, r in results.items() if "answers" in r}
        return {s: r["methods"] for s, r in results.items()}, online, answers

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

    def encode(self, clip: str) -> dict:
        splits = ["train", *self.splits()]
        refs = [encode_split_task.remote(self.split_path(s), clip, self.features_path(s), self.cfg.features)
                for s in splits]  # fmt: skip
        return {f"crops_{s}": r["crops"] for s, r in zip(splits, ray.get(refs), strict=True)}

    def train(self, clip: str, k: int = 0) -> dict:
        """VG, Q-gen and A-int of seed ``k`` at once (one task each, seed ``seed + k``); each module's
        params, metrics, per-epoch loss (``train/loss``) and checkpoint in its own nested run."""
        cfg = replace(self.cfg.train, seed=self.cfg.seed + k)
        paths = {m: self.store.path("checkpoints", f"{self.prefix(k)}{m}.pt") for m in MODULES}
        task = train_module_task.options(num_cpus=cfg.threads)  # the CPUs its torch threads use
        refs = {m: task.remote(m, cfg, self.split_path("train"), self.features_path("train"), clip, paths[m],
                               self.hub, self.tracker.run_id, f"{self.prefix(k)}{m}")
                for m in MODULES}  # fmt: skip
        out = {}
        for module, ref in refs.items():
            metrics = ray.get(ref)
            self.log_run(module, {**metrics, "checkpoint": paths[module]}, module_params(module, cfg))
            metrics.pop("history", None)
            self.say(f"train {module}: {metrics}")
            out[module] = paths[module]
        return out

    def check(self, clip: str, ckpts: dict, k: int = 0) -> dict:
        """The offline check before the evaluation: VG's top-1 and A-int's pick of the target on val's
        gold rounds beside chance (one task); printed, its means logged, its units in ``outcomes/``."""
        cfg = replace(self.cfg.eval, seed=self.cfg.seed + k)
        ref = check_split_task.remote(clip, ckpts["vg"], ckpts["qgen"], ckpts["aint"], cfg,
                                      self.split_path("val"), self.features_path("val"))  # fmt: skip
        units = ray.get(ref)
        self.store.write_json(f"outcomes/{self.prefix(k)}check.json", units)
        for line in check_text(units, self.cfg.seed + k).splitlines():
            self.say(line)
        out = {"rounds": len(units["ids"])}
        for module, hit in (("vg", "vg_top1"), ("aint", "aint_target")):
            if units["ids"]:
                out[hit] = float(np.mean(units[module]["hit"]))
                out[f"{module}_chance"] = float(np.mean(units[module]["chance"]))
        return out

    def evaluate(self, clip: str, ckpts: dict, k: int = 0) -> dict:
        """Every split's records through Algorithm 1 on a fleet of evaluation actors, shard by shard."""
        stage = self.eval_stage(k)
        jobs = []
        for split in self.splits():
            _, records = read_split(self.split_path(split))
            ids = [r.id for r in records]
            for shard, i in enumerate(range(0, len(ids), self.cfg.shard_size)):
                jobs.append(
                    (
                        split,
                        shard,
                        self.split_path(split),
                        self.features_path(split),
                        ids[i : i + self.cfg.shard_size],
                    )
                )
        cfg = replace(self.cfg.eval, seed=self.cfg.seed + k)
        args = (self.store, clip, ckpts["vg"], ckpts["qgen"], ckpts["aint"], cfg, stage)

        def done(i: int) -> bool:
            return self.store.is_done(f"{stage}/{jobs[i][0]}", jobs[i][1])

        make = lambda slot: PrograspEvalActor.remote(*args)  # noqa: E731
        shards, args_of = list(range(len(jobs))), jobs.__getitem__
        label = f"{self.prefix(k)}evaluate"
        report = self.fleet(label, make, "evaluate_shard", shards, self.cfg.actors, done, args_of)
        return {"shards": len(jobs), "restarts": report.restarts}

    def rows(self, split: str, k: int = 0) -> list[dict]:
        return list(self.store.iter_jsonl(f"{self.eval_stage(k)}/{split}"))

    def summarize(self, split: str, k: int = 0) -> dict:
        """One split's Table 4.1 / 4.4 numbers; each method is a run nested under the split's run. Every
        method's per-record outcomes go to ``outcomes/[seed<k>/]<split>.json`` (and the run)."""
        rows = self.rows(split, k)
        T, lam = self.cfg.pragmatic.rounds, self.cfg.pragmatic.lam
        outcomes = {"split": split, "seed": self.cfg.seed + k, "T": T, "lam": lam,
                    **record_outcomes(rows, T, lam)}  # fmt: skip
        self.store.write_json(f"outcomes/{self.prefix(k)}{split}.json", outcomes)
        self.tracker.log_text(json.dumps(outcomes), f"outcomes/{split}.json")
        methods = split_results(rows, T, lam)
        for method, metrics in methods.items():
            params = {"method": method, "split": split, "T": T}
            if method in PRAGMATIC:  # the λ its choice of r̂ uses (Algorithm 1, line 7)
                params["lam"] = lam if PRAGMATIC[method] is None else PRAGMATIC[method]
            self.log_run(method, metrics, params)
        answers = answer_shares(rows)
        self.tracker.log_metrics({f"answers_{k}": v for k, v in answers.items()})
        self.tracker.log_text(_dialogs_text(rows[:10], lam), f"samples/{split}.txt")
        return {"records": len(rows), "methods": methods, "answers": answers}

    def sweep(self) -> dict:
        """Fig. 4.5 on val: Acc@0.9 over λ for T = 1..pragmatic.rounds, with the upper bound per T."""
        Ts = list(range(1, self.cfg.pragmatic.rounds + 1))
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

    def online(self, clip: str, ckpts: dict, k: int = 0) -> dict:
        """Table 4.5: every method grasps the first ``online.episodes`` test-seen scenes on a fleet of
        online actors, the last ``online.non_ambiguous`` of them reduced to the target as the only
        candidate; each method's figures in a run nested under this stage's, its per-scene outcomes
        in ``outcomes/[seed<k>/]online.json``."""
        n = self.cfg.online.episodes
        split = self.split_path("test-seen")
        _, records = read_split(split)
        if n > len(records):
            raise ValueError(f"online.episodes={n}: {split} has only {len(records)} records")
        single = round(n * self.cfg.online.non_ambiguous)
        T, lam = self.cfg.pragmatic.rounds, self.cfg.pragmatic.lam
        jobs = [(i, split, records[i].id, i >= n - single, T, lam) for i in range(n)]
        online = OnlineConfig(image_size=self.cfg.image_size)
        stage, cfg = self.online_stage(k), replace(self.cfg.eval, seed=self.cfg.seed + k)
        args = (self.store, clip, ckpts["vg"], ckpts["qgen"], ckpts["aint"], cfg, self.cfg.features,
                online, self.cfg.grasp, stage)  # fmt: skip

        make = lambda slot: PrograspOnlineActor.remote(*args)  # noqa: E731
        done = lambda i: self.store.is_done(stage, i)  # noqa: E731
        report = self.fleet(f"{self.prefix(k)}online", make, "run_scene", list(range(n)), self.cfg.actors,
                            done, jobs.__getitem__, unit="scenes")  # fmt: skip
        rows = [r for r in self.store.iter_jsonl(stage) if r["index"] < n]
        self.store.write_json(f"outcomes/{self.prefix(k)}online.json", online_outcomes(rows))
        methods = {}
        for method, name in ONLINE_NAMES.items():
            methods[name] = summarize([r for r in rows if r["method"] == method])
            params = {"method": name, "episodes": n, "non_ambiguous_scenes": single}
            if method in ("literal", "prograsp"):  # SilentGrasp and the random proposal ask nothing
                params.update(T=T, lam=0.0 if method == "literal" else lam)
            self.log_run(name, online_metrics(methods[name]), params)
        self.tracker.log_text(_episodes_text(rows), "samples/online.txt")
        return {
            "episodes": n,
            "non_ambiguous_scenes": single,
            "restarts": report.restarts,
            "methods": methods,
        }

    def report(self, tables: tuple[dict, dict | None, dict]) -> None:
        """Print Tables 4.1, 4.4 and 4.5 (rich; the first seed's) and log them to the job's run with the
        headline metrics; then the findings over every seed (``report/findings.{json,md}`` in the run
        directory and on the run), whose table the log ends with."""
        results, online, answers = tables
        console = Console(record=True, width=150)
        T, lam = self.cfg.pragmatic.rounds, self.cfg.pragmatic.lam
        title = f"Target discovery (Table 4.1): Acc@IoU, T = {T}, λ = {lam}"
        if self.cfg.seeds > 1:
            title += f", training seed {self.cfg.seed} of {self.cfg.seeds}"
        console.print(accuracy_table(results, title))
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
        findings = self.findings()
        findings.save(self.store, self.tracker)
        self.findings_text = findings.text(width=200)  # its ids and arms need more than the default width

    def outcomes(self, name: str) -> tuple[list[dict] | None, str]:
        """(every seed's ``outcomes/[seed<k>/]<name>.json``, "") or (None, why not)."""
        names = [f"outcomes/{self.prefix(k)}{name}.json" for k in range(self.cfg.seeds)]
        per_seed = [self.store.read_json(n) for n in names]
        absent = [n for n, o in zip(names, per_seed, strict=True) if o is None]
        if absent:
            return None, f"no {', '.join(absent)} in the run (written before the findings existed?)"
        return per_seed, ""

    def findings(self) -> FindingsReport:
        """The findings of every seed's outcomes; a split, the online stage or the check that did not
        run gives missing rows that say why."""
        sizes, offline, reasons = self.cfg.sizes.as_splits(), {}, {}
        for split in EVAL_SPLITS:
            if sizes[split] == 0:
                offline[split] = None
                reasons[split] = f"sizes.{SIZE_KEYS[split]}=0: {split} not evaluated in this preset"
            else:
                offline[split], reasons[split] = self.outcomes(split)
        online, reasons["online"] = None, "online.episodes=0: no online episodes in this preset"
        if self.cfg.online.episodes > 0:
            online, reasons["online"] = self.outcomes("online")
        checks, reasons["check"] = None, "sizes.val=0: no gold val rounds to check"
        if sizes["val"] > 0:
            checks, reasons["check"] = self.outcomes("check")
            if checks and not all(c["ids"] for c in checks):
                checks, reasons["check"] = None, "val has no gold dialog rounds"
        return prograsp_findings(offline, online, checks, reasons, seed=self.cfg.seed)

    def summary(self) -> str:
        """The stage summary, then the findings table: the last thing in the job's log."""
        text = super().summary()
        if self.findings_text:
            print(self.findings_text, flush=True)
        return text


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
