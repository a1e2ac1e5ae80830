"""``ela bench clip``: feature-extraction images per second for 1 and 2 actors, and a batch-size sweep.

The baseline is one actor (for the pool) and the default batch size (for the sweep), measured in
the same run. Images are random 128x128 frames written as shards of a throwaway run in ELA_HOME.
"""

from __future__ import annotations

import argparse
import io
import time
from dataclasses import replace

import numpy as np

from ela.models.clip.model import ClipConfig
from ela.platform.store import RunStore, new_run_id
from ela.workers.features import FeatureActor, FeatureConfig, FeatureExtractor, extract_features


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--images", type=int, default=512, help="images per measurement")
    parser.add_argument("--shard-size", type=int, default=64, help="images per shard")
    parser.add_argument("--batch-sizes", default="8,32,64,128", help="comma-separated sweep")
    parser.add_argument("--batch-size", type=int, default=64, help="the pool's batch size (sweep baseline)")
    parser.add_argument("--pretrained", default="", help="checkpoint or tag (default: random init)")
    parser.add_argument("--cpus", type=int, default=2, help="CPUs of the local Ray")
    parser.add_argument("--no-patches", action="store_true", help="global features only")


def _write_images(store: RunStore, n: int, per_shard: int, size: int, seed: int = 0) -> int:
    rng = np.random.default_rng(seed)
    shards = -(-n // per_shard)
    for i in range(shards):
        buf = io.BytesIO()
        np.savez(buf, images=rng.integers(0, 256, (per_shard, size, size, 3), dtype=np.uint8))
        store.write_shard("images", i, buf.getvalue(), "npz")
    return shards * per_shard


def bench_pool(cfg: FeatureConfig, store: RunStore, n_images: int, n_actors: int) -> float:
    """Images per second through a pool of ``n_actors`` (actor start-up and warm-up excluded)."""
    import ray

    cfg = replace(cfg, n_actors=n_actors, threads=1)
    warm = [FeatureActor.options(num_cpus=cfg.cpus).remote(cfg) for _ in range(n_actors)]
    unused = dict(enumerate(warm))

    def make_actor(slot: int):  # the fleet starts on the warm actors; a replacement starts cold
        return unused.pop(slot) if slot in unused else FeatureActor.options(num_cpus=cfg.cpus).remote(cfg)

    try:
        ray.get([a.extract.remote(np.zeros((1, 128, 128, 3), np.uint8)) for a in warm])  # warm up
        t0 = time.perf_counter()
        extract_features(store, "images", f"features-{n_actors}", cfg, make_actor=make_actor)
        return n_images / (time.perf_counter() - t0)
    finally:
        for actor in warm:
            ray.kill(actor)


def bench_batch(cfg: FeatureConfig, images: np.ndarray, batch_size: int) -> float:
    """Images per second of one in-process extractor at ``batch_size``."""
    extractor = FeatureExtractor(replace(cfg, batch_size=batch_size, threads=0))
    extractor.extract(images[:batch_size])  # warm up
    t0 = time.perf_counter()
    extractor.extract(images)
    return len(images) / (time.perf_counter() - t0)


def run(args: argparse.Namespace) -> int:
    from ela.platform.cluster import connect

    connect(local_ok=True, num_cpus=args.cpus)
    cfg = FeatureConfig(
        clip=ClipConfig(pretrained=args.pretrained), batch_size=args.batch_size, patches=not args.no_patches
    )
    store = RunStore(f"bench-clip-{new_run_id()}")
    n = _write_images(store, args.images, args.shard_size, cfg.clip.image_size)
    print(
        f"feature pool, {n} images of {cfg.clip.image_size}px, batch {cfg.batch_size}, patches={cfg.patches}"
    )
    base = bench_pool(cfg, store, n, 1)
    print(f"  1 actor : {base:8.1f} images/s  (baseline)")
    two = bench_pool(cfg, store, n, 2)
    print(f"  2 actors: {two:8.1f} images/s  x{two / base:.2f}")
    images = np.random.default_rng(1).integers(
        0, 256, (n, cfg.clip.image_size, cfg.clip.image_size, 3), np.uint8
    )
    print("batch sweep, one in-process extractor (torch default threads)")
    sizes = [int(s) for s in args.batch_sizes.split(",") if s]
    rates = {b: bench_batch(cfg, images, b) for b in sorted(set(sizes) | {args.batch_size})}
    for b, rate in rates.items():
        mark = "  (baseline)" if b == args.batch_size else f"  x{rate / rates[args.batch_size]:.2f}"
        print(f"  batch {b:4d}: {rate:8.1f} images/s{mark}")
    return 0
