"""The supervised fleet on a real local Ray: exactly-once shards, also when an actor is killed."""

import os
import time

import pytest
import ray
from ray.exceptions import RayActorError

from ela.platform.store import RunStore
from ela.workers.fleet import run_fleet


@ray.remote(num_cpus=0.5, max_restarts=0)
class SquareWorker:
    """Writes shard i = the squares of 10i..10i+9; dies once on ``die_on`` (marker file); raises on
    ``fail_on``."""

    def __init__(self, store: RunStore, die_on: int | None = None, marker: str | None = None,
                 fail_on: int | None = None):  # fmt: skip
        self.store, self.die_on, self.marker, self.fail_on = store, die_on, marker, fail_on

    def process(self, index: int) -> int:
        if self.store.is_done("squares", index):
            return 0
        if index == self.fail_on:
            raise ValueError(f"shard {index}: bad input")
        if index == self.die_on and not os.path.exists(self.marker):
            open(self.marker, "w").close()
            os._exit(1)  # a crash mid-shard: nothing written
        self.store.write_jsonl(
            "squares", index, [{"x": x, "y": x * x} for x in range(10 * index, 10 * index + 10)]
        )
        return 10


def _run(store: RunStore, shards, **kw):
    return run_fleet(lambda slot: SquareWorker.remote(store, **kw), "process", shards, n_actors=2,
                     is_done=lambda i: store.is_done("squares", i))  # fmt: skip


def test_every_shard_once_and_a_rerun_skips_them(ray_local, tmp_path):
    store = RunStore("fleet-a", home=str(tmp_path))
    report = _run(store, range(8))
    assert sorted(report.results) == list(range(8)) and report.restarts == 0
    assert 1 <= report.peak_in_flight <= 2 * 2  # backpressure: two tasks per actor at most
    assert [m["index"] for m in store.manifest("squares")] == list(range(8))
    again = _run(store, range(8))
    assert again.skipped == list(range(8)) and not again.results


def test_a_killed_actor_is_replaced_and_the_result_is_the_same(ray_local, tmp_path):
    clean = RunStore("fleet-clean", home=str(tmp_path))
    _run(clean, range(6))
    faulty = RunStore("fleet-faulty", home=str(tmp_path))
    report = _run(faulty, range(6), die_on=3, marker=str(tmp_path / "died"))
    assert report.restarts == 1 and (tmp_path / "died").exists()
    assert faulty.done_indices("squares") == clean.done_indices("squares") == list(range(6))
    assert list(faulty.iter_jsonl("squares")) == list(clean.iter_jsonl("squares"))
    # no duplicates: 60 records, each x once
    assert sorted(r["x"] for r in faulty.iter_jsonl("squares")) == list(range(60))


def test_more_actors_than_cpus_still_finish_every_shard(ray_local, tmp_path):
    # the local cluster has 2 CPUs: actors beyond them could never be placed and would hold their shards
    store = RunStore("fleet-wide", home=str(tmp_path))
    report = run_fleet(lambda slot: SquareWorker.remote(store), "process", range(8), n_actors=6,
                       is_done=lambda i: store.is_done("squares", i))  # fmt: skip
    assert sorted(report.results) == list(range(8))
    assert store.done_indices("squares") == list(range(8))


def _dies(actor, seconds: float = 30.0) -> bool:
    """Whether ``actor`` is reported dead within ``seconds`` (ray.kill lands asynchronously)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            ray.get(actor.__ray_ready__.remote(), timeout=seconds)
        except RayActorError:
            return True
        time.sleep(0.2)
    return False


def test_an_error_propagates_and_the_fleet_kills_its_actors(ray_local, tmp_path):
    store = RunStore("fleet-error", home=str(tmp_path))
    made = []

    def make(slot):
        made.append(SquareWorker.remote(store, fail_on=2))
        return made[-1]

    with pytest.raises(ValueError, match="shard 2: bad input"):
        run_fleet(make, "process", range(4), n_actors=2)
    assert len(made) == 2 and all(_dies(actor) for actor in made)
    with pytest.raises(ValueError, match="max_in_flight_per_actor is 0"):
        run_fleet(make, "process", range(4), n_actors=2, max_in_flight_per_actor=0)


def test_progress_labels_a_line_per_tenth_on_stderr_off_a_terminal(ray_local, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("ELA_PROGRESS", raising=False)
    store = RunStore("fleet-progress", home=str(tmp_path))
    run_fleet(lambda slot: SquareWorker.remote(store), "process", range(4), n_actors=2,
              is_done=lambda i: store.is_done("squares", i), progress="squares")  # fmt: skip
    lines = capsys.readouterr().err.splitlines()
    assert [line.split(" (")[0] for line in lines if line.startswith("[squares]")] == [
        f"[squares] {k}/4 shards" for k in range(1, 5)
    ]
