"""Progress on stderr: plain lines every tenth of the work off a terminal, a rich bar when forced,
nothing under ELA_PROGRESS=0."""

from __future__ import annotations

import io

import pytest

from ela.platform.progress import ENV, Progress, progress_callback


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(autouse=True)
def _no_forced_mode(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)


def test_a_non_tty_stream_gets_a_line_per_tenth_with_an_eta():
    out, clock = io.StringIO(), Clock()
    with Progress(20, "render pairs", "shards", stream=out, clock=clock) as bar:
        assert bar.mode == "lines"
        for _ in range(20):
            clock.t += 3.0  # 3 s a shard
            bar.update()
    lines = out.getvalue().splitlines()
    assert len(lines) == 10  # 2, 4, ..., 20 of 20
    assert lines[0] == "[render pairs] 2/20 shards (10%), 6 s, ETA 54 s"
    assert lines[4] == "[render pairs] 10/20 shards (50%), 30 s, ETA 30 s"
    assert lines[-1] == "[render pairs] 20/20 shards (100%), 1 min 00 s"  # no ETA at the end


def test_fewer_units_than_ten_print_each_and_a_running_count_skips_ahead():
    out, clock = io.StringIO(), Clock()
    bar = Progress(3, "collect", "shards", stream=out, clock=clock)
    bar.advance_to(1)
    bar.advance_to(1)  # no news: no line
    clock.t += 7200
    bar.advance_to(3)
    assert out.getvalue().splitlines() == [
        "[collect] 1/3 shards (33%), 0 s, ETA 0 s",
        "[collect] 3/3 shards (100%), 2 h 00 min",
    ]


def test_callback_opens_on_the_first_report_and_closes_at_the_total():
    out = io.StringIO()
    on_progress = progress_callback("features", "shards", stream=out)
    for done in range(1, 5):
        on_progress(done, 4)
    assert [line.split(" (")[0] for line in out.getvalue().splitlines()] == [
        f"[features] {k}/4 shards" for k in range(1, 5)
    ]


def test_forced_bar_is_drawn_off_a_terminal_and_zero_is_silent(monkeypatch):
    monkeypatch.setenv(ENV, "1")
    out = io.StringIO()
    with Progress(5, "render pairs", "shards", stream=out) as bar:
        assert bar.mode == "bar"
        bar.update(5)
    assert "render pairs" in out.getvalue() and "5/5" in out.getvalue()
    monkeypatch.setenv(ENV, "0")
    out = io.StringIO()
    with Progress(5, "render pairs", stream=out) as bar:
        bar.update(5)
    assert out.getvalue() == ""
    assert Progress(0, "nothing", stream=out).mode == "off"  # no work: no bar


def test_epoch_progress_says_each_epoch_with_its_eta_and_publishes_it_on_the_bus():
    import re
    import time

    from test_bus import free_endpoint

    from ela.platform.bus import Bus, BusConfig
    from ela.platform.progress import EpochProgress

    hub, got = free_endpoint(), []
    out, clock = io.StringIO(), Clock()
    with Bus(BusConfig(listen=[hub])) as bus:
        bus.subscribe("ela/run1/learner/teacher/progress", lambda m: got.append(m.json()))
        progress = EpochProgress(
            "train teacher", 4, hub, "run1", "learner", "teacher", stream=out, clock=clock
        )
        deadline = time.monotonic() + 30
        while not got and time.monotonic() < deadline:  # the learner's session joins the hub meanwhile
            progress({"epoch": 1, "loss": 2.5})
            time.sleep(0.2)
        assert got, "no progress message reached the hub"
        clock.t += 30
        progress({"epoch": 2, "loss": 2.0, "val_loss": 2.25})
        deadline = time.monotonic() + 10
        while got[-1]["epoch"] != 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        progress.close()
    last = got[-1]
    assert (
        last["epoch"] == 2 and last["epochs"] == 4 and last["loss"] == 2.0 and last["text"] == "train teacher"
    )
    assert last["elapsed_s"] == pytest.approx(30) and last["eta_s"] == pytest.approx(30)  # 2 epochs left
    assert re.search(
        r"^\[train teacher\] epoch 2/4: loss 2, val_loss 2\.25, 30 s, ETA 30 s$", out.getvalue(), re.M
    )


def test_epoch_progress_without_a_hub_only_says_it_and_the_last_epoch_has_no_eta(monkeypatch):
    from ela.platform.progress import EpochProgress

    out, clock = io.StringIO(), Clock()
    progress = EpochProgress("train vg", 2, stream=out, clock=clock)
    clock.t += 5
    progress({"epoch": 2, "loss": 0.5})
    assert progress.bus is None and out.getvalue() == "[train vg] epoch 2/2: loss 0.5, 5 s\n"
    monkeypatch.setenv(ENV, "0")
    progress({"epoch": 2, "loss": 0.5})
    assert out.getvalue().count("\n") == 1


def test_a_training_loop_reports_its_epochs_to_the_sink_of_the_task_that_called_it():
    from ela.platform.progress import EpochProgress, epochs_reported_to, report_epoch

    out, clock = io.StringIO(), Clock()
    report_epoch({"epoch": 1, "loss": 1.0}, 3)  # outside any sink: nothing happens
    with epochs_reported_to(EpochProgress("train qgen", 1, stream=out, clock=clock)):
        clock.t += 4
        report_epoch({"epoch": 1, "loss": 1.0}, 3)  # the loop knows its epochs, the task its sink
    report_epoch({"epoch": 2, "loss": 0.5}, 3)
    assert out.getvalue() == "[train qgen] epoch 1/3: loss 1, 4 s, ETA 8 s\n"
