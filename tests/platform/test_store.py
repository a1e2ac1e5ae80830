"""ela.platform.store: the run directory, atomic exactly-once shards, and a writer killed mid-shard."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import signal
import subprocess
import sys
import textwrap
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import fsspec
import pytest

from ela.platform import store as store_module
from ela.platform.store import (
    RunStore,
    ShardMismatch,
    StoreError,
    atomic_file,
    check_run_id,
    list_runs,
    new_run_id,
)

STAGE = "silver/iter2"


@pytest.fixture
def home(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("ELA_HOME", str(tmp_path / "home"))
    return tmp_path / "home"


def visible_files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


# ---- paths --------------------------------------------------------------------------------------


def test_paths_are_deterministic(home):
    store = RunStore("run-a")
    assert store.root == str(home / "runs" / "run-a")
    assert store.shard_path(STAGE, 17) == str(
        home / "runs" / "run-a" / "silver" / "iter2" / "shard-00017.jsonl"
    )
    assert store.shard_path("teacher", 3, ext="pt").endswith("/teacher/shard-00003.pt")
    assert store.path("checkpoints", "student.pt") == str(
        home / "runs" / "run-a" / "checkpoints" / "student.pt"
    )
    assert RunStore("run-a", str(home)).shard_path(STAGE, 17) == store.shard_path(STAGE, 17)
    assert not (home / "runs").exists()  # naming paths writes nothing


def test_relative_home_is_made_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert RunStore("r", "rel/home").root == str(tmp_path / "rel" / "home" / "runs" / "r")


# ---- round trips --------------------------------------------------------------------------------


def test_jsonl_round_trip_and_iteration_in_index_order(home):
    store = RunStore("run-rt")
    for index in (2, 0, 1):
        path = store.write_jsonl(STAGE, index, ({"i": index, "k": k, "text": "é"} for k in range(3)))
        assert path == store.shard_path(STAGE, index)
    assert store.read_jsonl(STAGE, 1) == [{"i": 1, "k": k, "text": "é"} for k in range(3)]
    assert [(r["i"], r["k"]) for r in store.iter_jsonl(STAGE)] == [(i, k) for i in range(3) for k in range(3)]
    assert store.done_indices(STAGE) == [0, 1, 2]
    assert list(store.iter_jsonl("other")) == [] and store.done_indices("other") == []


def test_bytes_shards_run_files_and_json_state(home):
    store = RunStore("run-b")
    blob = os.urandom(3 * (1 << 20) + 5)  # more than one write chunk
    store.write_shard("features", 4, blob, ext="pt")
    assert store.read_shard("features", 4) == blob
    assert Path(store.shard_path("features", 4, "pt")).read_bytes() == blob
    store.write_shard("chunks", 0, iter([b"ab", b"", b"cd"]), ext="bin")  # an iterable of chunks
    assert store.read_shard("chunks", 0) == b"abcd"

    assert store.write_bytes("checkpoints/student.pt", b"\x00weights") == store.path("checkpoints/student.pt")
    assert store.read_bytes("checkpoints/student.pt") == b"\x00weights" and store.exists(
        "checkpoints/student.pt"
    )
    assert store.read_json("state.json") is None and store.read_json("state.json", {"stages": []}) == {
        "stages": []
    }
    store.write_json("state.json", {"stages": ["teacher"], "iter": 1})
    store.write_json("state.json", {"stages": ["teacher", "silver"], "iter": 2})  # replaced atomically
    assert store.read_json("state.json") == {"stages": ["teacher", "silver"], "iter": 2}
    with pytest.raises(FileNotFoundError, match="nothing.bin"):
        store.read_bytes("nothing.bin")
    (Path(store.root) / "broken.json").write_text("{not json")
    with pytest.raises(StoreError, match="broken.json"):
        store.read_json("broken.json")


def test_store_pickles_for_actors(home):
    store = RunStore("run-p")
    store.write_jsonl("s", 0, [{"a": 1}])
    clone = pickle.loads(pickle.dumps(store))
    assert (clone.run_id, clone.root) == (store.run_id, store.root)
    assert clone.read_jsonl("s", 0) == [{"a": 1}]


# ---- exactly once and the manifest --------------------------------------------------------------


def test_second_write_is_a_noop_unless_overwrite(home):
    store = RunStore("run-once")
    first = store.write_jsonl(STAGE, 5, [{"v": 1}])
    before = store.manifest(STAGE)

    def never_iterated():
        raise AssertionError("a done shard must not consume its records")
        yield {}

    assert store.write_jsonl(STAGE, 5, never_iterated()) == first
    assert store.write_shard(STAGE, 5, b'{"v": 2}\n') == first
    assert store.read_jsonl(STAGE, 5) == [{"v": 1}] and store.manifest(STAGE) == before
    store.write_jsonl(STAGE, 5, [{"v": 3}], overwrite=True)
    assert (
        store.read_jsonl(STAGE, 5) == [{"v": 3}] and store.manifest(STAGE)[0]["sha256"] != before[0]["sha256"]
    )
    assert visible_files(Path(store.root)) == [
        "silver/iter2/_done/00005.json",
        "silver/iter2/shard-00005.jsonl",
    ]


def test_manifest_lists_index_path_bytes_sha256_written_at(home):
    store = RunStore("run-m")
    datas = {3: b'{"a": 1}\n', 1: b'{"b": 2}\n{"c": 3}\n'}
    for index, data in datas.items():
        store.write_shard(STAGE, index, data)
    manifest = store.manifest(STAGE)
    assert [m["index"] for m in manifest] == [1, 3]
    for entry in manifest:
        data = datas[entry["index"]]
        assert set(entry) == {"index", "path", "bytes", "sha256", "written_at"}
        assert entry["path"] == store.shard_path(STAGE, entry["index"])
        assert entry["bytes"] == len(data) and entry["sha256"] == hashlib.sha256(data).hexdigest()
        written = datetime.fromisoformat(entry["written_at"])
        assert written.utcoffset() == timedelta(0) and abs(datetime.now(UTC) - written) < timedelta(days=1)
    assert store.is_done(STAGE, 1) and not store.is_done(STAGE, 2)


def test_bad_record_leaves_nothing_behind(home):
    store = RunStore("run-bad")
    with pytest.raises(StoreError, match="record 1 is not JSON-serializable"):
        store.write_jsonl(STAGE, 0, [{"ok": 1}, {"bad": object()}])
    assert not store.is_done(STAGE, 0) and store.done_indices(STAGE) == []
    assert visible_files(Path(store.root)) == []  # no final name, no temporary left over
    with pytest.raises(StoreError, match="not done"):
        store.read_jsonl(STAGE, 0)


# ---- crash safety and concurrent writers ---------------------------------------------------------

SLOW_WRITER = textwrap.dedent(
    """
    import sys, time
    from ela.platform.store import RunStore

    def chunks():
        for i in range(10_000):
            yield b"x" * 65536
            if i == 3:
                print("writing", flush=True)
                time.sleep(600)  # the parent kills us here, mid-shard

    RunStore(sys.argv[1]).write_shard(sys.argv[2], int(sys.argv[3]), chunks())
    """
)


def test_atomic_file_replaces_whole_or_not_at_all(tmp_path):
    """The one writer of shards and checkpoints: the new bytes appear whole; an error in the block
    leaves the earlier file and no temporary one."""
    path = tmp_path / "deep" / "model.pt"
    with atomic_file(path) as f:
        f.write(b"first")
    with pytest.raises(RuntimeError, match="crash"), atomic_file(str(path)) as f:
        f.write(b"half of the sec")
        raise RuntimeError("crash")
    assert path.read_bytes() == b"first" and sorted(p.name for p in path.parent.iterdir()) == ["model.pt"]
    with atomic_file(f"file://{path}") as f:  # any fsspec URL
        f.write(b"second")
    assert path.read_bytes() == b"second" and sorted(p.name for p in path.parent.iterdir()) == ["model.pt"]


def test_writer_killed_mid_shard_leaves_no_visible_shard(home):
    store = RunStore("run-kill")
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_WRITER, store.run_id, STAGE, "17"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "writing"
        folder = Path(store.root) / "silver" / "iter2"
        temps = [p for p in folder.iterdir() if p.name.startswith(".shard-00017.jsonl.tmp-")]
        assert len(temps) == 1 and temps[0].stat().st_size >= 4 * 65536  # really mid-write
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=60) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not store.is_done(STAGE, 17) and store.done_indices(STAGE) == [] and store.manifest(STAGE) == []
    assert not Path(store.shard_path(STAGE, 17)).exists()
    assert list(store.iter_jsonl(STAGE)) == []
    # the retried task writes it fine, and its first write into the folder removes the dead writer's
    # temporary file (256 KiB and more here; a killed checkpoint writer left 28 MB forever)
    store.write_jsonl(STAGE, 17, [{"retry": True}])
    assert store.done_indices(STAGE) == [17] and store.read_jsonl(STAGE, 17) == [{"retry": True}]
    assert not any(".tmp-" in p.name for p in folder.iterdir())


def test_only_temporaries_of_dead_writers_of_this_host_are_swept(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # reaped: its pid names no process now
    folder = tmp_path / "ckpts"
    folder.mkdir()
    stale = folder / f".model.pt.tmp-{dead.pid}-{store_module._HOST}-0badc0de"
    legacy = folder / f".old.pt.tmp-{dead.pid}-0badc0de"  # the name before the host part
    live = folder / f".model.pt.tmp-{os.getppid()}-{store_module._HOST}-1badc0de"
    foreign = folder / f".model.pt.tmp-{dead.pid}-ffffffff-2badc0de"  # a writer on another host
    other = folder / ".notes.tmp"
    for path in (stale, legacy, live, foreign, other):
        path.write_bytes(b"x" * 1000)
    with atomic_file(folder / "model.pt") as f:
        f.write(b"weights")
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        ["model.pt", live.name, foreign.name, other.name]
    )


# ---- integrity: shards are checked against their markers ----------------------------------------


def test_an_edited_cut_or_missing_shard_is_an_error_naming_it_and_counts_as_not_done(home, caplog):
    store = RunStore("run-sha")
    records = [{"i": i, "text": "silver answer"} for i in range(3)]
    path = Path(store.write_jsonl(STAGE, 4, records))
    good = path.read_bytes()
    marker = json.loads((path.parent / "_done" / "00004.json").read_text())
    cut = good[: good.index(b"\n") + 1]  # cut at a line boundary: still valid JSONL, one record
    edited = good.replace(b"silver", b"SILVER")  # same size, other bytes
    for bad in (cut, edited):
        path.write_bytes(bad)
        found = rf"{len(bad)} bytes, sha256 {hashlib.sha256(bad).hexdigest()}"
        expected = rf"expected {marker['bytes']} bytes, sha256 {marker['sha256']}"
        with pytest.raises(ShardMismatch, match=rf"shard {re.escape(str(path))} .*{expected}; found {found}"):
            store.read_jsonl(STAGE, 4)
        with pytest.raises(ShardMismatch, match="shard-00004.jsonl"):
            list(store.iter_jsonl(STAGE))
        caplog.clear()
        assert not store.is_done(STAGE, 4)  # a resumed task redoes it
        assert "shard-00004.jsonl" in caplog.text and "not done" in caplog.text
        assert store.write_jsonl(STAGE, 4, records) == str(path)  # written again, not skipped
        assert path.read_bytes() == good and store.read_jsonl(STAGE, 4) == records and store.is_done(STAGE, 4)
    path.unlink()
    with pytest.raises(ShardMismatch, match=r"expected \d+ bytes.*found no file"):
        store.read_shard(STAGE, 4)
    assert not store.is_done(STAGE, 4)
    # A marker that points elsewhere is not a marker: the shard is not done, reading it is refused.
    (path.parent / "_done" / "00004.json").write_text(json.dumps({**marker, "name": "../../../../x"}))
    assert not store.is_done(STAGE, 4)
    with pytest.raises(ShardMismatch, match="is not a done marker of shard 4"):
        store.read_shard(STAGE, 4)
    store.write_shard("blobs", 0, b"\x00" * 100, ext="bin")
    assert store.done_shards() == {STAGE: [4], "blobs": [0]}


CONCURRENT_WRITER = textwrap.dedent(
    """
    import sys
    from ela.platform.store import RunStore

    store, start = RunStore(sys.argv[1]), int(sys.argv[2])
    for index in list(range(start, 40, 2)) + [99]:  # both processes also write shard 99
        store.write_jsonl("shared", index, [{"index": index, "n": n} for n in range(50)])
    """
)


def test_two_processes_writing_one_stage_never_corrupt_the_manifest(home):
    store = RunStore("run-conc")
    procs = [
        subprocess.Popen([sys.executable, "-c", CONCURRENT_WRITER, store.run_id, str(s)]) for s in (0, 1)
    ]
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    assert store.done_indices("shared") == [*range(40), 99]
    manifest = store.manifest("shared")
    for entry in manifest:
        data = Path(entry["path"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == entry["sha256"] and len(data) == entry["bytes"]
    assert [r["index"] for r in store.iter_jsonl("shared")] == [
        i for i in [*range(40), 99] for _ in range(50)
    ]


# ---- other homes: file:// URIs and a non-local fsspec filesystem ---------------------------------


def test_file_uri_home_goes_through_fsspec(tmp_path):
    uri = f"file://{tmp_path / 'shared'}"
    store = RunStore("run-uri", uri)
    assert store.root == str(tmp_path / "shared" / "runs" / "run-uri")
    store.write_jsonl(STAGE, 0, [{"a": 1}])
    store.write_json("state.json", {"done": [STAGE]})
    assert RunStore("run-uri", str(tmp_path / "shared")).read_jsonl(STAGE, 0) == [{"a": 1}]
    assert list_runs(uri) == ["run-uri"] and store.read_json("state.json") == {"done": [STAGE]}


def test_non_local_filesystem_uses_uris(tmp_path):
    home = f"memory://ela-test-{uuid.uuid4().hex}"
    store = RunStore("run-mem", home)
    assert store.root == f"memory:///{home.split('://')[1]}/runs/run-mem"
    path = store.write_jsonl(STAGE, 2, [{"m": 1}])
    assert path == store.shard_path(STAGE, 2) and path.startswith("memory://")
    assert store.read_jsonl(STAGE, 2) == [{"m": 1}] and store.write_jsonl(STAGE, 2, [{"m": 9}]) == path
    assert store.manifest(STAGE)[0]["path"] == path and list_runs(home) == ["run-mem"]
    with fsspec.open(path, "rb") as f:
        assert json.loads(f.read()) == {"m": 1}
    fsspec.filesystem("memory").rm(home.split("://")[1], recursive=True)


# ---- run ids and bad names ------------------------------------------------------------------


def test_new_run_ids_are_sortable_timestamps_and_unique(home):
    ids = [new_run_id() for _ in range(200)]
    assert len(set(ids)) == 200
    for run_id in ids[:3]:
        assert re.fullmatch(r"\d{8}-\d{6}-[0-9a-f]{8}", run_id) and check_run_id(run_id) == run_id
        stamp = datetime.strptime(run_id[:15], "%Y%m%d-%H%M%S").replace(tzinfo=UTC)
        assert abs(datetime.now(UTC) - stamp) < timedelta(days=1)
    assert new_run_id()[:15] >= ids[0][:15]  # later ids never sort before earlier ones


def test_list_runs(home):
    assert list_runs() == []
    for run_id in ("20260102-000000-bbbbbbbb", "20260101-000000-aaaaaaaa"):
        RunStore(run_id).write_json("state.json", {})
    (home / "runs" / "stray-file.txt").write_text("not a run")
    (home / "runs" / ".hidden").mkdir()
    assert list_runs() == ["20260101-000000-aaaaaaaa", "20260102-000000-bbbbbbbb"]
    assert list_runs(str(home)) == list_runs()


@pytest.mark.parametrize("run_id", ["", "..", ".", "a/b", "/abs", ".hidden", "_x", "a\\b", "a b"])
def test_bad_run_ids_are_rejected(home, run_id):
    with pytest.raises(StoreError, match="run id"):
        RunStore(run_id)


@pytest.mark.parametrize(
    "stage", ["", "..", "../x", "/abs", "a/../b", "a//b", "a/", "_done", "a/_done", ".tmp"]
)
def test_bad_stages_are_rejected(home, stage):
    store = RunStore("run-x")
    for call in (
        lambda: store.shard_path(stage, 0),
        lambda: store.write_jsonl(stage, 0, [{}]),
        lambda: store.is_done(stage, 0),
        lambda: store.done_indices(stage),
    ):
        with pytest.raises(StoreError, match="stage"):
            call()
    assert not home.exists() or visible_files(home) == []


def test_bad_indices_exts_and_names_are_rejected(home):
    store = RunStore("run-y")
    for index in (-1, True, "3", 1.0):
        with pytest.raises(StoreError, match="index"):
            store.shard_path(STAGE, index)
    for ext in (".jsonl", "a/b", "", "../x"):
        with pytest.raises(StoreError, match="extension"):
            store.write_shard(STAGE, 0, b"", ext=ext)
    for name in ("../escape.json", "/etc/passwd", "a/../../b", ""):
        with pytest.raises(StoreError, match="name"):
            store.write_json(name, {})
        with pytest.raises(StoreError):
            store.path(name)
    assert not home.exists() or visible_files(home) == []
