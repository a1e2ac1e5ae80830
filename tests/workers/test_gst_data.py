"""GST's region shards: the CLIP global token, then the patch tokens, of one forward pass, written once."""

from __future__ import annotations

import io

import numpy as np
import torch

from ela.models.clip.model import ClipConfig, create_clip, encode_images, load_clip, save_checkpoint
from ela.platform.store import RunStore
from ela.workers.gst.data import RegionWorker, read_regions


def test_regions_are_the_clip_tokens_of_each_image(tmp_path):
    torch.manual_seed(0)
    ckpt = str(save_checkpoint(create_clip(ClipConfig())[0], ClipConfig(), tmp_path / "clip.pt"))
    store = RunStore("gst-regions", home=str(tmp_path))
    images = np.random.default_rng(0).integers(0, 256, (5, 128, 128, 3), dtype=np.uint8)
    ids = np.array([7, 8, 9, 10, 11])
    buf = io.BytesIO()
    np.savez(buf, images=images, image_ids=ids)
    store.write_shard("gst/images/train", 0, buf.getvalue(), ext="npz")
    worker = RegionWorker(store, ckpt)
    assert worker.encode_shard("train", 0) == 5
    assert worker.encode_shard("train", 0) == 0  # done: not written again
    want = encode_images(load_clip(ckpt)[0].eval(), images, patches=True)
    regions = read_regions(store, "train")
    assert sorted(regions) == ids.tolist()
    for k, image_id in enumerate(ids.tolist()):
        r = regions[image_id]
        assert r.shape == (65, 128) and r.dtype == torch.float32
        # stored as float16: the one-pass tokens rounded the same way
        torch.testing.assert_close(r[0], torch.from_numpy(want["global"][k]).half().float(), rtol=0, atol=0)
        torch.testing.assert_close(r[1:], torch.from_numpy(want["patch"][k]).half().float(), rtol=0, atol=0)
