"""CLIP pretraining on the sim: captions from a scene graph, rendered pairs, a smoke pretraining run."""

from __future__ import annotations

import random

import numpy as np
import pytest

from ela.models.clip.model import ClipConfig, create_clip, load_clip, save_checkpoint
from ela.models.clip.train import TrainConfig
from ela.orchestration.commands.pretrain_clip import (
    PretrainConfig,
    checkpoint_path,
    ensure_pretrained_clip,
    resolve_clip,
)
from ela.platform.tracking import Tracker
from ela.sim.world.captions import (
    SCENE_TEMPLATES,
    canonical_caption,
    category_prompt,
    object_caption,
    scene_caption,
    visible_objects,
)
from ela.workers.clip.data import PairDataConfig, crop_square, load_split, scene_pairs


def _obj(i, category, color, box, visible=1.0):
    return {"id": i, "name": f"{color} {category}", "category": category, "color": color, "size": "small",
            "position": [0.5, 0.0, 0.02], "quat": [1, 0, 0, 0], "box": box, "visible": visible}  # fmt: skip


GRAPH = {
    "seed": 7,
    "table": {"color": "white", "texture": "wood"},
    "lighting": "day",
    "objects": [
        _obj(0, "mug", "red", [10, 50, 30, 70]),
        _obj(1, "apple", "green", [80, 50, 100, 70]),
        _obj(2, "toy_car", "blue", [50, 50, 60, 70]),
        _obj(3, "box", "yellow", None, visible=0.0),
    ],
    "fixtures": [],
    "relations": [{"subject": 0, "relation": "left of", "object": 1}],
}


def test_captions_name_objects_colours_counts_and_relations():
    assert [o["id"] for o in visible_objects(GRAPH)] == [0, 2, 1]  # left to right; the hidden box dropped
    assert canonical_caption(GRAPH) == "from left to right: a red mug, a blue toy car and a green apple"
    rng = random.Random(0)
    by_template = {t: scene_caption(GRAPH, rng, t) for t in SCENE_TEMPLATES}
    assert by_template["count"] == "three objects on the table: one apple, one mug and one toy car"
    assert by_template["relation"].startswith("a red mug left of a green apple")
    assert by_template["colours"].startswith("blue, green and red things")
    assert by_template["where"] == "a red mug on the left and a green apple on the right"
    assert "white wood table" in by_template["list"]
    assert all("yellow" not in c for c in by_template.values())
    phrasings = {scene_caption(GRAPH, rng) for _ in range(40)}
    assert len(phrasings) >= 6  # varied
    crops = {object_caption(GRAPH["objects"][1], rng) for _ in range(40)}
    assert "a photo of an apple" in crops or "a photo of a green apple" in crops
    assert all("apple" in c for c in crops)
    assert category_prompt("toy_car") == "a photo of a toy car"


def test_scene_pairs_are_the_image_plus_crops_of_its_objects():
    rgb = np.zeros((128, 128, 3), np.uint8)
    rgb[50:70, 10:30] = (255, 0, 0)
    cfg = PairDataConfig(crops_per_scene=2, captions_per_scene=3)
    pairs = scene_pairs(GRAPH, rgb, cfg, seed=1)
    assert [p["kind"] for p in pairs] == ["scene", "crop", "crop"]
    assert len(pairs[0]["captions"]) == 3 and pairs[0]["canonical"] == canonical_caption(GRAPH)
    assert {p["category"] for p in pairs[1:]} == {"mug", "apple"}  # the two largest boxes
    mug = next(p for p in pairs if p["category"] == "mug")
    assert mug["image"].shape == (128, 128, 3) and mug["image"][64, 64, 0] > 200  # the red mug fills it
    assert crop_square(rgb, [10, 50, 30, 70], 0.0, 32).shape == (32, 32, 3)


# 400 scenes x 8 epochs (26 steps of 64 pairs each): a third of the 24 epochs this test once trained, and
# the pairs render in under half the time since renderers share their GL context. 100 held-out scenes,
# so that retrieval is measured over 200 queries.
SMOKE = PretrainConfig(
    clip=ClipConfig(),
    data=PairDataConfig(n_train_scenes=400, n_eval_scenes=100, scenes_per_shard=20, captions_per_scene=3),
    train=TrainConfig(epochs=8, batch_size=64, lr=1e-3, warmup_steps=30, threads=2),
    eval_every=0,
    experiment="pretrain-clip-smoke",
)


@pytest.mark.slow
@pytest.mark.timeout(1500)  # a few minutes alone on two cores; far longer when the cores are shared
def test_smoke_pretraining_learns_retrieval_and_is_cached(ray_local, ela_home):
    path = ensure_pretrained_clip(SMOKE, log=True)
    assert path == str(checkpoint_path(SMOKE))
    model, _, _, cfg = load_clip(path)
    assert cfg.name == "ela-tiny"
    import torch

    meta = torch.load(path, weights_only=True)["extra"]
    m = meta["metrics"]
    print({k: round(v, 3) if isinstance(v, float) else v for k, v in m.items()})
    assert m["n_candidates"] == 100
    # Three initializations of this config gave zero-shot crop -> category accuracy 0.11-0.14 over 58
    # prompts (6.5-7.9x chance, ~310 crops) and a mean rank of the true caption among the 100 scene
    # captions of 42-46 (chance 50.5; R@5 0.07-0.10, chance 0.05). Scene retrieval is only a little above
    # chance at this size (the 1,200 x 20 default reaches R@5 ~0.5); the category figure shows the learning.
    assert m["zero_shot_acc"] > 4 * m["zero_shot_chance"]
    assert (m["i2t_mean_rank"] + m["t2i_mean_rank"]) / 2 < 48.0
    # the MLflow run holds the loss curve, and it went down
    tracker = Tracker(SMOKE.experiment, run_id=meta["mlflow_run"])
    train_run = tracker.find_stage("train")
    assert train_run.info.status == "FINISHED"
    loss = [h.value for h in tracker.client.get_metric_history(train_run.info.run_id, "loss")]
    assert len(loss) == SMOKE.train.epochs and loss[-1] < loss[0] - 0.5
    # the pairs are cached by config, and a second call reuses the checkpoint
    images, meta_pairs = load_split(SMOKE.data, "eval")
    assert len(images) == len(meta_pairs) and sum(p["kind"] == "scene" for p in meta_pairs) == 100
    assert ensure_pretrained_clip(SMOKE) == path


def test_embedded_default_resolves_to_the_cached_checkpoint(ela_home):
    assert resolve_clip(ClipConfig(pretrained="my.pt")).pretrained == "my.pt"  # explicit choices stay
    default = PretrainConfig()
    path = checkpoint_path(default)
    assert path.parent == ela_home / "checkpoints" / "clip" and path.name.startswith("ela-tiny-")
    model, _, _ = create_clip(ClipConfig())
    save_checkpoint(model, ClipConfig(), path)  # as if `ela pretrain-clip` had run
    resolved = resolve_clip(ClipConfig(pretrained="ela-sim"))
    assert resolved.pretrained == str(path)
    create_clip(resolved)
    other = PretrainConfig(train=TrainConfig(epochs=1))
    assert checkpoint_path(other) != path  # keyed by the whole config
