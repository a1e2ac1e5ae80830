"""The feature-extraction pool on a real local Ray: same features as a direct call, exactly once."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from ela.models.clip import ClipConfig, create_clip, save_checkpoint
from ela.platform.store import RunStore
from ela.workers.features import FeatureConfig, FeatureExtractor, FeaturePool, read_features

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
    cfg = FeatureConfig(clip=ClipConfig(pretrained=str(ckpt)), batch_size=4, n_actors=2, max_in_flight=2)
    return store, cfg, shards


class RecordingPool(FeaturePool):
    """Records how many tasks were in flight at each submission."""

    def _submit(self, pending, slot, *args):
        super()._submit(pending, slot, *args)
        self.peak = max(getattr(self, "peak", 0), len(pending))


def test_pool_gives_the_direct_features_exactly_once(ray_local, setup):
    store, cfg, shards = setup
    pool = RecordingPool(cfg, actor_cpus=0.5)
    try:
        ray_local.kill(pool.actors[1])  # a dead actor: its shards go to a fresh one
        paths = pool.run(store, "images", "features")
        assert pool.restarts >= 1 and pool.peak <= cfg.max_in_flight
        assert paths == [store.shard_path("features", i, "npz") for i in range(N_SHARDS)]
        direct = FeatureExtractor(cfg)
        for i, images in enumerate(shards):
            got, want = read_features(store, "features", i), direct.extract(images)
            assert got["global"].shape == (PER_SHARD, 128) and got["patch"].shape == (PER_SHARD, 64, 128)
            np.testing.assert_allclose(got["global"], want["global"], atol=1e-5)
            np.testing.assert_allclose(got["patch"], want["patch"], atol=1e-4)
        written = {m["index"]: m["written_at"] for m in store.manifest("features")}
        assert sorted(written) == list(range(N_SHARDS))
        # a second run finds every shard done and writes nothing
        pool.peak = 0
        assert pool.run(store, "images", "features") == paths
        assert pool.peak == 0
        assert {m["index"]: m["written_at"] for m in store.manifest("features")} == written
    finally:
        pool.close()


def test_extractor_names_a_shard_without_images(setup):
    store, cfg, _ = setup
    buf = io.BytesIO()
    np.savez(buf, pixels=np.zeros((1, 8, 8, 3), np.uint8))
    store.write_shard("bad", 0, buf.getvalue(), "npz")
    with pytest.raises(ValueError, match=r"bad/shard-00000\.npz.*'images'"):
        FeatureExtractor(cfg).extract_shard(store, "bad", "bad-features", 0)
