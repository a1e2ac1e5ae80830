"""The run directory ``<ELA_HOME>/runs/<run_id>/``: shards written exactly once, atomically.

Workers write shards under deterministic names (``silver/iter2/shard-00017.jsonl``). Each shard
is written to a hidden temporary name in the same folder, flushed and fsynced, then renamed, and
only then marked done by a small marker file ``<stage>/_done/00017.json`` (itself written the same
way). The manifest of a stage is derived from its markers, so concurrent writers never corrupt a
shared file, and readers only ever open shards that a marker lists. A retried task finds its
shard done and skips it.

Everything goes through an fsspec filesystem (``fsspec.core.url_to_fs``), so ``ELA_HOME`` may be
a local or NFS path, a ``file://`` URI, or shared storage such as ``s3://bucket/ela``.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import posixpath
import re
import secrets
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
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


class StoreError(ValueError):
    """A run id, stage, name or index that the run store cannot use, or a shard that is not there."""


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
        name = self._shard_name(index, ext)
        size, sha = self._atomic_write(self._fs_path(stage, name), chunks)
        marker = {"index": index, "name": name, "bytes": size, "sha256": sha, "written_at": _now()}
        self._atomic_write(self._marker(stage, index), [json.dumps(marker).encode()])
        return final

    def write_jsonl(self, stage: str, index: int, records: Iterable[dict], overwrite: bool = False) -> str:
        """Write ``records`` as one JSON object per line to shard ``index`` of ``stage``; see write_shard."""
        if not overwrite and self.is_done(stage, index):  # skip before touching a (maybe lazy) iterable
            return self.shard_path(stage, index, "jsonl")
        return self.write_shard(stage, index, _jsonl_lines(stage, index, records), "jsonl", overwrite)

    def is_done(self, stage: str, index: int) -> bool:
        """Whether shard ``index`` of ``stage`` has been written completely."""
        _check_rel("stage", stage)
        return self.fs.exists(self._marker(stage, _check_index(index)))

    def done_indices(self, stage: str) -> list[int]:
        """The indices of the finished shards of ``stage``, ascending."""
        folder = self._fs_path(_check_rel("stage", stage), DONE)
        if not self.fs.isdir(folder):
            return []
        self.fs.invalidate_cache(folder)
        names = (posixpath.basename(p) for p in self.fs.ls(folder, detail=False))
        return sorted(int(m.group(1)) for m in map(_MARKER.match, names) if m)

    def manifest(self, stage: str) -> list[dict]:
        """One entry per finished shard of ``stage`` in index order:
        ``{"index", "path", "bytes", "sha256", "written_at"}`` (``written_at``: ISO 8601 UTC)."""
        out = []
        for index in self.done_indices(stage):
            marker = json.loads(self.fs.cat_file(self._marker(stage, index)))
            entry = {k: marker[k] for k in ("index", "bytes", "sha256", "written_at")}
            out.append({**entry, "path": self._url(self._fs_path(stage, marker["name"]))})
        return out

    def read_shard(self, stage: str, index: int) -> bytes:
        """The bytes of finished shard ``index`` of ``stage``; StoreError if it is not done."""
        if not self.is_done(stage, index):
            raise StoreError(f"run {self.run_id}: shard {index} of stage {stage!r} is not done (no marker)")
        marker = json.loads(self.fs.cat_file(self._marker(stage, index)))
        return self.fs.cat_file(self._fs_path(stage, marker["name"]))

    def read_jsonl(self, stage: str, index: int) -> list[dict]:
        """The records of finished JSONL shard ``index`` of ``stage``."""
        data = self.read_shard(stage, index)
        return _parse_jsonl(data, f"{self.run_id}/{stage}/{self._shard_name(index, 'jsonl')}")

    def iter_jsonl(self, stage: str) -> Iterator[dict]:
        """The records of all finished JSONL shards of ``stage``, shard by shard in index order."""
        for index in self.done_indices(stage):
            yield from self.read_jsonl(stage, index)


@contextmanager
def atomic_file(path: str | os.PathLike, fs: AbstractFileSystem | None = None) -> Iterator[BinaryIO]:
    """A binary file to write ``path`` through, so that a reader sees the old file or the whole new one.

    The block writes to a hidden temporary name in the same folder (created if missing); when it ends
    without an error the file is flushed, fsynced and renamed to ``path`` (replacing an older copy),
    and the folder is fsynced. On any error the temporary file is removed and ``path`` is untouched.
    ``path``: a local path or an fsspec URL (``s3://...``); with ``fs``, a path on that filesystem.
    The one writer of every file that must survive a crash: shards, markers, run state, checkpoints.
    """
    if fs is None:
        fs, path = fsspec.core.url_to_fs(os.fspath(path))
    path = os.fspath(path)
    local = isinstance(fs, LocalFileSystem)
    folder, name = posixpath.split(path)
    tmp = posixpath.join(folder, f".{name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    fs.makedirs(folder, exist_ok=True)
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
