"""One self-describing checkpoint format for every ela model, and its one atomic writer.

A checkpoint is one ``torch.save`` file holding a dict of plain data and tensors:

    format      "ela-checkpoint/2" (files of older formats raise an error that says so)
    kind        what the weights are: "clip", "cliprt", "cliprt-bc", "dialog", "grounding", ...
    configs     {name: config as a dict}: what rebuilds the model (dataclasses are stored as asdict)
    vocabulary  the model's vocabulary, or None: a tokenizer's words (dialog models), or a CLIP-RT
                policy's language actions, one {"id", "text", "delta"} per action in head order
    extra       JSON-like facts about the run that wrote it (epoch, role, learner config, metrics)
    weights     the state dict, on the CPU
    digest      "sha256:<hex>" of everything above (:func:`payload_digest`): the weights' bytes, dtypes
                and shapes, and the plain data

:func:`save_checkpoint` writes it through ``ela.platform.store.atomic_file`` (a temporary name in the
same folder, fsync, rename), so a reader finds the old file or the whole new one, never half of one.
:func:`load_checkpoint` reads it with ``torch.load(weights_only=True)`` and recomputes the digest, so
flipped bytes in a weight are an error, not a silently different model; every error names the file.
Files of this format written before digests existed have none and load unchecked.
Each model module keeps its own small ``save_*``/``load_*`` on top (the configs it stores, how it
rebuilds itself); the file layout and the writing live only here.
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any

import fsspec
import torch
from fsspec.implementations.local import LocalFileSystem

from ela.models.text import WordTokenizer
from ela.platform.store import as_path, atomic_file, read_bytes

FORMAT = "ela-checkpoint/2"
KEYS = ("format", "kind", "configs", "vocabulary", "extra", "weights")  # "digest" too, since it was added
OLD_FORMATS = ("ela-clip/1", "ela-cliprt/1", "ela-cliprt-bc/1")  # one format per model, before this one


class CheckpointError(ValueError):
    """A file that is not a checkpoint this ela can use (the message names the file and why)."""


@dataclass
class Checkpoint:
    """A checkpoint in memory: what :func:`load_checkpoint` returns and :meth:`save` writes."""

    kind: str  # what the weights are ("clip", "cliprt", ...)
    weights: dict[str, torch.Tensor]  # the state dict
    configs: dict[str, Any] = field(default_factory=dict)  # name -> config dict (rebuilds the model)
    vocabulary: list | None = None  # tokenizer words or language actions (see the module docstring)
    extra: dict[str, Any] = field(default_factory=dict)  # JSON-like facts about the run
    path: str = ""  # the file it was loaded from or last saved to

    def save(self, path: str | os.PathLike) -> Path | str:
        """Write this checkpoint to ``path`` atomically (the folder is created); returns the path."""
        out = save_checkpoint(path, self.kind, self.weights, self.configs, self.vocabulary, self.extra)
        self.path = str(out)
        return out

    def config(self, name: str) -> dict[str, Any]:
        """The stored config ``name``; CheckpointError naming the file if it has none by that name."""
        if name not in self.configs:
            raise CheckpointError(
                f"checkpoint {self.path!r} ({self.kind}) has no config {name!r}; it has "
                f"{sorted(self.configs)}"
            )
        return self.configs[name]

    def load_into(self, model: torch.nn.Module) -> torch.nn.Module:
        """Load :attr:`weights` into ``model`` strictly; CheckpointError naming the file if they differ."""
        try:
            model.load_state_dict(self.weights, strict=True)
        except RuntimeError as e:
            raise CheckpointError(
                f"checkpoint {self.path!r}: its {self.kind} weights do not fit: {e}"
            ) from None
        return model


def save_checkpoint(
    path: str | os.PathLike,
    kind: str,
    weights: Mapping[str, torch.Tensor],
    configs: Mapping[str, Any],
    vocabulary: Sequence | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Path | str:
    """Write one checkpoint file to ``path`` (temporary name, fsync, rename); returns the path.

    ``weights``: a state dict (copied to the CPU). ``configs``: name -> a config dataclass or a dict
    of plain data, the arguments that rebuild the model. ``vocabulary``: the model's words or
    actions, or None. ``extra``: plain data about the run. Plain data is what
    ``torch.load(weights_only=True)`` reads back (None, bool, int, float, str, lists, tuples, dicts
    with str keys, tensors); anything else raises TypeError naming its key, before a byte is written.
    """
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"save_checkpoint {str(path)!r}: kind={kind!r}, expected a non-empty string")
    payload = {
        "format": FORMAT,
        "kind": kind,
        "configs": {
            name: _plain(asdict(c) if is_dataclass(c) else c, f"configs.{name}")
            for name, c in configs.items()
        },
        "vocabulary": None if vocabulary is None else _plain(list(vocabulary), "vocabulary"),
        "extra": _plain(dict(extra or {}), "extra"),
        "weights": {k: v.detach().cpu() for k, v in weights.items()},
    }
    payload["digest"] = payload_digest(payload)
    with atomic_file(path) as f:
        torch.save(payload, f)
    return as_path(path)


def read_file(path: str | os.PathLike) -> Any:
    """What ``torch.load(path, weights_only=True)`` gives, on the CPU; errors name the file:
    FileNotFoundError when it is missing, CheckpointError when it cannot be read (half-written,
    garbage, or holding objects that are not plain data)."""
    path = os.fspath(path)
    fs, where = fsspec.core.url_to_fs(path)  # a local file or shared storage (ELA_HOME=s3://...)
    fs.invalidate_cache(where)  # an object store's listing cached before another process wrote the file
    if not fs.isfile(where):
        raise FileNotFoundError(f"checkpoint {path!r} does not exist")
    try:
        if isinstance(fs, LocalFileSystem):
            return torch.load(path, map_location="cpu", weights_only=True)
        return torch.load(io.BytesIO(read_bytes(path)), map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises RuntimeError, UnpicklingError, EOFError, ... by what is wrong
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        reason = first.split(". ")[0][:160]  # torch's first sentence; the rest is advice that does not apply
        raise CheckpointError(
            f"checkpoint {path!r} cannot be read ({type(e).__name__}: {reason}); a half-written or foreign "
            "file? write it again"
        ) from None


def is_ela_checkpoint(payload: Any) -> bool:
    """Whether ``payload`` (from :func:`read_file`) claims to be an ela checkpoint of any format."""
    return isinstance(payload, dict) and isinstance(payload.get("format"), str) and "ela" in payload["format"]


def from_payload(
    payload: Any, path: str | os.PathLike, kind: str | Sequence[str] | None = None
) -> Checkpoint:
    """The :class:`Checkpoint` in ``payload`` read from ``path``, checked for its format, its keys and
    (if given) its ``kind`` or one of several kinds; CheckpointError naming the file otherwise."""
    path = os.fspath(path)
    if not isinstance(payload, dict) or "format" not in payload:
        raise CheckpointError(
            f"checkpoint {path!r} is not an ela checkpoint (no 'format' key; expected {FORMAT!r}); "
            "a file written by an ela before that format, or by another program? build it again"
        )
    found = payload["format"]
    if found in OLD_FORMATS:
        raise CheckpointError(
            f"checkpoint {path!r} has the old format {found!r}; this ela reads {FORMAT!r}: delete it and "
            "build it again (train again, or rerun the stage or command that wrote it)"
        )
    if found != FORMAT:
        raise CheckpointError(f"checkpoint {path!r}: format {found!r}, expected {FORMAT!r}")
    missing = [k for k in KEYS if k not in payload]
    if missing:
        raise CheckpointError(
            f"checkpoint {path!r}: missing {', '.join(map(repr, missing))} (format {FORMAT})"
        )
    types = {"kind": str, "configs": dict, "vocabulary": (list, type(None)), "extra": dict, "weights": dict}
    wrong = [k for k, t in types.items() if not isinstance(payload[k], t)]
    if not wrong:
        wrong = [f"weights[{k!r}]" for k, v in payload["weights"].items() if not isinstance(v, torch.Tensor)]
    if wrong:
        raise CheckpointError(f"checkpoint {path!r}: {', '.join(wrong)} of the wrong type (format {FORMAT})")
    if "digest" in payload:
        expected, actual = payload["digest"], payload_digest(payload)
        if expected != actual:
            raise CheckpointError(
                f"checkpoint {path!r} does not match its digest: it records {expected!r}, its contents "
                f"hash to {actual!r}; the file was changed or damaged after it was written: build it again"
            )
    kinds = [kind] if isinstance(kind, str) else list(kind or ())
    if kinds and payload["kind"] not in kinds:
        raise CheckpointError(
            f"checkpoint {path!r} holds a {payload['kind']!r} model, expected {' or '.join(map(repr, kinds))}"
        )
    return Checkpoint(
        kind=payload["kind"],
        weights=payload["weights"],
        configs=payload["configs"],
        vocabulary=payload["vocabulary"],
        extra=payload["extra"],
        path=path,
    )


def load_checkpoint(path: str | os.PathLike, kind: str | Sequence[str] | None = None) -> Checkpoint:
    """Read the checkpoint at ``path`` with ``torch.load(weights_only=True)``; see :func:`from_payload`."""
    return from_payload(read_file(path), path, kind)


class VocabCheckpoint:
    """Checkpoints of a word-vocabulary model: an ``nn.Module`` built as ``cls(config_cls(**fields))``
    that keeps ``self.cfg``; its vocabulary is its tokenizer's words. A subclass names its checkpoint
    kind and its config class: ``class DialogModel(nn.Module, VocabCheckpoint, kind="dialog",
    config=DialogModelConfig)``."""

    kind: str  # the checkpoints' kind
    config_cls: type  # the dataclass its constructor takes

    def __init_subclass__(cls, kind: str = "", config: type | None = None, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if kind:
            cls.kind = kind
        if config is not None:
            cls.config_cls = config

    def checkpoint(self, tokenizer: WordTokenizer, **extra: Any) -> Checkpoint:
        """The weights, the config that built them and the tokenizer's words, plus ``extra`` facts."""
        return Checkpoint(self.kind, self.state_dict(), {"model": asdict(self.cfg)}, tokenizer.vocab, extra)

    def save(self, path: str | os.PathLike, tokenizer: WordTokenizer, **extra: Any) -> Path | str:
        """Write :meth:`checkpoint` to ``path`` atomically; returns the path."""
        return self.checkpoint(tokenizer, **extra).save(path)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike) -> tuple[Any, WordTokenizer, dict]:
        """→ (the model in eval mode, its tokenizer, the checkpoint's ``extra`` facts)."""
        ckpt = load_checkpoint(path, cls.kind)
        try:
            cfg = cls.config_cls(**ckpt.config("model"))
        except TypeError as e:
            raise CheckpointError(
                f"checkpoint {ckpt.path!r}: its model config does not fit {cls.__name__}: {e}"
            ) from None
        model = ckpt.load_into(cls(cfg))
        return model.eval(), WordTokenizer(ckpt.vocabulary or ()), ckpt.extra


def payload_digest(payload: Mapping[str, Any]) -> str:
    """``"sha256:<hex>"`` of a checkpoint payload's format, kind, configs, vocabulary, extra and weights
    (each tensor's dtype, shape and bytes), in a canonical order: what ``digest`` records, loading checks."""
    digest = hashlib.sha256()
    for key in KEYS:
        digest.update(key.encode())
        _feed(digest, payload.get(key))
    return f"sha256:{digest.hexdigest()}"


def _feed(digest: Any, value: Any) -> None:
    """Add ``value`` to ``digest``, tagged by type, so that no two plain values hash alike."""
    if isinstance(value, torch.Tensor):
        flat = value.detach().cpu().contiguous().reshape(-1)
        data = flat.view(torch.uint8).numpy().tobytes() if flat.numel() else b""
        digest.update(f"x{value.dtype}{tuple(value.shape)}{len(data)}:".encode() + data)
    elif isinstance(value, Mapping):
        digest.update(f"d{len(value)}:".encode())
        for key in sorted(value, key=str):
            _feed(digest, key)
            _feed(digest, value[key])
    elif isinstance(value, list | tuple):
        digest.update(f"{'l' if isinstance(value, list) else 't'}{len(value)}:".encode())
        for item in value:
            _feed(digest, item)
    elif value is None or isinstance(value, bool | int | float | str):
        text = repr(value).encode()
        digest.update(f"{type(value).__name__[0]}{len(text)}:".encode() + text)
    else:
        raise TypeError(f"checkpoint digest: a {type(value).__name__} is not plain data")


def _plain(value: Any, where: str) -> Any:
    """``value`` as plain data that ``weights_only`` loading accepts (numpy and other number types
    become Python numbers); TypeError naming ``where`` for anything else."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:  # numpy scalars, 0-d arrays
        value = value.item()
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value)
    if isinstance(value, (list, tuple)):
        items = [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if isinstance(value, list) else tuple(items)
    if isinstance(value, Mapping):
        out = {}
        for key, v in value.items():
            if not isinstance(key, str):
                raise TypeError(f"checkpoint {where}: key {key!r} is a {type(key).__name__}, expected str")
            out[key] = _plain(v, f"{where}.{key}")
        return out
    raise TypeError(
        f"checkpoint {where}: a {type(value).__name__} ({value!r:.60}) is not plain data "
        "(None, bool, int, float, str, list, tuple, dict, tensor)"
    )
