"""The BC baseline: CLIP-RT's context encoder with a classifier head over a vocabulary's action ids."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from ela.models.cliprt.bc import BCConfig, BCPolicy, BCTrainConfig, load_bc, save_bc, train_bc
from ela.platform.progress import EpochProgress, epochs_reported_to

# the head's classes: ids that are not positions, as any vocabulary may have them
ACTIONS = [
    {"id": 7, "text": "move arm left", "delta": [0.0, 0.05, 0.0, 0.0, 0.0, 0.0, None]},
    {"id": 3, "text": "move arm right", "delta": [0.0, -0.05, 0.0, 0.0, 0.0, 0.0, None]},
    {"id": 11, "text": "open gripper", "delta": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]},
]


def _samples(n: int = 32) -> list[dict]:
    """Red frames are labelled 3, blue frames 7: the head must read the image."""
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        image = rng.integers(0, 40, (32, 32, 3), dtype=np.uint8)
        image[..., 0 if i % 2 == 0 else 2] += 200
        out.append({"image": image, "instruction": "pick up the cup", "action_id": 3 if i % 2 == 0 else 7})
    return out


def test_bc_learns_ids_from_images_and_round_trips(tmp_path):
    samples = _samples()
    cfg = BCTrainConfig(epochs=4, batch_size=16, lr=1e-3, weight_decay=0.0, threads=2)
    said = io.StringIO()
    with epochs_reported_to(EpochProgress("train bc", 1, stream=said)):  # what the study's BC task sets
        model, history = train_bc(samples, BCConfig(), cfg, load=lambda x: x, actions=ACTIONS)
    assert model.head.out_features == 3 and model.ids == [7, 3, 11]
    assert [h["epoch"] for h in history] == list(range(1, 5))
    lines = said.getvalue().splitlines()  # each epoch to the sink, which the bus takes to the job log
    assert [line.split(":")[0] for line in lines] == [f"[train bc] epoch {e}/4" for e in range(1, 5)]
    assert f"loss {history[-1]['loss']:.4g}" in lines[-1]
    assert history[-1]["loss"] < history[0]["loss"]
    policy = BCPolicy(model)
    policy.reset("pick up the cup")
    chosen = [policy.act(s["image"]) for s in samples[:8]]
    assert chosen == [3, 7, 3, 7, 3, 7, 3, 7]
    path = save_bc(model, tmp_path / "bc.pt")
    again = load_bc(path)
    assert again.actions == ACTIONS  # the head's vocabulary travels with it
    images = np.stack([s["image"] for s in samples[:4]])
    with torch.no_grad():
        assert torch.allclose(model.logits(images, ["x"] * 4), again.logits(images, ["x"] * 4), atol=1e-5)
    with pytest.raises(ValueError, match="fewer than BCTrainConfig.batch_size=16"):
        train_bc(samples[:5], BCConfig(), cfg, load=lambda x: x, actions=ACTIONS)
    with pytest.raises(ValueError, match=r"action ids \[7\] are not in the BC head's vocabulary"):
        train_bc(samples, BCConfig(), cfg, load=lambda x: x, actions=ACTIONS[1:])
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_bc(tmp_path / "nope.pt")
