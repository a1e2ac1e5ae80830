"""The staged job every driver is built on: a driver is its config plus its list of stages.

A driver subclasses :class:`StagedJob`, names itself (``name = "gst"``, also its preset folder), and
writes ``stages()``: a plain top-down method that calls ``self.stage(name, fn)`` for each step and
returns what its ``report`` needs. The base owns the rest:

- the run directory (``self.store``: ``<ELA_HOME>/runs/<run_id>``) and the job's MLflow parent run
  (``self.tracker``), the config logged on it once;
- a nested MLflow run per stage; a stage started inside another nests under it and drops the outer
  name (stage ``iter1/student`` inside stage ``iter1`` is the run ``student`` under ``iter1``);
- resume: each finished stage's result is kept in the run's ``state.json``; started again with
  ``resume=<run_id>``, the job skips those stages and continues in the same MLflow run. The run must
  exist and the config must be the one it started with (``config.json``; orchestration/resume.py names
  the keys that differ and those a resume may change); a finished run only recomputes its report: no
  stage runs again (unless its shards changed) and no new one is added;
- progress: a line on stdout (the job log) and a JSON message on the zenoh bus under
  ``ela/<run_id>/driver/<name>/progress`` for every stage and every fleet shard, and a line for every
  epoch a learner publishes on ``ela/<run_id>/learner/*/progress`` (platform/progress.py ``EpochProgress``);
- metric names: every number a stage returns is logged under its MLflow-legal name (:func:`metric_name`);
- what a stage's run holds: the params it is given (what makes it what it is: a variant, an iteration, a
  role), the source tags (platform/tracking.py ``source_tags``), its per-epoch ``history`` as curves, and
  the checkpoints it wrote into the run directory as artifacts (``checkpoint_artifacts_mb``);
- the end of the job: the driver's ``report`` on the parent run, then the summary of every stage's time
  (``report/stages.txt``);
- a clean stop: SIGTERM (what ``ray job stop`` sends) raises :class:`JobStopped` in the driver, so the open
  stage runs and the parent run end KILLED (not RUNNING forever) and ``resume=<run_id>`` continues them;
- integrity on resume: a finished stage is skipped only while the shards it wrote still match their
  markers (``shards.json`` records which stage wrote which); otherwise it runs again and redoes them.

Entry points stay thin (``orchestration/gst_iter.py``): ``run_job(GSTJob, parse, argv)``, which turns a
refused config or resume into one line on stderr and exit status 2.
"""

from __future__ import annotations

import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self, TypeVar

from mlflow.exceptions import MlflowException

from ela.orchestration.resume import CONFIG, MAY_CHANGE, ResumeError, check_resume
from ela.platform.bus import KEY_PREFIX, BusConfig, Message, open_bus, telemetry_key
from ela.platform.checks import at_least
from ela.platform.cluster import connect
from ela.platform.config import load_config, preset_path, to_dict
from ela.platform.progress import ENV as PROGRESS_ENV
from ela.platform.progress import epoch_text
from ela.platform.store import RunStore
from ela.platform.tracking import Tracker
from ela.workers.fleet import FleetReport, run_fleet

C = TypeVar("C", bound="JobConfig")
STATE = "state.json"  # in the run directory: stage name -> its result, written after every stage
SHARDS = "shards.json"  # in the run directory: stage name -> {store stage: [shard indices it wrote]}
_ILLEGAL = re.compile(r"[^/\w.\- :]")  # what MLflow refuses in a metric name
CHECKPOINT_KEYS = ("checkpoint", "backbone")  # result keys naming a checkpoint file the stage wrote


@dataclass
class JobConfig:
    """The keys every staged job has; a driver's root config extends it with its components."""

    preset: str = "default"  # orchestration/<pipeline>/conf/<preset>.yaml, merged under the command line
    resume: str = ""  # the MLflow run id of an interrupted job to continue
    experiment: str = "ela"  # MLflow experiment (each driver names its own)
    bus: BusConfig = field(default_factory=BusConfig)  # the driver's zenoh session, the hub workers join
    telemetry: bool = True  # publish progress on the bus (never blocks the work)
    seed: int = at_least(0, default=0)  # the job's seed; every component's seed derives from it
    # checkpoints a stage writes into the run directory are copied into its MLflow run's artifacts
    # (checkpoints/) up to this size each, in MB (GST's dialog models: 4 MB, the tiny CLIP and CLIP-RT:
    # about 31 MB; larger ones stay in the run directory only, said in the log); 0: none
    checkpoint_artifacts_mb: float = at_least(0, default=64.0)


def load_job_config(schema: type[C], pipeline: str, argv: Sequence[str]) -> C:
    """``schema``'s defaults, then the preset named by ``preset=…`` in ``argv`` (default: default) from
    ``orchestration/<pipeline>/conf/``, then the other ``key=value`` overrides; a ConfigError names
    the key otherwise."""
    argv = list(argv)
    preset = next((a.split("=", 1)[1] for a in argv if a.startswith("preset=")), "default")
    return load_config(schema, preset_path(pipeline, preset), [*argv, f"preset={preset}"])


def metric_name(key: str) -> str:
    """``key`` as an MLflow-legal metric name: ``@`` reads ``_at_`` (``r@1`` -> ``r_at_1``), any other
    character MLflow refuses becomes ``_``; slashes stay (``success/common``)."""
    return _ILLEGAL.sub("_", str(key).replace("@", "_at_"))


def metrics_of(result: Mapping[str, Any]) -> dict[str, float]:
    """The numbers of ``result`` under MLflow-legal names; bools, strings and nested values left out."""
    return {
        metric_name(k): v for k, v in result.items() if isinstance(v, int | float) and not isinstance(v, bool)
    }


class JobStopped(KeyboardInterrupt):
    """The driver was told to stop (SIGTERM, as ``ray job stop`` sends); a KeyboardInterrupt, so that
    ``except Exception`` in a stage does not swallow it and every MLflow run it unwinds ends KILLED."""


class StagedJob:
    """A job's run directory, MLflow runs, resume state, bus progress and summary (module docstring).

    Subclasses set ``name`` and write ``stages()``; they may override ``report(results)``.
    """

    name: ClassVar[str] = "job"  # the log prefix, the run name's prefix and the bus key's worker part
    # config keys (with their sub-keys) that may differ from the run's on resume=<run_id>
    resume_may_change: ClassVar[tuple[str, ...]] = MAY_CHANGE

    def __init__(self, cfg: JobConfig):
        self.cfg = cfg
        if cfg.resume:  # before Ray and MLflow: an unknown run or another config is refused, nothing started
            check_resume(cfg, self.resume_may_change)
        connect(local_ok=True, log_to_driver=False)
        run_name = f"{self.name}-{cfg.preset}"
        self.tracker = Tracker(cfg.experiment, run_id=cfg.resume or None, run_name=run_name)
        self.store = RunStore(self.tracker.run_id)
        if not cfg.resume:
            self.store.write_json(CONFIG, to_dict(cfg))  # what a resume must match
        # a finished run, resumed: the stages are skipped and only the report is made again
        self.finished = bool(cfg.resume) and self.tracker.resumed_status == "FINISHED"
        self.state: dict[str, Any] = self.store.read_json(STATE, default={}) or {}
        self.shards: dict[str, dict[str, list[int]]] = self.store.read_json(SHARDS, default={}) or {}
        self.bus = open_bus(cfg.bus, enabled=cfg.telemetry)
        # the learners' epochs (EpochProgress on the bus) as lines of the job log, which Ray keeps
        # worker output out of (log_to_driver=False)
        self._epochs = self.bus.subscribe(f"{KEY_PREFIX}/{self.tracker.run_id}/learner/*/progress",
                                          self._say_epoch)  # fmt: skip
        self._log_lock = threading.Lock()  # the driver's lines and the bus thread's, one at a time
        self._open: list[str] = []  # the stages running now, outermost first
        self._ran: set[str] = set()  # stages this attempt ran (the others in the state: done earlier)
        self._started = time.perf_counter()
        self._sigterm: Any = None  # the SIGTERM handler before this job's, restored when it ends
        # why the job was stopped ("stopped by SIGTERM"), kept here too: when the signal lands inside
        # ray.get, Ray turns the handler's JobStopped into a bare KeyboardInterrupt
        self.stopped_by = ""
        resumed = (
            " (resumed, finished earlier: only its report is made again)" if self.finished else " (resumed)"
        )
        self.say(f"run {self.tracker.run_id} in {self.store.root}" + (resumed if cfg.resume else ""))

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():  # signals reach the main thread only
            self._sigterm = signal.signal(signal.SIGTERM, self._stop_on_sigterm)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        stopped = exc_type is not None and issubclass(exc_type, KeyboardInterrupt)
        try:  # the runs first: after SIGTERM, `ray job stop` sends SIGKILL within seconds
            ok = exc_type is None or self.finished  # a finished run stays finished
            self.tracker.end("FINISHED" if ok else "KILLED" if stopped else "FAILED")
            if stopped and not self.finished:
                self.say(
                    f"{self.stopped_by or 'interrupted'}: runs ended KILLED; "
                    f"resume={self.tracker.run_id} continues"
                )
        finally:
            self.bus.close()
            if self._sigterm is not None:
                signal.signal(signal.SIGTERM, self._sigterm)
                self._sigterm = None

    def _stop_on_sigterm(self, signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # one stop is enough: let the runs end undisturbed
        self.stopped_by = f"stopped by {signal.Signals(signum).name}"
        raise JobStopped(self.stopped_by)

    @property
    def hub(self) -> str | None:
        """The endpoint of the driver's bus that workers join (``BusConfig.join``); None without telemetry."""
        return self.cfg.bus.listen[0] if self.cfg.telemetry and self.cfg.bus.listen else None

    # ---------------------------------------------------------------- the job

    def run(self) -> Any:
        """Log the config (a new job only), run the stages, report, summarize; returns what stages gave."""
        if not self.cfg.resume:
            self.tracker.log_config(self.cfg)
        results = self.stages()
        self._epochs.close()  # the training is over: nothing comes between the report's lines
        self.report(results)
        self.summary()
        return results

    def stages(self) -> Any:
        """The driver's plan: ``self.stage(...)`` calls in order; returns what ``report`` takes."""
        raise NotImplementedError(f"{type(self).__name__}.stages")

    def report(self, results: Any) -> None:
        """The driver's findings on the parent run, every time the job ends (a resumed one too)."""

    # ---------------------------------------------------------------- the parts

    def say(self, text: str, **fields: Any) -> None:
        """A progress line on stdout (the job log) and on the bus, as ``{"text": text, **fields}``."""
        self._write(f"[{self.name}] {text}\n")
        key = telemetry_key(self.tracker.run_id, "driver", self.name, "progress")
        self.bus.publish_json(key, {**fields, "text": text})

    def _say_epoch(self, message: Message) -> None:
        """A learner's finished epoch from the bus, as a job-log line: ``[gst] train teacher: epoch
        3/20: loss 0.41, val_loss 0.52, 38 s, ETA 3 min`` (``ELA_PROGRESS=0`` silences it)."""
        if os.environ.get(PROGRESS_ENV, "").strip() == "0":
            return
        try:
            record = message.json()
            text = epoch_text(
                record, int(record["epochs"]), float(record["elapsed_s"]), float(record["eta_s"])
            )
        except (ValueError, TypeError, KeyError, AttributeError):  # not an EpochProgress record: not a line
            return
        self._write(f"[{self.name}] {record.get('text') or 'train'}: {text}\n")

    def _write(self, line: str) -> None:
        """One line on stdout, whole: the driver's and the bus thread's lines never interleave."""
        with self._log_lock:
            sys.stdout.write(line)
            sys.stdout.flush()

    def stage(self, name: str, fn: Callable[[], dict], params: dict | None = None) -> dict:
        """Run ``fn`` as the nested MLflow run of stage ``name`` unless an earlier attempt finished it.

        ``fn`` returns a dict (JSON-able); its numbers become the run's metrics, a ``history`` list of
        per-epoch rows becomes ``train/<key>`` curves (step = the row's ``epoch``), and the files its
        ``checkpoint``/``backbone`` name in the run directory become the run's artifacts
        (:meth:`log_checkpoint`); ``params`` become the run's params. The dict, with ``seconds`` and
        without ``history``, is kept in ``state.json`` under ``name`` and returned; on a resume it is
        returned without running ``fn``.
        """
        if self.finished and name not in self.state:
            raise ResumeError(f"resume={self.tracker.run_id}: the run finished without a stage {name!r} (ela "
                              "changed since?); a finished run is not extended: start a new job")  # fmt: skip
        if name in self.state:
            changed = self._changed_shards(name)
            if not changed:
                self.say(f"{name}: done earlier, skipped", stage=name, skipped=True)
                return self.state[name]
            text = f"{name}: done earlier, but its shards {changed} no longer match their markers: runs again"
            self.say(text, stage=name, changed=changed)
            del self.state[name]
        self.say(f"{name}: started", stage=name)
        start = time.perf_counter()
        before = self.store.done_shards()
        with self.tracker.stage(self._run_name(name), params):
            self._open.append(name)
            try:
                result = fn()
            finally:
                self._open.pop()
            result["seconds"] = round(time.perf_counter() - start, 2)
            self._log_result(result)
        self.state[name] = result
        self._ran.add(name)
        self._record_shards(name, before)
        self.store.write_json(STATE, self.state)
        self.say(f"{name}: finished in {result['seconds']:.1f} s", stage=name, **metrics_of(result))
        return result

    def _record_shards(self, name: str, before: dict[str, list[int]]) -> None:
        """Keep in ``shards.json`` which shards stage ``name`` wrote (those done now that were not before)."""
        wrote = {}
        for stage, indices in self.store.done_shards().items():
            new = sorted(set(indices) - set(before.get(stage, ())))
            if new:
                wrote[stage] = new
        if wrote or name in self.shards:
            self.shards[name] = wrote
            self.store.write_json(SHARDS, self.shards)

    def _changed_shards(self, name: str) -> list[str]:
        """The shards stage ``name`` wrote that are no longer done (changed, cut or deleted), as
        ``"<store stage>/<index>"``; the store warns about each."""
        wrote = self.shards.get(name, {})
        return [
            f"{stage}/{i}"
            for stage, indices in wrote.items()
            for i in indices
            if not self.store.is_done(stage, i)
        ]

    def _run_name(self, name: str) -> str:
        """The MLflow run name of stage ``name``: without the enclosing stage's prefix, ``/`` as ``-``."""
        outer = f"{self._open[-1]}/" if self._open else ""
        if outer and name.startswith(outer):
            name = name[len(outer) :]
        return name.replace("/", "-")

    def _log_result(self, result: dict) -> None:
        """Into the active run: ``result``'s ``history`` (popped) as ``train/<key>`` curves, the
        checkpoints it names as artifacts (:meth:`log_checkpoint`), its numbers as metrics."""
        for row in result.pop("history", None) or []:  # training curves, one step per epoch
            curve = {f"train/{k}": v for k, v in metrics_of(row).items() if k != "epoch"}
            self.tracker.log_metrics(curve, step=int(row.get("epoch", 0)))
        for key in CHECKPOINT_KEYS:
            # a copy of a cached file (the sim-pretrained CLIP, pretrained_from) is not this run's work
            if isinstance(result.get(key), str) and not result.get("pretrained_from"):
                self.log_checkpoint(result[key])
        self.tracker.log_metrics(metrics_of(result))

    def log_checkpoint(self, path: str) -> bool:
        """Copy the checkpoint ``path`` into the active run's artifacts (``checkpoints/``) when it lies in
        the run directory, no finished stage's result names it (CLIP-RT-Zero's is its pretraining's,
        logged there) and it is at most ``checkpoint_artifacts_mb``; True when it was copied."""
        limit, root, real = self.cfg.checkpoint_artifacts_mb, self.store.root, os.path.realpath(path)
        if limit <= 0 or "://" in root or not os.path.isfile(real):
            return False
        root = os.path.realpath(root)
        earlier = {
            v for r in self.state.values() if isinstance(r, dict) for v in r.values() if isinstance(v, str)
        }
        if os.path.commonpath([root, real]) != root or path in earlier or real in earlier:
            return False
        mb = os.path.getsize(real) / 2**20
        if mb > limit:
            self.say(f"{os.path.relpath(real, root)}: {mb:.0f} MB, not copied to the MLflow run "
                     f"(checkpoint_artifacts_mb={limit:g})")  # fmt: skip
            return False
        self.tracker.log_file(real, "checkpoints")
        return True

    def log_run(self, name: str, metrics: Mapping[str, Any], params: dict | None = None) -> None:
        """A nested run ``name`` under the open stage (a module, a method, a split) holding ``metrics``
        (with ``history`` and ``checkpoint`` logged as :meth:`stage` logs a result's) and ``params``."""
        with self.tracker.stage(name, params):
            self._log_result(dict(metrics))

    def fleet(
        self,
        label: str,
        make_actor: Callable[[int], Any],
        method: str,
        shards: Sequence[int],
        n_actors: int,
        is_done: Callable[[int], bool],
        args: Callable[[int], tuple] = lambda index: (index,),
        unit: str = "shards",
    ) -> FleetReport:
        """``run_fleet`` of ``shards`` on ``n_actors`` actors: every finished one goes on the bus, and the
        log says ``label: k/n <unit>`` (with the time left) at each tenth of them and at the last."""
        start, said = time.monotonic(), [0]

        def progress(index: int, result: Any, finished: int, total: int) -> None:
            fields = {"stage": label, "finished": finished, "total": total}
            tenth = finished * 10 // max(1, total)
            if finished < total and tenth <= said[0]:
                key = telemetry_key(self.tracker.run_id, "driver", self.name, "progress")
                self.bus.publish_json(key, {**fields, "text": f"{label}: {finished}/{total} {unit}"})
                return
            said[0] = tenth
            left = (time.monotonic() - start) / finished * (total - finished)
            eta = f", about {left / 60:.1f} min left" if finished < total else ""
            self.say(f"{label}: {finished}/{total} {unit}{eta}", **fields)

        return run_fleet(make_actor, method, shards, n_actors, is_done=is_done, args=args, on_result=progress)

    def summary(self) -> str:
        """Every finished stage with its seconds (``(earlier)``: done by an earlier attempt), and this
        attempt's wall time; printed and logged as ``report/stages.txt`` on the parent run (a finished
        run keeps the one of the attempt that finished it)."""
        width = max([len(n) for n in self.state] + [5])
        rows = [
            f"{n:<{width}} {r['seconds']:>9.1f} s" + ("" if n in self._ran else "  (earlier)")
            for n, r in self.state.items()
            if isinstance(r, dict) and isinstance(r.get("seconds"), int | float)
        ]
        wall = time.perf_counter() - self._started
        text = "\n".join([*rows, f"{'this attempt':<{width}} {wall:>9.1f} s"])
        if not self.finished:
            self.tracker.log_text(text + "\n", "report/stages.txt")
        earlier = len(rows) - len(self._ran)
        self.say(f"finished: {len(rows)} stages ({earlier} done earlier), "
                 f"{wall:.1f} s this attempt; run {self.tracker.run_id}", stages=len(rows))  # fmt: skip
        return text


def run_job(job: type[StagedJob], parse: Callable[[list[str]], Any], argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: the command line), run the job to its end; returns the exit status:
    0; 143 (128 + SIGTERM) when it was stopped, its runs ended KILLED; 2 when the config, the resume or
    the job's setup (ELA_HOME, MLflow, Ray) is refused, said in one line on stderr without a traceback."""
    try:
        cfg = parse(list(sys.argv[1:] if argv is None else argv))
        running = job(cfg)
    except (ValueError, OSError, MlflowException) as e:  # ConfigError, ResumeError, StoreError, ...
        return _refused(job, e)
    try:
        with running:
            running.run()
    except KeyboardInterrupt:  # JobStopped, or the bare one Ray's ray.get makes of it
        if not running.stopped_by:
            raise  # a Ctrl-C: Python's own exit, with its traceback
        return 128 + signal.SIGTERM
    except ResumeError as e:  # a finished run that would need a new stage
        return _refused(job, e)
    return 0


def _refused(job: type[StagedJob], error: BaseException) -> int:
    print(f"[{job.name}] {' '.join(str(error).split())}", file=sys.stderr, flush=True)
    return 2
