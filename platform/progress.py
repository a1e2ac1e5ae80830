"""Progress with an ETA for long work (rendering, collection, feature extraction), on stderr.

On a terminal it is a rich progress bar (rich is a dependency already; tqdm would be another).
Anywhere else (a job log, CI, a pipe) a bar would fill the log with carriage returns, so it prints a
plain line each time another tenth of the work is done, and at the end: ``[render pairs] 3/10 shards
(30%), 12 s, ETA 28 s``. ``ELA_PROGRESS=1`` forces the bar (e.g. under ``script`` or a notebook),
``ELA_PROGRESS=0`` silences both.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any, TextIO

ENV = "ELA_PROGRESS"  # "1": always a bar, "0": nothing, unset: a bar on a TTY, else plain lines


def _mode(stream: TextIO) -> str:
    """``bar``, ``lines`` or ``off``: what ``stream`` gets under ``ELA_PROGRESS``."""
    forced = os.environ.get(ENV, "").strip()
    if forced == "0":
        return "off"
    if forced == "1":
        return "bar"
    isatty = getattr(stream, "isatty", None)
    return "bar" if callable(isatty) and isatty() else "lines"


def _seconds(s: float) -> str:
    """``42 s``, ``3 min 05 s`` or ``2 h 07 min``."""
    s = int(round(s))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _rich_bar(stream: TextIO, label: str, unit: str) -> Any:
    """A rich progress bar on ``stream``: label, bar, done/total unit, elapsed, ETA. stdout and stderr
    are left alone (rich would move prints above the bar, onto the bar's stream)."""
    from rich import progress as rp
    from rich.console import Console

    columns = [rp.TextColumn("{task.description}"), rp.BarColumn(), rp.MofNCompleteColumn()]
    columns += [rp.TextColumn(unit), rp.TimeElapsedColumn(), rp.TextColumn("ETA"), rp.TimeRemainingColumn()]
    console = Console(file=stream, force_terminal=True)  # ELA_PROGRESS=1 draws it off a terminal too
    return rp.Progress(*columns, console=console, redirect_stdout=False, redirect_stderr=False)


class Progress:
    """``total`` units of work under ``label``: call ``update(n)`` as they finish, ``close()`` at the
    end (or use it as a context manager). ``stream`` defaults to stderr; ``clock`` (seconds) is for
    tests."""

    def __init__(
        self,
        total: int,
        label: str,
        unit: str = "it",
        stream: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.total, self.label, self.unit = int(total), label, unit
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.done = 0
        self._start = clock()
        self._tenths = 0  # the tenths of the work a plain line has been printed for
        self._closed = False
        self.mode = _mode(self.stream) if self.total > 0 else "off"
        self._bar: Any = None
        if self.mode == "bar":
            self._bar = _rich_bar(self.stream, label, unit)
            self._task = self._bar.add_task(label, total=self.total)
            self._bar.start()

    def update(self, n: int = 1) -> None:
        """``n`` more units are done."""
        self.advance_to(self.done + n)

    def advance_to(self, done: int) -> None:
        """``done`` units in all are done (callbacks that report a running count)."""
        done = min(int(done), self.total)
        step, self.done = done - self.done, max(self.done, done)
        if step <= 0 or self.mode == "off":
            return
        if self._bar is not None:
            self._bar.update(self._task, advance=step)
            return
        tenths = self.done * 10 // self.total
        if tenths > self._tenths or self.done == self.total:
            self._tenths = tenths
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def line(self) -> str:
        """The plain progress line: count, percent, elapsed and (before the end) the ETA."""
        elapsed = self.clock() - self._start
        text = f"[{self.label}] {self.done}/{self.total} {self.unit} ({100 * self.done // self.total}%), "
        text += _seconds(elapsed)
        if 0 < self.done < self.total:
            text += f", ETA {_seconds(elapsed / self.done * (self.total - self.done))}"
        return text

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.stop()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_callback(
    label: str, unit: str = "it", stream: TextIO | None = None
) -> Callable[[int, int], None]:
    """An ``on_progress(done, total)`` callback that shows a :class:`Progress`, made on its first call
    (when the total is known) and closed when ``done`` reaches ``total``."""
    state: dict[str, Progress] = {}

    def on_progress(done: int, total: int) -> None:
        bar = state.get("bar")
        if bar is None:
            bar = state["bar"] = Progress(total, label, unit, stream)
        bar.advance_to(done)
        if done >= total:
            bar.close()

    return on_progress


class EpochProgress:
    """A training loop's progress, one call per finished epoch with its record (``{"epoch"`` (1-based),
    ``"loss", ...}``): a line with the ETA on ``stream`` (stderr; in a Ray task, its worker's log: job
    drivers keep worker output out of the job log) and,
    with a bus ``hub``, the record with ``epochs``, ``elapsed_s`` and ``eta_s`` as JSON on
    ``ela/<run_id>/<role>/<worker>/progress`` (what ``ela monitor`` shows, and what a job's driver
    prints in the job log for role ``learner``: orchestration/job.py). ``ELA_PROGRESS=0`` silences
    the line, not the bus. ``close()`` ends the bus session."""

    def __init__(
        self,
        label: str,
        epochs: int,
        hub: str | None = None,
        run_id: str = "",
        role: str = "learner",
        worker: str = "train",
        stream: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.label, self.epochs, self.clock = label, max(1, int(epochs)), clock
        self.stream = stream if stream is not None else sys.stderr
        self._start = clock()
        self.bus, self.key = None, ""
        if hub and run_id:
            from ela.platform.bus import BusConfig, open_bus, telemetry_key

            self.bus = open_bus(BusConfig.join(hub))
            self.key = telemetry_key(run_id, role, worker, "progress")

    def __call__(self, record: dict, epochs: int | None = None) -> None:
        """Say epoch ``record["epoch"]`` of ``epochs`` (default: the constructor's)."""
        if epochs:
            self.epochs = int(epochs)
        epoch = int(record["epoch"])
        elapsed = self.clock() - self._start
        eta = elapsed / max(1, epoch) * max(0, self.epochs - epoch)
        if self.bus is not None:
            message = {**record, "epochs": self.epochs, "elapsed_s": elapsed, "eta_s": eta}
            self.bus.publish_json(self.key, {**message, "text": self.label})
        if os.environ.get(ENV, "").strip() != "0":
            self.stream.write(f"[{self.label}] {epoch_text(record, self.epochs, elapsed, eta)}\n")
            self.stream.flush()

    def close(self) -> None:
        if self.bus is not None:
            self.bus.close()
            self.bus = None


# what EpochProgress adds to an epoch's record on the bus, beside the loop's own numbers
EPOCH_FIELDS = ("epochs", "elapsed_s", "eta_s", "text")


def epoch_text(record: dict, epochs: int, elapsed: float, eta: float) -> str:
    """``epoch 3/20: loss 0.41, val_loss 0.52, 38 s, ETA 3 min``: one finished epoch ``record``
    (its numbers but ``epoch`` and :data:`EPOCH_FIELDS`), as a training line and the job log say it."""
    epoch = int(record["epoch"])
    skip = {"epoch", *EPOCH_FIELDS}
    numbers = ", ".join(f"{k} {v:.4g}" for k, v in record.items() if k not in skip and _is_number(v))
    line = f"epoch {epoch}/{epochs}: {numbers + ', ' if numbers else ''}{_seconds(elapsed)}"
    return line + (f", ETA {_seconds(eta)}" if epoch < epochs else "")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


_SINK: contextvars.ContextVar[Callable[..., None] | None] = contextvars.ContextVar("ela_epochs", default=None)


@contextlib.contextmanager
def epochs_reported_to(sink: Callable[..., None] | None) -> Iterator[None]:
    """Within the block, ``report_epoch`` hands each epoch to ``sink`` (an :class:`EpochProgress`):
    for training loops several calls below the task that knows where progress goes."""
    token = _SINK.set(sink)
    try:
        yield
    finally:
        _SINK.reset(token)


def report_epoch(record: dict, epochs: int) -> None:
    """A training loop's finished epoch ``record`` of ``epochs``, to the sink of
    ``epochs_reported_to`` (nothing outside one)."""
    sink = _SINK.get()
    if sink is not None:
        sink(record, epochs)
