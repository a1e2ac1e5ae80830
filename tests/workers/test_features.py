"""The one CLIP feature encoder and the feature pool on a real local Ray: the same features as one
forward pass, every shard exactly once, also when an actor dies mid-shard."""

from __future__ import annotations

import io
import os

import numpy as np
import pytest
import ray
import torch

from ela.models.clip.model import ClipConfig, create_clip, encode_images, save_checkpoint
from ela.platform.store import RunStore
from ela.workers.features import (
    FeatureConfig,
    FeatureExtractor,
    clip_image_features,
    extract_features,
    read_features,
)

N_SHARDS, PER_SHARD = 5, 6


@pytest.fixture
def setup(ela_home, tmp_path):
    torch.manual_seed(3)
    model, _, _ = create_clip(ClipConfig())
    ckpt = save_checkpoint(model, ClipConfig(), tmp_path / "tiny.pt")
    store = RunStore("features-test")
    rng = np.random.default_rng(0)
    shards = []
    for i in range(N_SHARDS):
        images = rng.integers(0, 256, (PER_SHARD, 128, 128, 3), dtype=np.uint8)
        buf = io.BytesIO()
        np.savez(buf, images=images)
        store.write_shard("images", i, buf.getvalue(), "npz")
        shards.append(images)
    cfg = FeatureConfig(clip=ClipConfig(pretrained=str(ckpt)), batch_size=4, cpus=0.5)
    return store, cfg, shards


class DyingExtractor(FeatureExtractor):
    """Dies once mid-shard on shard ``die_on`` (a marker file says it did): nothing written."""

    def __init__(self, cfg: FeatureConfig, die_on: int, marker: str):
        super().__init__(cfg)
        self.die_on, self.marker = die_on, marker

    def extract_shard(self, store, in_stage, out_stage, index):
        if index == self.die_on and not os.path.exists(self.marker):
            open(self.marker, "w").close()
            os._exit(1)
        return super().extract_shard(store, in_stage, out_stage, index)


DyingActor = ray.remote(num_cpus=0.5, max_restarts=0)(DyingExtractor)


def test_batches_are_forward_passes_of_batch_size_images():
    torch.manual_seed(0)
    model, _, _ = create_clip(ClipConfig())
    rng = np.random.default_rng(1)
    for side in (128, 96):  # the model's side, and one it resizes
        images = rng.integers(0, 256, (7, side, side, 3), dtype=np.uint8)
        whole = encode_images(model, images, patches=True)
        one = clip_image_features(model, images, batch_size=7, patches=True)
        assert one.keys() == whole.keys() == {"global", "patch"}
        assert one["global"].shape == (7, 128) and one["patch"].shape == (7, 64, 128)
        got = clip_image_features(model, images, batch_size=3, patches=True)
        parts = [clip_image_features(model, images[i : i + 3], batch_size=3, patches=True) for i in (0, 3, 6)]
        for key in whole:
            np.testing.assert_array_equal(one[key], whole[key])
            # a pass of 3 images and one of 7 may round the last bit apart (BLAS picks its kernel by size)
            np.testing.assert_array_equal(got[key], np.concatenate([p[key] for p in parts]))
            np.testing.assert_allclose(got[key], whole[key], atol=1e-6)
        assert clip_image_features(model, images, batch_size=2).keys() == {"global"}
    with pytest.raises(ValueError, match="batch_size=0"):
        clip_image_features(model, images, batch_size=0)
    with pytest.raises(ValueError, match="0 images"):
        clip_image_features(model, images[:0])


def test_pool_gives_the_direct_features_exactly_once(ray_local, setup, tmp_path):
    store, cfg, shards = setup
    first = extract_features(store, "images", "features", cfg, indices=[0, 1])  # FeatureActors
    assert sorted(first.results) == [0, 1] and first.restarts == 0
    marker = str(tmp_path / "died")
    report = extract_features(store, "images", "features", cfg,
                              make_actor=lambda slot: DyingActor.remote(cfg, 3, marker))  # fmt: skip
    assert os.path.exists(marker) and report.restarts == 1
    assert report.skipped == [0, 1] and sorted(report.results) == [2, 3, 4]
    assert 1 <= report.peak_in_flight <= cfg.max_in_flight_per_actor * cfg.n_actors
    paths = {**first.results, **report.results}
    assert paths == {i: store.shard_path("features", i, "npz") for i in range(N_SHARDS)}
    direct = FeatureExtractor(cfg)
    for i, images in enumerate(shards):
        got, want = read_features(store, "features", i), direct.extract(images)
        assert got["global"].shape == (PER_SHARD, 128) and got["patch"].shape == (PER_SHARD, 64, 128)
        np.testing.assert_allclose(got["global"], want["global"], atol=1e-6)
        np.testing.assert_allclose(got["patch"], want["patch"], atol=1e-5)
    written = {m["index"]: m["written_at"] for m in store.manifest("features")}
    assert sorted(written) == list(range(N_SHARDS))
    # a third run finds every shard done, starts no actor and writes nothing
    again = extract_features(store, "images", "features", cfg, make_actor=None)
    assert again.skipped == list(range(N_SHARDS)) and not again.results and again.peak_in_flight == 0
    assert {m["index"]: m["written_at"] for m in store.manifest("features")} == written


def test_extractor_names_a_shard_without_images(setup):
    store, cfg, _ = setup
    buf = io.BytesIO()
    np.savez(buf, pixels=np.zeros((1, 8, 8, 3), np.uint8))
    store.write_shard("bad", 0, buf.getvalue(), "npz")
    with pytest.raises(ValueError, match=r"bad/shard-00000\.npz.*'images'"):
        FeatureExtractor(cfg).extract_shard(store, "bad", "bad-features", 0)
