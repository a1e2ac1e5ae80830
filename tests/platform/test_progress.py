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
