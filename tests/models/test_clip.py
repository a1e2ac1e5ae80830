"""The CLIP backbone: the registered tiny config, checkpoints, eq. 5.2 and the retrieval figures."""

from __future__ import annotations

import math

import numpy as np
import open_clip
import pytest
import torch

from ela.models.clip.contrastive import (
    clip_contrastive_loss,
    mean_rank,
    recall_at_k,
    retrieval_metrics,
    zero_shot_accuracy,
)
from ela.models.clip.model import (
    ClipConfig,
    _resnet_tokens,
    create_clip,
    encode_images,
    encode_texts,
    load_clip,
    register_ela_configs,
    save_checkpoint,
)
from ela.models.clip.train import ClipTrainer, TrainConfig


@pytest.fixture(scope="module")
def tiny():
    torch.manual_seed(0)
    return create_clip(ClipConfig())


def _images(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, 128, 128, 3), dtype=np.uint8)


def test_tiny_config_is_registered_with_open_clip_and_builds_through_it():
    register_ela_configs()
    assert "ela-tiny" in open_clip.list_models()
    model = open_clip.create_model("ela-tiny")
    assert model.visual.image_size == (128, 128)
    assert model.visual.patch_size == (16, 16)
    assert model.context_length == 32
    assert model.text_projection.shape[1] == 128


def test_create_clip_returns_model_preprocess_and_tokenizer(tiny):
    model, preprocess, tokenizer = tiny
    from PIL import Image

    tensor = preprocess(Image.fromarray(_images(1)[0]))
    assert tuple(tensor.shape) == (3, 128, 128)
    tokens = tokenizer(["a red mug left of a blue ball"])
    assert tuple(tokens.shape) == (1, 32)
    out = encode_images(model, _images(3), patches=True)
    assert out["global"].shape == (3, 128)
    assert out["patch"].shape == (3, 64, 128)  # 8x8 patches, projected into the joint space
    np.testing.assert_allclose(np.linalg.norm(out["global"], axis=1), 1.0, atol=1e-5)
    text = encode_texts(model, tokenizer, ["a mug", "a ball"])
    assert text.shape == (2, 128)


@pytest.mark.parametrize(
    ("name", "size", "tokens"),
    [("ela-tiny", 128, 64), ("ela-tiny-p8", 96, 144), ("ela-conv", 128, 64)],
)
def test_every_ela_architecture_embeds_saves_and_reloads(name, size, tokens, tmp_path):
    torch.manual_seed(0)
    cfg = ClipConfig(name=name, image_size=size)
    model, _, _ = create_clip(cfg)
    images = _images(2)
    out = encode_images(model, images, patches=True)
    assert out["global"].shape == (2, 128) and out["patch"].shape == (2, tokens, 128)
    # the pooled feature is what encode_image gives: the spatial-token path does not change it
    pooled = encode_images(model, images)["global"]
    np.testing.assert_allclose(out["global"], pooled, atol=1e-5)
    if name == "ela-conv":  # a conv tower's tokens differ between cells: they carry where things are
        assert np.abs(out["patch"][0] - out["patch"][0].mean(0)).mean() > 1e-3
    path = save_checkpoint(model, cfg, tmp_path / f"{name}.pt")
    again, _, _, loaded = load_clip(path)
    assert loaded.name == name
    np.testing.assert_allclose(encode_images(again, images)["global"], pooled, atol=1e-5)


def test_a_conv_towers_stride_16_tokens_average_to_its_last_map():
    """Without the last ReLU, each 2x2 of ``_resnet_tokens``'s 8 x 8 cells averages to the token of the
    trained 4 x 4 map's cell (the average pools commute with the 1x1 convolutions, norms and the
    attention pool's projections)."""
    torch.manual_seed(0)
    model, _, _ = create_clip(ClipConfig(name="ela-conv", image_size=128))
    visual = model.visual
    for block in visual.layer4:
        block.act3 = torch.nn.Identity()
        for norm in (block.bn1, block.bn2, block.bn3):  # bn3 starts at zero: give every path a say
            norm.weight.data.uniform_(0.5, 1.5)
            norm.bias.data.uniform_(-0.5, 0.5)
            norm.running_mean.uniform_(-0.5, 0.5)
            norm.running_var.uniform_(0.5, 1.5)
    x = torch.randn(2, 3, 128, 128)
    with torch.no_grad():
        _, fine = _resnet_tokens(visual, x)
        coarse = visual.forward_intermediates(x, indices=[4])["image_intermediates"][0]
        cells = coarse.flatten(2).transpose(1, 2) + visual.attnpool.positional_embedding[1:]
        want = visual.attnpool.c_proj(visual.attnpool.v_proj(cells))  # [2, 16, D]
    d = fine.shape[-1]
    pooled = fine.reshape(2, 4, 2, 4, 2, d).mean(dim=(2, 4)).reshape(2, 16, d)
    torch.testing.assert_close(pooled, want, atol=1e-5, rtol=1e-4)
    odd, _, _ = create_clip(ClipConfig(name="ela-conv", image_size=112))  # a 7 x 7 map over a 3 x 3 grid
    assert encode_images(odd, _images(2), patches=True)["patch"].shape == (2, 49, 128)


def test_checkpoint_round_trips_with_its_config(tiny, tmp_path):
    model, _, tokenizer = tiny
    path = save_checkpoint(model, ClipConfig(), tmp_path / "tiny.pt", meta={"steps": 3})
    loaded, _, _, cfg = load_clip(path)
    assert cfg.name == "ela-tiny" and cfg.pretrained == str(path)
    images = _images(2, seed=1)
    np.testing.assert_allclose(
        encode_images(loaded, images)["global"], encode_images(model, images)["global"], atol=1e-6
    )
    payload = torch.load(path, weights_only=True)  # self-describing and safe to load
    assert payload["kind"] == "clip" and payload["configs"]["clip"]["name"] == "ela-tiny"
    assert payload["configs"]["open_clip"]["vision_cfg"]["patch_size"] == 16
    assert payload["extra"] == {"steps": 3}


def test_local_pretrained_file_loads_through_create_clip(tiny, tmp_path):
    model, _, _ = tiny
    path = save_checkpoint(model, ClipConfig(), tmp_path / "tiny.pt")
    loaded, _, _ = create_clip(ClipConfig(pretrained=str(path)))
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key


def test_bare_state_dict_file_loads_too(tiny, tmp_path):
    model, _, _ = tiny
    path = tmp_path / "bare.pth"
    torch.save({"state_dict": {f"module.{k}": v for k, v in model.state_dict().items()}}, path)
    loaded, _, _ = create_clip(ClipConfig(pretrained=str(path)))
    assert torch.equal(loaded.logit_scale, model.logit_scale)


def test_mismatched_checkpoint_names_the_file_and_the_difference(tiny, tmp_path):
    small, _, _ = create_clip(ClipConfig(image_size=64))
    path = save_checkpoint(small, ClipConfig(image_size=64), tmp_path / "tiny64.pt")
    with pytest.raises(ValueError, match=r"tiny64\.pt.*vision_cfg\.image_size=64"):
        create_clip(ClipConfig(pretrained=str(path)))
    bare = tmp_path / "bare64.pt"
    torch.save(small.state_dict(), bare)
    with pytest.raises(ValueError, match=r"bare64\.pt.*does not fit.*positional_embedding"):
        create_clip(ClipConfig(pretrained=str(bare)))


def test_missing_file_unknown_tag_and_unknown_name_are_clear_errors(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        create_clip(ClipConfig(pretrained=str(missing)))
    with pytest.raises(ValueError, match="not-a-tag.*tags"):
        create_clip(ClipConfig(name="ViT-B-32", pretrained="not-a-tag"))
    with pytest.raises(ValueError, match="ViT-B-32"):  # the message lists open_clip's models
        create_clip(ClipConfig(name="ela-huge"))


def test_contrastive_loss_is_eq_5_2():
    gen = torch.Generator().manual_seed(0)
    x, y = torch.randn(4, 8, generator=gen), torch.randn(4, 8, generator=gen)
    xn, yn = x / x.norm(dim=1, keepdim=True), y / y.norm(dim=1, keepdim=True)
    s = xn @ yn.T
    expected = 0.0
    for i in range(4):
        expected += math.log(math.exp(s[i, i]) / torch.exp(s[i]).sum()) + math.log(
            math.exp(s[i, i]) / torch.exp(s[:, i]).sum()
        )
    expected = -expected / (2 * 4)
    assert clip_contrastive_loss(x, y).item() == pytest.approx(expected, rel=1e-5)
    # perfectly aligned pairs at CLIP's maximum scale: near zero
    eye = torch.eye(4)
    assert clip_contrastive_loss(eye, eye, 100.0).item() < 1e-6
    # two pairs with one caption: the target is split between them, so the best loss is its entropy
    same = torch.tensor([[1, 1, 0, 0], [1, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=torch.bool)
    images = torch.stack([eye[0], eye[1] * 0.01 + eye[0], eye[2], eye[3]])
    texts = torch.stack([eye[0], eye[0], eye[2], eye[3]])
    soft = clip_contrastive_loss(images, texts, 100.0, same).item()
    assert soft == pytest.approx(math.log(2) / 2, rel=1e-3)  # both images fit the shared caption


def test_recall_and_zero_shot_figures():
    assert recall_at_k(np.eye(5), (1, 5)) == {1: 1.0, 5: 1.0}
    sim = np.eye(4)
    sim[0] = [0.5, 0.9, 0.0, 0.0]  # query 0's match ranks second
    assert recall_at_k(sim, (1, 2)) == {1: 0.75, 2: 1.0}
    assert recall_at_k(np.zeros((4, 4)), (1,)) == {1: 0.0}  # ties count against
    assert mean_rank(sim) == 1.25 and mean_rank(np.zeros((4, 4))) == 4.0
    metrics = retrieval_metrics(np.eye(3), np.eye(3))
    assert metrics == {"i2t_r1": 1.0, "i2t_r5": 1.0, "i2t_mean_rank": 1.0,
                       "t2i_r1": 1.0, "t2i_r5": 1.0, "t2i_mean_rank": 1.0}  # fmt: skip
    assert zero_shot_accuracy(np.eye(3), np.eye(3), np.array([0, 1, 0])) == pytest.approx(2 / 3)


def test_trainer_lowers_the_loss_on_separable_pairs():
    cfg = ClipConfig(image_size=32)  # 2x2 patches: colours need no more, and it runs in seconds
    torch.manual_seed(0)  # the initial weights, whatever ran before
    model, _, tokenizer = create_clip(cfg)
    colours = {"red": (220, 30, 30), "green": (30, 200, 30), "blue": (30, 30, 220), "yellow": (230, 220, 30)}
    images, captions = [], []
    for i in range(64):
        name = list(colours)[i % 4]
        image = np.full((32, 32, 3), 90, np.uint8)
        left = (i // 4) % 2 == 0
        image[8:24, (2 if left else 18) : (14 if left else 30)] = colours[name]
        images.append(image)
        captions.append(f"a {name} square")  # the side is a nuisance here
    images = np.stack(images)
    ids = np.array([sorted(set(captions)).index(c) for c in captions])
    tokens = tokenizer(captions)
    trainer = ClipTrainer(
        model, TrainConfig(batch_size=32, lr=2e-3, warmup_steps=5, shift_pixels=2, threads=2), total_steps=40
    )
    first = trainer.fit_epoch(images, tokens, ids, epoch=0)["loss"]
    for epoch in range(1, 20):
        last = trainer.fit_epoch(images, tokens, ids, epoch=epoch)["loss"]
    assert last < first - 0.5  # from about log(32) towards the floor log(8) (eight pairs per caption)
    model.eval()
    names = sorted(set(captions))
    predicted = np.argmax(encode_images(model, images)["global"] @ encode_texts(model, tokenizer, names).T, 1)
    assert (predicted == ids).mean() >= 0.7  # chance: 1/4 (40 steps; two colours may still share a code)
