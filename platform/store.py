"""The run directory ``<ELA_HOME>/runs/<run_id>/``: shards written exactly once, atomically.

Workers write shards under deterministic names (``silver/iter2/shard-00017.jsonl``). Each shard
is written to a hidden temporary name in the same folder, flushed and fsynced, then renamed, and
only then marked done by a small marker file ``<stage>/_done/00017.json`` (itself written the same
way). The manifest of a stage is derived from its markers, so concurrent writers never corrupt a
shared file, and readers only ever open shards that a marker lists. A retried task finds its
shard done and skips it.

Integrity is checked, not only recorded: reading a shard compares its size and sha256 with its marker
(:class:`ShardMismatch` names the shard and both values), and :meth:`RunStore.is_done` counts a shard
that no longer matches as not done, with a warning, so a resumed task writes it again. Temporary files
of writers that died mid-write (``.<name>.tmp-<pid>-...``) are removed when a writer next opens the folder.

Everything goes through an fsspec filesystem (``fsspec.core.url_to_fs``), so ``ELA_HOME`` may be
a local or NFS path, a ``file://`` URI, or shared storage such as ``s3://bucket/ela``.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import posixpath
import re
import secrets
import socket
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO

import fsspec
from fsspec.implementations.local import LocalFileSystem
from fsspec.spec import AbstractFileSystem

from ela.platform.home import ela_home

RUNS = "runs"
DONE = "_done"  # per-stage folder of done markers; stage parts may not start with "_"
_PART = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.=-]*$")  # one path component: no "/", no leading "." or "_"
_EXT = re.compile(r"^[A-Za-z0-9]+(\.[A-Za-z0-9]+)*$")  # "jsonl", "pt", "tar.gz"
_MARKER = re.compile(r"^(\d+)\.json$")
_CHUNK = 1 << 20  # bytes per write when data is given whole
# The host part of temporary names: a pid means something only on the host that wrote it (shared NFS).
_HOST = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]
# ".<name>.tmp-<pid>-<host>-<random>"; files of the older ".<name>.tmp-<pid>-<random>" count as this host's.
_TMP = re.compile(r"^\..+\.tmp-(?P<pid>\d+)-(?:(?P<host>[0-9a-f]{8})-)?[0-9a-f]{8}$")
_swept: set[str] = set()  # folders this process has cleared of dead writers' temporary files
_swept_lock = threading.Lock()

log = logging.getLogger(__name__)


class StoreError(ValueError):
    """A run id, stage, name or index that the run store cannot use, or a shard that is not there."""


class ShardMismatch(StoreError):
    """A finished shard whose bytes no longer match its marker (edited, cut or replaced after writing)."""


def _check_part(kind: str, value: str, part: str) -> None:
    if not _PART.match(part) or part in (".", ".."):
        raise StoreError(
            f"{kind} {value!r} is not allowed: component {part!r} must be a plain name (letters, digits, "
            f"'_', '.', '-', '='; not starting with '.' or '_'; no '..', no absolute paths)"
        )


def check_run_id(run_id: str) -> str:
    """``run_id`` if it is one plain path component (e.g. from :func:`new_run_id`), else StoreError."""
    if not isinstance(run_id, str) or not run_id:
        raise StoreError(f"run id {run_id!r} must be a non-empty string")
    _check_part("run id", run_id, run_id)
    return run_id


def _check_rel(kind: str, value: str) -> str:
    """A relative path of plain components separated by '/' (``silver/iter2``)."""
    if not isinstance(value, str) or not value or value.startswith("/") or "\\" in value:
        raise StoreError(f"{kind} {value!r} must be a non-empty relative path like 'silver/iter2'")
    for part in value.split("/"):
        _check_part(kind, value, part)
    return value


def _check_index(index: int) -> int:
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise StoreError(f"shard index {index!r} must be an integer >= 0")
    return index


def _check_ext(ext: str) -> str:
    if not isinstance(ext, str) or not _EXT.match(ext):
        raise StoreError(
            f"shard extension {ext!r} must look like 'jsonl', 'pt' or 'tar.gz' (no dot in front)"
        )
    return ext


def new_run_id() -> str:
    """A new run id, ``20261214-030111-4f9c21ab``: UTC time (sorts by start) + random suffix.

    Random on purpose and unseeded: two jobs started in the same second must not collide.
    """
    return f"{datetime.now(UTC):%Y%m%d-%H%M%S}-{secrets.token_hex(4)}"


def list_runs(home: str | None = None) -> list[str]:
    """The run ids under ``<home>/runs`` (default ``ELA_HOME``), sorted (oldest first for new_run_id ids)."""
    fs, root = fsspec.core.url_to_fs(home or ela_home())
    runs = posixpath.join(root, RUNS)
    if not fs.isdir(runs):
        return []
    fs.invalidate_cache(runs)
    names = [posixpath.basename(p.rstrip("/")) for p in fs.ls(runs, detail=False)]
    return sorted(n for n in names if _PART.match(n) and fs.isdir(posixpath.join(runs, n)))


class RunStore:
    """One run's directory, ``<home>/runs/<run_id>``; picklable, so actors can be handed one.

    Paths it returns are local paths when ``home`` is local (``file://`` included) and URIs with
    their protocol otherwise (``s3://bucket/ela/runs/<id>/...``).
    """

    def __init__(self, run_id: str, home: str | None = None):
        self.run_id = check_run_id(run_id)
        home = home or ela_home()
        if "://" not in home:
            home = os.path.abspath(os.path.expanduser(home))
        self.home = home
        self.fs, home_path = fsspec.core.url_to_fs(home)
        self._local = isinstance(self.fs, LocalFileSystem)
        self._root = posixpath.join(home_path.rstrip("/") or "/", RUNS, self.run_id)

    def __reduce__(self):  # rebuild the filesystem on the other side instead of pickling it
        return (RunStore, (self.run_id, self.home))

    def __repr__(self) -> str:
        return f"RunStore({self.run_id!r}, home={self.home!r})"

    # -- paths ---------------------------------------------------------------------------------

    def _url(self, fs_path: str) -> str:
        return fs_path if self._local else self.fs.unstrip_protocol(fs_path)

    def _fs_path(self, *parts: str) -> str:
        return posixpath.join(self._root, *parts)

    @property
    def root(self) -> str:
        """The run directory (path or URI)."""
        return self._url(self._root)

    def path(self, *parts: str) -> str:
        """``<root>/<parts...>``; each part is a relative path of plain names (no '..', not absolute)."""
        for part in parts:
            _check_rel("path", part)
        return self._url(self._fs_path(*parts))

    def _shard_name(self, index: int, ext: str) -> str:
        return f"shard-{_check_index(index):05d}.{_check_ext(ext)}"

    def _marker(self, stage: str, index: int) -> str:
        return self._fs_path(stage, DONE, f"{index:05d}.json")

    def shard_path(self, stage: str, index: int, ext: str = "jsonl") -> str:
        """``<root>/<stage>/shard-00017.jsonl``: the final name of shard ``index`` of ``stage``."""
        _check_rel("stage", stage)
        return self._url(self._fs_path(stage, self._shard_name(index, ext)))

    # -- atomic writes -------------------------------------------------------------------------

    def _atomic_write(self, fs_path: str, chunks: Iterable[bytes]) -> tuple[int, str]:
        """Write ``chunks`` to ``fs_path`` through :func:`atomic_file`; returns (bytes, sha256 hex)."""
        digest, size = hashlib.sha256(), 0
        with atomic_file(fs_path, self.fs) as f:
            for chunk in chunks:
                f.write(chunk)
                digest.update(chunk)
                size += len(chunk)
        return size, digest.hexdigest()

    def write_bytes(self, name: str, data: bytes) -> str:
        """Write ``data`` atomically to ``<root>/<name>`` (run-level, no manifest); returns its path."""
        _check_rel("name", name)
        self._atomic_write(self._fs_path(name), [bytes(data)])
        return self.path(name)

    def read_bytes(self, name: str) -> bytes:
        """The bytes of ``<root>/<name>``; FileNotFoundError naming the path if it does not exist."""
        fs_path = self._fs_path(_check_rel("name", name))
        if not self.fs.isfile(fs_path):
            raise FileNotFoundError(f"run {self.run_id}: no file {self._url(fs_path)}")
        return self.fs.cat_file(fs_path)

    def exists(self, name: str) -> bool:
        """Whether ``<root>/<name>`` exists."""
        return self.fs.exists(self._fs_path(_check_rel("name", name)))

    def write_json(self, name: str, obj: Any) -> str:
        """Write ``obj`` as JSON to ``<root>/<name>`` atomically (run state such as ``state.json``)."""
        return self.write_bytes(name, json.dumps(obj, indent=1, sort_keys=True).encode())

    def read_json(self, name: str, default: Any = None) -> Any:
        """The JSON at ``<root>/<name>``, or ``default`` if the file does not exist."""
        try:
            data = self.read_bytes(name)
        except FileNotFoundError:
            return default
        try:
            return json.loads(data)
        except ValueError as e:
            raise StoreError(f"run {self.run_id}: {self.path(name)} is not valid JSON: {e}") from None

    # -- shards --------------------------------------------------------------------------------

    def write_shard(
        self,
        stage: str,
        index: int,
        data: bytes | Iterable[bytes],
        ext: str = "jsonl",
        overwrite: bool = False,
    ) -> str:
        """Write shard ``index`` of ``stage`` exactly once; returns its path.

        ``data`` is bytes or an iterable of byte chunks (streamed, never held whole). If the shard
        is already done this is a no-op that returns the path, unless ``overwrite``.
        """
        final = self.shard_path(stage, index, ext)
        if not overwrite and self.is_done(stage, index):
            return final
        chunks = _chunks(data) if isinstance(data, bytes | bytearray | memoryview) else data
        return self._write_shard(stage, index, chunks, ext)

    def _write_shard(self, stage: str, index: int, chunks: Iterable[bytes], ext: str) -> str:
        """Write the shard, then its marker (size and sha256 of exactly the bytes written)."""
        name = self._shard_name(index, ext)
        size, sha = self._atomic_write(self._fs_path(stage, name), chunks)
        marker = {"index": index, "name": name, "bytes": size, "sha256": sha, "written_at": _now()}
        self._atomic_write(self._marker(stage, index), [json.dumps(marker).encode()])
        return self.shard_path(stage, index, ext)

    def write_jsonl(self, stage: str, index: int, records: Iterable[dict], overwrite: bool = False) -> str:
        """Write ``records`` as one JSON object per line to shard ``index`` of ``stage``; see write_shard."""
        if not overwrite and self.is_done(stage, index):  # skip before touching a (maybe lazy) iterable
            return self.shard_path(stage, index, "jsonl")
        return self._write_shard(stage, index, _jsonl_lines(stage, index, records), "jsonl")

    def is_done(self, stage: str, index: int) -> bool:
        """Whether shard ``index`` of ``stage`` was written completely and still matches its marker.

        A shard whose size or sha256 differs from its marker (edited, cut, replaced, deleted) is not
        done: a warning names it, and the next ``write_shard`` writes it again.
        """
        _check_rel("stage", stage)
        marker = self._marker_of(stage, _check_index(index), strict=False)
        if marker is None:
            return False
        try:
            self._check_shard(stage, index, marker)
        except ShardMismatch as e:
            log.warning("%s; counted as not done, so it is written again", e)
            return False
        return True

    def done_indices(self, stage: str) -> list[int]:
        """The indices of ``stage``'s shards that have a done marker, ascending (not verified: reading
        one checks it, :meth:`is_done` verifies it)."""
        folder = self._fs_path(_check_rel("stage", stage), DONE)
        if not self.fs.isdir(folder):
            return []
        self.fs.invalidate_cache(folder)
        names = (posixpath.basename(p) for p in self.fs.ls(folder, detail=False))
        return sorted(int(m.group(1)) for m in map(_MARKER.match, names) if m)

    def done_shards(self) -> dict[str, list[int]]:
        """Every stage of the run that has done markers -> their indices, ascending (not verified)."""
        self.fs.invalidate_cache(self._root)
        if not self.fs.isdir(self._root):
            return {}
        out: dict[str, list[int]] = {}
        for path in self.fs.find(self._root):
            folder, name = posixpath.split(posixpath.relpath(path, self._root))
            stage, done = posixpath.split(folder)
            match = _MARKER.match(name)
            if match and done == DONE and stage:
                out.setdefault(stage, []).append(int(match.group(1)))
        return {stage: sorted(indices) for stage, indices in sorted(out.items())}

    def manifest(self, stage: str) -> list[dict]:
        """One entry per finished shard of ``stage`` in index order, as its marker records it:
        ``{"index", "path", "bytes", "sha256", "written_at"}`` (``written_at``: ISO 8601 UTC)."""
        out = []
        for index in self.done_indices(stage):
            marker = self._marker_of(stage, index)
            entry = {k: marker.get(k) for k in ("index", "bytes", "sha256", "written_at")}
            out.append({**entry, "path": self._url(self._fs_path(stage, marker["name"]))})
        return out

    def read_shard(self, stage: str, index: int) -> bytes:
        """The bytes of finished shard ``index`` of ``stage``, checked against its marker.

        StoreError if it is not done; :class:`ShardMismatch` (naming the shard, the size and sha256
        its marker expects, and what the file holds) if it was changed after it was written.
        """
        _check_rel("stage", stage)
        marker = self._marker_of(stage, _check_index(index))
        if marker is None:
            raise StoreError(f"run {self.run_id}: shard {index} of stage {stage!r} is not done (no marker)")
        path = self._fs_path(stage, marker["name"])
        try:
            data = self.fs.cat_file(path)
        except FileNotFoundError:
            raise self._mismatch(stage, index, marker, None, None) from None
        sha = hashlib.sha256(data).hexdigest()
        if len(data) != marker["bytes"] or sha != marker["sha256"]:
            raise self._mismatch(stage, index, marker, len(data), sha)
        return data

    # -- markers and checks --------------------------------------------------------------------

    def _marker_of(self, stage: str, index: int, strict: bool = True) -> dict | None:
        """Shard ``index``'s marker, or None when it has none. A marker that is not one (bad JSON, keys
        missing, a name that is not this shard's) raises ShardMismatch, or with ``strict=False`` warns
        and reads as None (not done)."""
        path = self._marker(stage, index)
        try:
            raw = self.fs.cat_file(path)
        except FileNotFoundError:
            return None
        try:
            marker = json.loads(raw)
        except ValueError:
            marker = None
        name = marker.get("name") if isinstance(marker, dict) else None
        prefix = self._shard_name(index, "x")[:-1]  # "shard-00017."
        if (
            isinstance(name, str)
            and name.startswith(prefix)
            and _EXT.match(name[len(prefix) :])
            and isinstance(marker.get("bytes"), int)
            and isinstance(marker.get("sha256"), str)
        ):
            return marker
        error = ShardMismatch(
            f"run {self.run_id}: {self._url(path)} is not a done marker of shard {index} of stage {stage!r} "
            f"(expected JSON with name '{prefix}<ext>', bytes and sha256; found {raw[:120]!r})"
        )
        if strict:
            raise error
        log.warning("%s; counted as not done, so it is written again", error)
        return None

    def _check_shard(self, stage: str, index: int, marker: dict) -> None:
        """ShardMismatch unless the shard's size and sha256 are the marker's (streamed, never held whole)."""
        path = self._fs_path(stage, marker["name"])
        try:
            size = self.fs.size(path)
        except FileNotFoundError:
            raise self._mismatch(stage, index, marker, None, None) from None
        if size != marker["bytes"]:  # cheap: no need to read a shard of the wrong size
            raise self._mismatch(stage, index, marker, size, None)
        digest = hashlib.sha256()
        with self.fs.open(path, "rb") as f:
            while block := f.read(_CHUNK):
                digest.update(block)
        if digest.hexdigest() != marker["sha256"]:
            raise self._mismatch(stage, index, marker, size, digest.hexdigest())

    def _mismatch(
        self, stage: str, index: int, marker: dict, size: int | None, sha: str | None
    ) -> ShardMismatch:
        shard = self._url(self._fs_path(stage, marker["name"]))
        found = "no file" if size is None else f"{size} bytes" + (f", sha256 {sha}" if sha else "")
        return ShardMismatch(
            f"run {self.run_id}: shard {shard} (stage {stage!r}, index {index}) does not match its marker "
            f"{self._url(self._marker(stage, index))}: expected {marker['bytes']} bytes, sha256 "
            f"{marker['sha256']}; found {found}. It was changed after it was written; the stage that "
            "writes it writes it again (a resumed job reruns that stage)"
        )

    def read_jsonl(self, stage: str, index: int) -> list[dict]:
        """The records of finished JSONL shard ``index`` of ``stage``."""
        data = self.read_shard(stage, index)
        return _parse_jsonl(data, f"{self.run_id}/{stage}/{self._shard_name(index, 'jsonl')}")

    def iter_jsonl(self, stage: str) -> Iterator[dict]:
        """The records of all finished JSONL shards of ``stage``, shard by shard in index order."""
        for index in self.done_indices(stage):
            yield from self.read_jsonl(stage, index)


def as_path(path: str | os.PathLike) -> Path | str:
    """``path`` as a Path, or unchanged when it is a URL (``s3://...``: a Path would fold its ``//``)."""
    text = os.fspath(path)
    return text if "://" in text else Path(text)


def read_bytes(path: str | os.PathLike) -> bytes:
    """The bytes of a local file or of an fsspec URL (``s3://...``); FileNotFoundError if it is missing."""
    fs, where = fsspec.core.url_to_fs(os.fspath(path))
    with fs.open(where, "rb") as f:
        return f.read()


@contextmanager
def atomic_file(path: str | os.PathLike, fs: AbstractFileSystem | None = None) -> Iterator[BinaryIO]:
    """A binary file to write ``path`` through, so that a reader sees the old file or the whole new one.

    The block writes to a hidden temporary name in the same folder (created if missing); when it ends
    without an error the file is flushed, fsynced and renamed to ``path`` (replacing an older copy),
    and the folder is fsynced. On any error the temporary file is removed and ``path`` is untouched.
    A process killed mid-write leaves its temporary file (``.<name>.tmp-<pid>-<host>-<random>``); the
    first write of this process into that folder removes those whose process is gone (``sweep_temporaries``).
    ``path``: a local path or an fsspec URL (``s3://...``); with ``fs``, a path on that filesystem.
    The one writer of every file that must survive a crash: shards, markers, run state, checkpoints.
    """
    if fs is None:
        fs, path = fsspec.core.url_to_fs(os.fspath(path))
    path = os.fspath(path)
    local = isinstance(fs, LocalFileSystem)
    folder, name = posixpath.split(path)
    tmp = posixpath.join(folder, f".{name}.tmp-{os.getpid()}-{_HOST}-{secrets.token_hex(4)}")
    fs.makedirs(folder, exist_ok=True)
    if local:
        _sweep_once(folder)
    try:
        with _open_tmp(fs, tmp, local) as f:
            yield f
            if local:
                f.flush()
                os.fsync(f.fileno())
        if local:
            os.replace(tmp, path)  # atomic on POSIX, replaces an older copy
            _fsync_dir(folder)
        else:
            fs.mv(tmp, path)  # object stores: the object appears whole
    except BaseException:
        if fs.exists(tmp):
            fs.rm(tmp)
        raise


def sweep_temporaries(folder: str | os.PathLike) -> list[str]:
    """Remove the temporary files that writers of this host left in the local ``folder`` when they died
    mid-write (their pid is no longer running); returns the names removed. Files of live writers, of
    other hosts and anything else are left alone."""
    removed = []
    try:
        names = os.listdir(folder)
    except (FileNotFoundError, NotADirectoryError):
        return removed
    for name in names:
        match = _TMP.match(name)
        if not match or match["host"] not in (None, _HOST) or _pid_alive(int(match["pid"])):
            continue
        try:
            os.remove(os.path.join(folder, name))
        except FileNotFoundError:  # another process swept it just now
            continue
        removed.append(name)
    if removed:
        log.warning("removed %d temporary file(s) of dead writers in %s: %s", len(removed), folder, removed)
    return removed


def _sweep_once(folder: str) -> None:
    """:func:`sweep_temporaries` the first time this process writes into ``folder`` (one listing each)."""
    with _swept_lock:
        if folder in _swept:
            return
        _swept.add(folder)
    sweep_temporaries(folder)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    return True


def _open_tmp(fs: AbstractFileSystem, tmp: str, local: bool) -> BinaryIO:
    if local:  # O_EXCL: never write into a file another writer holds
        return open(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644), "wb")
    return fs.open(tmp, "wb")


def _chunks(data: bytes | bytearray | memoryview) -> Iterator[bytes]:
    view = memoryview(data)
    for start in range(0, len(view), _CHUNK):
        yield bytes(view[start : start + _CHUNK])


def _jsonl_lines(stage: str, index: int, records: Iterable[dict]) -> Iterator[bytes]:
    buf = io.BytesIO()
    for i, record in enumerate(records):
        try:
            buf.write(json.dumps(record, ensure_ascii=False).encode() + b"\n")
        except (TypeError, ValueError) as e:
            raise StoreError(
                f"stage {stage!r} shard {index}: record {i} is not JSON-serializable: {e}"
            ) from None
        if buf.tell() >= _CHUNK:
            yield buf.getvalue()
            buf = io.BytesIO()
    yield buf.getvalue()


def _parse_jsonl(data: bytes, where: str) -> list[dict]:
    out = []
    for n, line in enumerate(data.decode().splitlines(), start=1):
        if line.strip():
            try:
                out.append(json.loads(line))
            except ValueError as e:
                raise StoreError(f"{where} line {n} is not valid JSON: {e}") from None
    return out


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _fsync_dir(folder: str) -> None:
    """Make a rename durable: fsync the directory that holds it (POSIX; skipped where unsupported)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
