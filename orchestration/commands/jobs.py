"""``ela gst|prograsp|cliprt [key=value ...]``: the front doors of the three jobs.

Each submits its driver (orchestration/gst_iter.py, prograsp_eval.py, cliprt_ablation.py) to the
local Ray cluster as ``./dev run`` does: ``ela cluster up`` when none runs, then ``ray job submit
--address <ela cluster address> --working-dir <the ela package> --runtime-env-json <ela cluster
runtime-env> -- python <driver> key=value ...``. It streams the job's log, prints the MLflow run id
and its link (``ela ui`` serves it) as soon as the driver names its run, and again when the job ends.
``--local`` runs the driver in this process instead (a local Ray, no submission). The overrides are
checked first against the config's keys and presets, read from the source (help_text.py), so a typo
fails here in a second rather than in the job after the upload.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import importlib
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # the ela package: the repo root in a checkout
SUBMISSION = re.compile(r"raysubmit_\w+")  # the Ray job id `ray job submit` prints
INTERRUPTED = 130  # 128 + SIGINT: Ctrl-C stopped the following of a job that goes on


@dataclass(frozen=True)
class Job:
    driver: str  # the driver script, relative to PACKAGE_ROOT
    module: str  # its module: ``main(argv)`` is what --local runs
    log_name: str  # its StagedJob.name: the driver's log lines start with ``[log_name]``


JOBS = {
    "gst": Job("orchestration/gst_iter.py", "ela.orchestration.gst_iter", "gst"),
    "prograsp": Job("orchestration/prograsp_eval.py", "ela.orchestration.prograsp_eval", "prograsp"),
    "cliprt": Job("orchestration/cliprt_ablation.py", "ela.orchestration.cliprt_ablation", "cliprt"),
}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("overrides", nargs="*", help="key=value config overrides (e.g. preset=smoke seeds=2)")
    parser.add_argument(
        "--local", action="store_true", help="run the driver in this process, not as a job on the cluster"
    )
    parser.add_argument(
        "--ui-port", type=int, default=5000, help="the `ela ui --port` the printed MLflow link points at"
    )


def check_overrides(name: str, overrides: list[str]) -> None:
    """Raise ValueError naming the override, the key and what was expected when an override of job
    ``name`` is not ``key=value``, names no top-level key of its config, or a preset it does not have."""
    from ela.orchestration.cli import COMMANDS
    from ela.orchestration.commands.help_text import config_keys
    from ela.platform.config import list_presets

    command = COMMANDS[name]
    top = sorted({k.key.split(".")[0] for k in config_keys(command.config)})
    presets = list_presets(command.presets)
    for item in overrides:
        key, eq, value = (s.strip() for s in item.partition("="))
        root = re.split(r"[.\[]", key)[0]
        if not eq or not root:
            raise ValueError(f"override {item!r} is not key=value (expected e.g. preset=smoke)")
        if root not in top:
            close = difflib.get_close_matches(root, top, n=3)
            hint = f"did you mean {', '.join(close)}? " if close else ""
            raise ValueError(
                f"override {item!r}: no key {root!r} in {command.config}; {hint}known keys: "
                f"{', '.join(top)} (`ela {name} --help` lists every key)"
            )
        if key == "preset" and value not in presets:
            raise ValueError(
                f"override {item!r}: no preset {value!r} in orchestration/{command.presets}/conf/; "
                f"known presets: {', '.join(presets) or 'none'}"
            )


class RunWatch:
    """Reads the driver's log lines for its run (``[gst] run <id> in <dir>``) and the Ray job id, and
    prints the run's MLflow link to ``out`` once it is known."""

    def __init__(self, log_name: str, ui_port: int, out: TextIO):
        self.pattern = re.compile(rf"\[{re.escape(log_name)}\] run (\w+) in ")
        self.ui_port, self.out = ui_port, out
        self.run_id = self.submission = ""

    def link(self) -> str:
        from ela.orchestration.commands.ui import run_url

        return run_url(self.run_id, self.ui_port)

    def feed(self, line: str) -> None:
        if not self.submission and (found := SUBMISSION.search(line)):
            self.submission = found.group(0)
        if not self.run_id and (found := self.pattern.search(line)):
            self.run_id = found.group(1)
            self.out.write(f"[ela] MLflow run {self.run_id}: {self.link()} (`ela ui` serves it)\n")
            self.out.flush()

    def summary(self, name: str, returncode: int) -> str:
        """The last line: how the job ended, its run id and link, and how to resume it."""
        if not self.run_id:
            return f"[ela] {name} exited {returncode} before naming its run (see the log above)"
        text = f"[ela] {name} exited {returncode}: run {self.run_id}, MLflow {self.link()}"
        if returncode in (0, INTERRUPTED):
            return text
        return text + f"; `ela {name} resume={self.run_id}` continues it"


class _Tee:
    """stdout for --local: everything reaches the terminal, complete lines also reach the watch."""

    def __init__(self, out: TextIO, watch: RunWatch):
        self._out, self._watch, self._partial = out, watch, ""

    def write(self, text: str) -> int:
        self._out.write(text)
        *lines, self._partial = (self._partial + text).split("\n")
        for line in lines:
            self._watch.feed(line)
        return len(text)

    def __getattr__(self, name: str):  # flush, isatty, fileno, encoding: the terminal's
        return getattr(self._out, name)


def _run_local(job: Job, overrides: list[str], watch: RunWatch) -> int:
    with contextlib.redirect_stdout(_Tee(sys.stdout, watch)):
        return int(importlib.import_module(job.module).main(list(overrides)) or 0)


def _submit(name: str, job: Job, overrides: list[str], watch: RunWatch) -> int:
    from ela.platform import cluster

    if cluster.running_cluster() is None:
        info = cluster.up()
        print(f"[ela] ray cluster started: {info.dashboard_url} (`ela cluster down` stops it)", flush=True)
    cmd = cluster.submit_command(["python", job.driver, *overrides], str(PACKAGE_ROOT))
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # `ray job submit` tails the log into a pipe: line by line
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            sys.stdout.write(line)
            sys.stdout.flush()
            watch.feed(line)
        returncode = proc.wait()
    except KeyboardInterrupt:  # `ray job submit` had the Ctrl-C too: it stops tailing, the job goes on
        proc.wait()
        stop = f"ray job stop {watch.submission or '<job id>'} --address {cluster.dashboard_address()}"
        print(f"\n[ela] stopped following {name}; it keeps running (`{stop}` stops it)", flush=True)
        returncode = INTERRUPTED
    return returncode


def run(args: argparse.Namespace) -> int:
    name = args.ela_command
    job = JOBS[name]
    try:
        check_overrides(name, args.overrides)
    except ValueError as e:
        print(f"ela {name}: {e}", file=sys.stderr)
        return 2
    watch = RunWatch(job.log_name, args.ui_port, sys.stdout)
    if args.local:
        returncode = _run_local(job, args.overrides, watch)
    else:
        try:
            returncode = _submit(name, job, args.overrides, watch)
        except (RuntimeError, ValueError) as e:  # a failed `ray start`, a bad cluster record: no traceback
            print(f"ela {name}: {e}", file=sys.stderr)
            return 1
    print(watch.summary(name, returncode), flush=True)
    return returncode
