"""The one checkpoint format (models/checkpoint.py): every model kind round-trips its weights, configs
and vocabulary and rebuilds itself; a half-written, garbage or old file is an error naming it; the
writer leaves no temporary file; the CLIP-RT and BC policies keep their action vocabulary."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import torch

from ela.models.checkpoint import FORMAT, CheckpointError, load_checkpoint, save_checkpoint
from ela.models.clip.model import ClipConfig, create_clip, load_clip
from ela.models.clip.model import save_checkpoint as save_clip
from ela.models.cliprt.bc import BCConfig, BCModel, load_bc, save_bc
from ela.models.cliprt.model import CLIPRT, CLIPRTConfig, load_cliprt, read_cliprt, save_cliprt, state_hash
from ela.models.dialog import DialogModel, DialogModelConfig
from ela.models.text import WordTokenizer

SIZE = 32  # image side, pixels
# A vocabulary unlike the shipped one: three actions whose ids are not their positions.
ACTIONS = [
    {"id": 12, "text": "nudge left", "delta": [0.0, 0.02, 0.0, 0.0, 0.0, 0.0, None]},
    {"id": 5, "text": "nudge right", "delta": [0.0, -0.02, 0.0, 0.0, 0.0, 0.0, None]},
    {"id": 40, "text": "let go", "delta": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]},
]


def _images(n: int) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (n, SIZE, SIZE, 3), dtype=np.uint8)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


def test_every_kind_round_trips_weights_configs_and_vocabulary_and_rebuilds(tmp_path):
    torch.manual_seed(0)
    cliprt = CLIPRT(CLIPRTConfig(clip=ClipConfig(image_size=SIZE), action_text="opaque"))
    path = save_cliprt(cliprt, tmp_path / "cliprt.pt", ACTIONS, meta={"epoch": 2})
    ckpt = read_cliprt(path)
    assert ckpt.kind == "cliprt" and ckpt.vocabulary == ACTIONS and ckpt.extra["epoch"] == 2
    assert ckpt.config("cliprt")["action_text"] == "opaque" and ckpt.config("open_clip")["embed_dim"] == 128
    again = load_cliprt(path)
    assert state_hash(again) == state_hash(cliprt) and again.cfg.action_text == "opaque"

    bc = BCModel(BCConfig(encoder=CLIPRTConfig(clip=ClipConfig(image_size=SIZE))), ACTIONS)
    bc_again = load_bc(save_bc(bc, tmp_path / "bc.pt", meta={"epochs": 1}))
    assert bc_again.ids == [12, 5, 40] and bc_again.actions == ACTIONS
    with torch.no_grad():
        torch.testing.assert_close(bc_again.logits(_images(2), ["x", "y"]), bc.logits(_images(2), ["x", "y"]))

    clip, _, _ = create_clip(ClipConfig(image_size=SIZE))
    clip_again, _, _, cfg = load_clip(save_clip(clip, ClipConfig(image_size=SIZE), tmp_path / "clip.pt"))
    assert cfg.image_size == SIZE and torch.equal(clip_again.logit_scale, clip.logit_scale)

    tok = WordTokenizer.build(["a red mug", "is it red"])
    dialog = DialogModel(DialogModelConfig(vocab_size=len(tok), region_dim=8, d_model=16, n_heads=2))
    dialog.save(tmp_path / "dialog.pt", tok, role="teacher")
    dialog_again, tok_again, extra = DialogModel.from_checkpoint(tmp_path / "dialog.pt")
    assert tok_again.vocab == tok.vocab and extra == {"role": "teacher"}
    assert all(torch.equal(v, dialog_again.state_dict()[k]) for k, v in dialog.state_dict().items())

    payload = torch.load(tmp_path / "dialog.pt", weights_only=True)  # plain data: safe to load
    assert payload["format"] == FORMAT and payload["kind"] == "dialog"
    assert payload["configs"]["model"]["d_model"] == 16 and payload["vocabulary"] == tok.vocab
    assert _leftovers(tmp_path) == []  # every writer renamed its temporary file away


def test_garbage_half_written_and_old_files_name_the_path(tmp_path):
    good = save_checkpoint(tmp_path / "good.pt", "toy", {"w": torch.ones(3)}, {"toy": {"n": 3}})
    half = tmp_path / "half.pt"
    half.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    for path in (half, garbage, empty):
        with pytest.raises(CheckpointError, match=rf"{path.name}.*cannot be read"):
            load_checkpoint(path)
    old = tmp_path / "old.pt"
    torch.save({"format": "ela-cliprt/1", "cliprt_config": {}, "state_dict": {}}, old)
    with pytest.raises(CheckpointError, match=r"old\.pt.*old format 'ela-cliprt/1'.*build it again"):
        load_cliprt(old)
    bare = tmp_path / "bare.pt"
    torch.save({"config": {}, "vocab": [], "state_dict": {}}, bare)  # a dialog checkpoint before FORMAT
    with pytest.raises(CheckpointError, match=r"bare\.pt.*not an ela checkpoint"):
        DialogModel.from_checkpoint(bare)
    with pytest.raises(CheckpointError, match=r"good\.pt' holds a 'toy' model, expected 'cliprt-bc'"):
        load_bc(good)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_checkpoint(tmp_path / "missing.pt")


def test_flipped_bytes_in_the_weights_fail_the_digest_naming_the_file(tmp_path):
    weights = {"w": torch.full((1024,), 1.2345), "b": torch.arange(8)}
    path = save_checkpoint(tmp_path / "toy.pt", "toy", weights, {"toy": {"n": 3}}, vocabulary=["a", "b"])
    digest = torch.load(path, weights_only=True)["digest"]
    assert digest.startswith("sha256:") and load_checkpoint(path, "toy").vocabulary == ["a", "b"]
    data = bytearray(path.read_bytes())
    at = data.index(struct.pack("<f", 1.2345) * 64)  # the tensor's bytes are stored as they are
    data[at + 64 : at + 128] = bytes(b ^ 0xFF for b in data[at + 64 : at + 128])  # 64 flipped bytes
    flipped = tmp_path / "flipped.pt"
    flipped.write_bytes(bytes(data))
    assert torch.load(flipped, weights_only=True)["weights"]["w"][16:32].ne(1.2345).all()  # it does load
    with pytest.raises(
        CheckpointError, match=rf"flipped\.pt' does not match its digest: it records '{digest}'"
    ):
        load_checkpoint(flipped)
    # The plain data is covered too: a config changed after writing is refused.
    payload = torch.load(path, weights_only=True)
    payload["configs"]["toy"]["n"] = 4
    torch.save(payload, tmp_path / "edited.pt")
    with pytest.raises(CheckpointError, match=r"edited\.pt' does not match its digest"):
        load_checkpoint(tmp_path / "edited.pt")
    payload["weights"] = {"w": "not a tensor"}
    torch.save(payload, tmp_path / "odd.pt")
    with pytest.raises(CheckpointError, match=r"odd\.pt': weights\['w'\] of the wrong type"):
        load_checkpoint(tmp_path / "odd.pt")


def test_writer_leaves_no_temp_file_and_never_a_partial_one(tmp_path):
    path = tmp_path / "ckpts" / "toy.pt"
    save_checkpoint(path, "toy", {"w": torch.zeros(2)}, {"toy": {"n": 2}}, extra={"step": np.int64(4)})
    assert _leftovers(path.parent) == [] and load_checkpoint(path, "toy").extra == {"step": 4}
    # Data that weights_only loading could not read back is refused before a byte is written, and the
    # earlier file stays as it was.
    with pytest.raises(TypeError, match=r"extra\.where.*PosixPath"):
        save_checkpoint(path, "toy", {"w": torch.ones(2)}, {"toy": {}}, extra={"where": tmp_path})
    assert torch.equal(load_checkpoint(path).weights["w"], torch.zeros(2))
    assert _leftovers(path.parent) == []


def test_a_cliprt_checkpoint_says_its_vocabulary_or_is_refused(tmp_path):
    model = CLIPRT(CLIPRTConfig(clip=ClipConfig(image_size=SIZE)))
    with pytest.raises(ValueError, match=r"actions\[1\]"):
        save_cliprt(model, tmp_path / "x.pt", [ACTIONS[0], {"id": -1, "text": "bad", "delta": [0] * 7}])
    with pytest.raises(ValueError, match=r"ids \[12\] appear more than once"):
        save_cliprt(model, tmp_path / "x.pt", [ACTIONS[0], {**ACTIONS[1], "id": 12}])
    assert not (tmp_path / "x.pt").exists()
    clip = save_clip(model.clip, model.cfg.clip, tmp_path / "clip.pt")
    with pytest.raises(CheckpointError, match="holds a 'clip' model.*ClipConfig.pretrained instead"):
        read_cliprt(clip)
