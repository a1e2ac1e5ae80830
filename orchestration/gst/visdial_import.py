"""Real VisDial v1.0 into the GST job: dialog files, dense annotations and precomputed image features go
into the run directory in the same layout as SimDial's, so every later stage runs unchanged."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import torch

from ela.models.text import WordTokenizer
from ela.platform.store import RunStore
from ela.platform.visdial import read_dense, read_dialogs, write_dense, write_dialogs


@dataclass
class VisDialFiles:
    train: str = ""  # VisDial v1.0 train JSON; when set it replaces SimDial
    val: str = ""  # val JSON (answers and 100 options per round)
    val_dense: str = ""  # val dense annotations (NDCG)
    test: str = ""  # optional held-out JSON with answers (the official test hides them)
    test_dense: str = ""  # its dense annotations, optional
    features: str = ""  # torch file {"image_ids": [N], "regions": [N, R, D]} covering every gold image
    pool: str = ""  # torch file {"image_ids", "regions", "captions"}: the unlabeled images for IIR


def _load_features(path: str, what: str) -> dict:
    if not path or not Path(path).is_file():
        raise FileNotFoundError(f"visdial.{what}: expected a torch file of image regions, got {path!r}")
    blob = torch.load(path, map_location="cpu", weights_only=True)
    missing = {"image_ids", "regions"} - set(blob)
    if missing:
        raise ValueError(f"visdial.{what} ({path}): missing keys {sorted(missing)}; has {sorted(blob)}")
    if blob["regions"].ndim != 3 or len(blob["regions"]) != len(blob["image_ids"]):
        raise ValueError(f"visdial.{what} ({path}): regions must be [N, R, D] with N = len(image_ids)")
    return blob


def _write_regions(store: RunStore, split: str, ids: list[int], regions: torch.Tensor) -> None:
    buf = io.BytesIO()
    torch.save({"image_ids": torch.tensor(ids), "regions": regions.half()}, buf)
    store.write_shard(f"gst/features/{split}", 0, buf.getvalue(), ext="pt")


def import_visdial(store: RunStore, files: VisDialFiles, gold_fraction: float = 1.0) -> dict:
    """Copy ``files`` into the run as gold/<split>.json (+ _dense.json), gst/scenes and gst/features."""
    blob = _load_features(files.features, "features")
    row = {int(i): k for k, i in enumerate(blob["image_ids"].tolist())}
    out, texts = {}, []
    for split, path, dense_path in (("train", files.train, ""), ("val", files.val, files.val_dense),
                                    ("test", files.test, files.test_dense)):  # fmt: skip
        if not path:
            continue
        dialogs = read_dialogs(path)
        if split == "train":
            dialogs = dialogs[: max(2, round(gold_fraction * len(dialogs)))]
        absent = [d.image_id for d in dialogs if d.image_id not in row]
        if absent:
            raise ValueError(
                f"visdial.features ({files.features}) has no regions for {split} images {absent[:5]}"
            )
        write_dialogs(store.path("gold", f"{split}.json"), dialogs, split=split)
        if dense_path:
            write_dense(store.path("gold", f"{split}_dense.json"), read_dense(dense_path).values())
        ids = [d.image_id for d in dialogs]
        scenes = [{"image_id": d.image_id, "caption": d.caption, "graph": None} for d in dialogs]
        store.write_jsonl(f"gst/scenes/{split}", 0, scenes)
        _write_regions(store, split, ids, blob["regions"][[row[i] for i in ids]])
        for d in dialogs:
            texts += [d.caption] + [
                x for r in d.rounds for x in (r.question, r.answer or "", *(r.options or ()))
            ]
        out[f"n_{split}"] = len(dialogs)
    pool = _load_features(files.pool, "pool")
    captions = pool.get("captions") or [""] * len(pool["image_ids"])
    ids = [int(i) for i in pool["image_ids"].tolist()]
    store.write_jsonl("gst/scenes/pool", 0, [{"image_id": i, "caption": c, "graph": None}
                                             for i, c in zip(ids, captions, strict=True)])  # fmt: skip
    _write_regions(store, "pool", ids, pool["regions"])
    vocab = WordTokenizer.build([*texts, *captions]).vocab
    store.write_json("gold/vocab.json", vocab)
    return {**out, "vocab": len(vocab), "pool": len(ids)}
