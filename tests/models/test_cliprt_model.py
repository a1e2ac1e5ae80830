"""The CLIP-RT model: eq. 5.3's context and actions, scaled cosines, eq. 5.4 through the model, the
opaque-token ablation, self-describing checkpoints, backbone errors and the paper preset."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open_clip
import pytest
import torch
import torch.nn.functional as F

from ela.models.clip.model import ClipConfig, create_clip, save_checkpoint
from ela.models.cliprt.loss import contrastive_imitation_loss, format_prompt
from ela.models.cliprt.model import (
    CLIPRT,
    CLIPRTConfig,
    cliprt_from_checkpoint,
    load_cliprt,
    read_cliprt,
    save_cliprt,
    state_hash,
)
from ela.platform.config import load_config, preset_path

SIZE = 32  # image side, pixels (the tiny ViT's 16-px patches: 2x2)
ACTIONS = [{"id": i, "text": t, "delta": [0.0] * 6 + [None]} for i, t in enumerate(["move arm left", "go"])]


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """One torch thread: two cores are shared with other test runs, and spinning threads thrash."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def model(_one_thread) -> CLIPRT:
    torch.manual_seed(0)
    return CLIPRT(ClipConfig(image_size=SIZE))


def _images(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, SIZE, SIZE, 3), dtype=np.uint8)


def _batch(n: int = 6) -> dict:
    return {
        "images": _images(n),
        "instructions": ["pick up the mug"] * (n - 2) + ["open the drawer"] * 2,
        "supervisions": ["move arm left", "go left", "move arm up", "move arm up", "open gripper", "go left"][
            :n
        ],
        "action_ids": [3, 3, 7, 7, 49, 3][:n],
    }


@torch.no_grad()
def test_context_is_image_plus_prompted_instruction(model: CLIPRT):
    images = _images(3)
    context = model.encode_context(images, ["pick up the mug"] * 3)
    assert context.shape == (3, 128)
    tokens = model.tokenizer([format_prompt("pick up the mug")])
    g_prompt = model.clip.encode_text(tokens)
    torch.testing.assert_close(context, model.encode_image(images) + g_prompt)
    as_tensor = model.encode_context(torch.from_numpy(images), ["pick up the mug"] * 3)  # uint8 tensor
    torch.testing.assert_close(as_tensor, context)
    unprompted = model.clip.encode_text(model.tokenizer(["pick up the mug"]))
    assert not torch.allclose(g_prompt, unprompted)  # the prompt of Figure 5.2 is really used
    actions = model.encode_actions(["move arm left", "open gripper"])
    torch.testing.assert_close(
        actions, model.clip.encode_text(model.tokenizer(["move arm left", "open gripper"]))
    )


@torch.no_grad()
def test_film_context_starts_as_eq_5_3_and_lets_the_instruction_change_the_image_vote(
    model: CLIPRT, tmp_path: Path
):
    path = save_cliprt(model, tmp_path / "add.pt", ACTIONS)
    film = cliprt_from_checkpoint(CLIPRTConfig(clip=ClipConfig(image_size=SIZE), fusion="film"), path)
    images, texts = _images(2), ["point at the red mug", "point at the blue can"]
    for text in texts:  # the film layer starts at zero: the checkpoint's eq. 5.3 policy exactly
        torch.testing.assert_close(
            film.encode_context(images, [text] * 2), model.encode_context(images, [text] * 2)
        )
    torch.nn.init.normal_(film.film.weight, std=0.5)  # as if trained

    def image_vote(m: CLIPRT, text: str) -> torch.Tensor:  # how the two images' contexts differ
        context = m.encode_context(images, [text] * 2)
        return context[0] - context[1]

    # eq. 5.3: the instruction adds the same vector to every image's context, so it cannot change
    # what telling the images apart votes for; the film context can
    torch.testing.assert_close(image_vote(model, texts[0]), image_vote(model, texts[1]))
    assert not torch.allclose(image_vote(film, texts[0]), image_vote(film, texts[1]), atol=1e-3)
    saved = save_cliprt(film, tmp_path / "film.pt", ACTIONS)
    again = cliprt_from_checkpoint(CLIPRTConfig(clip=ClipConfig(image_size=SIZE), fusion="film"), saved)
    assert state_hash(again) == state_hash(film)
    with pytest.raises(ValueError, match="trained with fusion='film', but CLIPRTConfig.fusion='add'"):
        cliprt_from_checkpoint(CLIPRTConfig(clip=ClipConfig(image_size=SIZE)), saved)
    with pytest.raises(ValueError, match=r"CLIPRTConfig.fusion='cross': expected one of \['add', 'film'\]"):
        CLIPRT(CLIPRTConfig(clip=ClipConfig(image_size=SIZE), fusion="cross"))


@torch.no_grad()
def test_similarity_is_scaled_cosine_plus_bias(model: CLIPRT):
    c, z = torch.randn(4, 128), torch.randn(5, 128)
    logits = model.similarity(c, z)
    cosine = F.normalize(c, dim=-1) @ F.normalize(z, dim=-1).T
    torch.testing.assert_close(logits, 10.0 * cosine - 10.0)  # the configured init
    assert float(model.logit_scale) == pytest.approx(10.0) and float(model.logit_bias) == pytest.approx(-10.0)


def test_loss_is_eq_5_4_on_the_embeddings_and_trains_scale_and_bias():
    torch.manual_seed(0)
    model = CLIPRT(ClipConfig(image_size=SIZE))
    batch = _batch()
    loss = model.loss(batch)
    context = model.encode_context(batch["images"], batch["instructions"])
    action = model.encode_actions(batch["supervisions"])
    expected = contrastive_imitation_loss(
        context, action, torch.tensor(batch["action_ids"]), model.logit_scale, model.logit_bias
    )
    torch.testing.assert_close(loss, expected)  # running each distinct text once changes nothing
    loss.backward()
    assert model.logit_bias_param.grad is not None and model.clip.logit_scale.grad is not None
    assert model.clip.visual.conv1.weight.grad.abs().sum() > 0


def test_opaque_action_text_encodes_ids_not_language():
    torch.manual_seed(0)
    model = CLIPRT(CLIPRTConfig(clip=ClipConfig(image_size=SIZE), action_text="opaque"))
    assert model.action_texts(["move arm left", "open gripper"], [17, 49]) == ["action 17", "action 49"]
    with torch.no_grad():
        a = model.encode_actions(["move arm left", "go left"], [3, 3])
    torch.testing.assert_close(a[0], a[1])  # paraphrases of one action are one token
    batch = _batch()
    assert torch.isfinite(model.loss(batch))
    with pytest.raises(ValueError, match="action_text='words'"):
        CLIPRT(CLIPRTConfig(clip=ClipConfig(image_size=SIZE), action_text="words"))


def test_checkpoint_holds_weights_and_both_configs(model: CLIPRT, tmp_path: Path, caplog):
    path = save_cliprt(model, tmp_path / "ckpt" / "cliprt.pt", ACTIONS, meta={"epoch": 3})
    payload = torch.load(path, map_location="cpu", weights_only=True)
    assert payload["kind"] == "cliprt" and payload["vocabulary"] == ACTIONS
    assert payload["configs"]["cliprt"]["clip"]["name"] == "ela-tiny"
    assert payload["configs"]["cliprt"]["clip"]["image_size"] == SIZE
    assert payload["configs"]["cliprt"]["action_text"] == "language"
    assert payload["extra"]["epoch"] == 3
    with caplog.at_level("WARNING", logger="open_clip.factory"):
        loaded = load_cliprt(path)
        assert "initialized randomly" not in caplog.text  # the backbone's weights are in the file
        create_clip(ClipConfig(image_size=SIZE))
        assert "initialized randomly" in caplog.text  # a bare architecture still says so
    assert state_hash(loaded) == state_hash(model)
    with torch.no_grad():
        torch.testing.assert_close(
            loaded.encode_context(_images(2), ["x", "y"]), model.encode_context(_images(2), ["x", "y"])
        )
    backbone = save_checkpoint(model.clip, model.cfg.clip, tmp_path / "clip.pt")
    with pytest.raises(ValueError, match="holds a 'clip' model, expected 'cliprt'"):
        read_cliprt(backbone)


def test_backbone_from_a_clip_checkpoint_and_the_errors_that_name_it(model: CLIPRT, tmp_path: Path):
    backbone = save_checkpoint(model.clip, model.cfg.clip, tmp_path / "clip.pt")
    from_file = CLIPRT(ClipConfig(image_size=SIZE, pretrained=str(backbone)))
    torch.testing.assert_close(from_file.clip.visual.conv1.weight, model.clip.visual.conv1.weight)
    with pytest.raises(ValueError, match="not an open_clip architecture; known: .*ViT-B-32"):
        CLIPRT(ClipConfig(name="ViT-Q-99"))
    with pytest.raises(FileNotFoundError, match="nowhere.pt"):
        CLIPRT(ClipConfig(pretrained=str(tmp_path / "nowhere.pt")))
    wider = save_checkpoint(
        create_clip(ClipConfig(image_size=64))[0], ClipConfig(image_size=64), tmp_path / "w.pt"
    )
    with pytest.raises(ValueError, match="w.pt"):
        CLIPRT(ClipConfig(image_size=SIZE, pretrained=str(wider)))


@dataclass
class _Root:
    model: CLIPRTConfig = field(default_factory=CLIPRTConfig)


def test_paper_preset_names_the_dfn5b_vit_h_without_downloading():
    cfg = load_config(_Root, preset_path("cliprt", "paper")).model
    assert cfg.clip.name == "ViT-H-14-378-quickgelu" and cfg.clip.pretrained == "dfn5b"
    assert cfg.clip.image_size == 0 and cfg.action_text == "language"
    assert cfg.clip.name in open_clip.list_models()
    assert cfg.clip.pretrained in open_clip.list_pretrained_tags_by_model(cfg.clip.name)
