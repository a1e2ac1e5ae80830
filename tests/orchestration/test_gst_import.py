"""Real VisDial files and precomputed features enter the GST job in SimDial's layout."""

import pytest
import torch

from ela.orchestration.gst.visdial_import import VisDialFiles, import_visdial
from ela.platform.store import RunStore
from ela.platform.visdial import (
    NUM_OPTIONS,
    DenseAnnotation,
    Dialog,
    Round,
    read_dialogs,
    write_dense,
    write_dialogs,
)
from ela.workers.gst.data import read_regions, read_scenes


def _dialogs(ids):
    out = []
    for i in ids:
        options = [f"answer {k}" for k in range(NUM_OPTIONS)]
        rounds = [Round(f"question {r} about {i}?", options[r], options, r) for r in range(3)]
        out.append(Dialog(i, f"caption of {i}", rounds))
    return out


@pytest.fixture
def files(tmp_path):
    write_dialogs(tmp_path / "train.json", _dialogs([1, 2, 3, 4]), "train")
    write_dialogs(tmp_path / "val.json", _dialogs([10, 11]), "val")
    write_dense(tmp_path / "val_dense.json", [DenseAnnotation(10, 2, [1.0] + [0.0] * 99)])
    torch.save(
        {"image_ids": torch.tensor([1, 2, 3, 4, 10, 11]), "regions": torch.randn(6, 5, 8)}, tmp_path / "f.pt"
    )
    torch.save({"image_ids": torch.tensor([100, 101, 102]), "regions": torch.randn(3, 5, 8),
                "captions": ["a", "b", "c"]}, tmp_path / "pool.pt")  # fmt: skip
    return VisDialFiles(train=str(tmp_path / "train.json"), val=str(tmp_path / "val.json"),
                        val_dense=str(tmp_path / "val_dense.json"), features=str(tmp_path / "f.pt"),
                        pool=str(tmp_path / "pool.pt"))  # fmt: skip


def test_import_writes_the_simdial_layout(tmp_path, files):
    store = RunStore("real", home=str(tmp_path / "home"))
    result = import_visdial(store, files, gold_fraction=0.5)
    assert result["n_train"] == 2 and result["n_val"] == 2 and result["pool"] == 3
    assert [d.image_id for d in read_dialogs(store.path("gold", "train.json"))] == [1, 2]
    regions = read_regions(store, "val")
    blob = torch.load(files.features, weights_only=True)
    torch.testing.assert_close(regions[11], blob["regions"][5].half().float())
    assert [s["caption"] for s in read_scenes(store, "pool")] == ["a", "b", "c"]
    assert "question" in store.read_json("gold/vocab.json")


def test_missing_features_name_the_images(tmp_path, files):
    torch.save({"image_ids": torch.tensor([1, 2]), "regions": torch.randn(2, 5, 8)}, files.features)
    with pytest.raises(ValueError, match=r"no regions for train images \[3, 4\]"):
        import_visdial(RunStore("real", home=str(tmp_path / "home")), files)
    torch.save({"ids": torch.tensor([1])}, files.features)
    with pytest.raises(ValueError, match="missing keys"):
        import_visdial(RunStore("real2", home=str(tmp_path / "home")), files)
