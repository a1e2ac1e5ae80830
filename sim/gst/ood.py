"""Out-of-domain images for GST's unlabeled pool: outdoor-like pictures with statistics unlike the
tabletop renders (sky gradients, ground, sun, trees, hills), so in-domain retrieval has work to do."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw


def ood_image(seed: int, size: int = 128) -> np.ndarray:
    """A procedural landscape ``[size, size, 3]`` uint8, deterministic by ``seed``."""
    rng = np.random.default_rng([seed, 7])
    horizon = int(size * rng.uniform(0.35, 0.7))
    sky_top, sky_low = (
        rng.uniform([20, 60, 150], [90, 140, 255]),
        rng.uniform([150, 180, 220], [230, 230, 255]),
    )
    ground = rng.uniform([30, 80, 20], [140, 170, 90]) if rng.random() < 0.7 else rng.uniform(150, 220, 3)
    t = np.linspace(0, 1, horizon)[:, None]
    img = np.empty((size, size, 3), np.float64)
    img[:horizon] = (sky_top * (1 - t) + sky_low * t)[:, None, :]
    img[horizon:] = ground
    pil = Image.fromarray(img.clip(0, 255).astype(np.uint8))
    draw = ImageDraw.Draw(pil)
    if rng.random() < 0.6:  # the sun
        cx, cy, r = rng.uniform(0, size), rng.uniform(0, horizon * 0.7), rng.uniform(size * 0.04, size * 0.1)
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=(255, 230, 120))
    for _ in range(int(rng.integers(0, 3))):  # hills
        cx, w, h = rng.uniform(0, size), rng.uniform(size * 0.3, size), rng.uniform(size * 0.05, size * 0.2)
        shade = tuple(int(c) for c in (ground * rng.uniform(0.6, 0.9)).clip(0, 255))
        draw.ellipse([cx - w / 2, horizon - h, cx + w / 2, horizon + h], fill=shade)
    for _ in range(int(rng.integers(0, 6))):  # trees
        x, h = rng.uniform(0, size), rng.uniform(size * 0.1, size * 0.3)
        base = horizon + rng.uniform(0, size - horizon)
        draw.rectangle([x - 1, base - h * 0.4, x + 1, base], fill=(90, 60, 30))
        r = h * 0.3
        draw.ellipse(
            [x - r, base - h - r * 0.2, x + r, base - h * 0.4 + r * 0.4],
            fill=(20, int(rng.uniform(90, 160)), 30),
        )
    arr = np.asarray(pil).astype(np.int16)
    arr += rng.integers(-8, 9, arr.shape, dtype=np.int16)  # sensor noise
    return arr.clip(0, 255).astype(np.uint8)
