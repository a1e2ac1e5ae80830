"""The CLIP-RT learner: the plain loop learns a colour-coded task, and the Ray Train run (1 and 2
workers, gloo on the CPU) reports per epoch, keeps replicas identical, survives a NaN loss, and
starts from an earlier CLIP-RT checkpoint when told to."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ela.models.clip.model import ClipConfig, save_checkpoint
from ela.models.cliprt.model import CLIPRT, CLIPRTConfig, load_cliprt, read_cliprt, save_cliprt, state_hash
from ela.sim.cliprt.actions import Vocabulary
from ela.workers.cliprt.learner import (
    CliprtLearner,
    LearnerConfig,
    NonFiniteLoss,
    build_model,
    train_cliprt,
)
from ela.workers.cliprt.samples import ImageLoader, as_samples, check_samples, majority_correct, split_heldout

TEXTS = ["move arm left", "move arm right", "move arm up", "move arm down"]
DELTAS = [(0, 0.05, 0), (0, -0.05, 0), (0, 0, 0.05), (0, 0, -0.05)]  # m
VOCAB = Vocabulary.from_records(
    [
        {"id": i, "text": t, "delta": [*d, 0, 0, 0, None]}
        for i, (t, d) in enumerate(zip(TEXTS, DELTAS, strict=True))
    ]
)
PARAPHRASES = ["shift the arm to the left", "go right", "raise the arm", "lower the arm"]
COLOURS = np.array([[220, 30, 30], [30, 200, 30], [30, 30, 220], [220, 220, 30]])
SIZE = 32  # image side, pixels: small keeps each step cheap on a loaded 2-core machine


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """One torch thread: two cores are shared with other test runs, and spinning threads thrash."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def colour_task(n: int, seed: int) -> list[dict]:
    """Steps whose image colour says which of the 4 actions is right; supervision text varies."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        a = int(rng.integers(len(TEXTS)))
        image = np.clip(COLOURS[a] + rng.normal(0, 20, (SIZE, SIZE, 3)), 0, 255).astype(np.uint8)
        text = TEXTS[a] if rng.random() < 0.7 else PARAPHRASES[a]
        out.append(
            {
                "image": image,
                "instruction": "push the block",
                "supervision": text,
                "action_id": a,
                "episode": i // 8,
                "task": "push",
            }
        )
    return out


def tiny_cfg(**kw) -> CLIPRTConfig:
    return CLIPRTConfig(clip=ClipConfig(image_size=SIZE), **kw)


def test_plain_learner_lowers_loss_and_beats_chance():
    torch.manual_seed(0)
    model = CLIPRT(tiny_cfg())
    learner = CliprtLearner(model, LearnerConfig(lr=1e-3, batch_size=16))
    train, held = colour_task(160, 0), colour_task(40, 1)
    first = learner.fit_epoch(train, 0)
    second = learner.fit_epoch(train, 1)
    assert second["loss"] < first["loss"]
    assert second["steps"] == 20
    assert learner.evaluate(held, TEXTS, [0, 1, 2, 3])["heldout_accuracy"] > 0.5  # chance is 0.25


def test_schedule_warms_up_then_follows_a_cosine_to_its_final_share():
    model = CLIPRT(tiny_cfg())
    cfg = LearnerConfig(epochs=2, batch_size=16, lr=1e-3, warmup_steps=4, final_lr_ratio=0.1)
    learner = CliprtLearner(model, cfg)
    learner.fit_epoch(colour_task(160, 0), 0)
    assert learner.total_steps == 20  # 2 epochs of 10 full batches
    factors = [learner.lr_factor(step) for step in range(20)]
    assert factors[:4] == [0.25, 0.5, 0.75, 1.0]  # linear warmup
    assert factors[4] == 1.0 and factors[-1] == pytest.approx(0.1)  # the cosine from the peak to 10%
    assert all(a >= b for a, b in zip(factors[3:-1], factors[4:], strict=True))  # never rises after warmup
    assert learner.lr_at(19) == pytest.approx(1e-4)
    constant = CliprtLearner(model, LearnerConfig(epochs=2, batch_size=16, schedule="constant"))
    constant.total_steps = 20
    assert [constant.lr_factor(s) for s in (0, 10, 19)] == [1.0, 1.0, 1.0]
    with pytest.raises(ValueError, match=r"LearnerConfig.schedule='linear': expected one of"):
        CliprtLearner(model, LearnerConfig(schedule="linear"))


def test_logit_scale_and_bias_move_at_their_own_rate():
    """At the weights' 1e-4 the sigmoid's scale and bias barely move; at logit_lr they can."""
    data = colour_task(96, 0)
    moved = {}
    for logit_lr in (0.0, 1e-2):
        torch.manual_seed(0)
        model = CLIPRT(tiny_cfg())
        learner = CliprtLearner(
            model, LearnerConfig(batch_size=16, lr=1e-4, logit_lr=logit_lr, schedule="constant")
        )
        before = (model.logit_scale.item(), model.logit_bias.item())
        learner.fit_epoch(data, 0)  # 6 steps
        groups = {round(g["lr"], 8) for g in learner.optimizer.param_groups}
        assert groups == ({1e-4} if logit_lr == 0 else {1e-4, 1e-2})
        moved[logit_lr] = abs(model.logit_bias.item() - before[1])
    assert moved[0.0] < 1e-3 < 0.03 < moved[1e-2]  # Adam moves a parameter by about its lr per step


def test_nan_loss_raises_before_the_step_and_leaves_weights():
    torch.manual_seed(0)
    model = CLIPRT(tiny_cfg())
    learner = CliprtLearner(model, LearnerConfig(lr=1e30, batch_size=16, max_grad_norm=0))
    data = colour_task(64, 0)
    with pytest.raises(NonFiniteLoss, match="epoch 0"):
        learner.fit_epoch(data, 0)
    assert learner.step >= 1
    before = state_hash(model)
    with pytest.raises(NonFiniteLoss):
        learner.fit_epoch(data, 1)
    assert state_hash(model) == before  # no optimizer step on a NaN loss


def test_batches_split_each_global_batch_between_replicas():
    cfg = LearnerConfig(batch_size=8)
    model = CLIPRT(tiny_cfg())
    a, b = CliprtLearner(model, cfg, rank=0, world=2), CliprtLearner(model, cfg, rank=1, world=2)
    for x, y in zip(a.batches(37, 3), b.batches(37, 3), strict=True):
        assert len(x) == len(y) == 4 and not set(x) & set(y)
    assert len(a.batches(37, 3)) == 4  # full global batches only
    with pytest.raises(ValueError, match="multiple of num_workers=3"):
        CliprtLearner(model, cfg, world=3)


def test_samples_from_npz_shards_and_heldout_by_episode(tmp_path: Path):
    images = np.random.default_rng(0).integers(0, 256, (5, 8, 8, 3), dtype=np.uint8)
    np.savez(tmp_path / "shard-00000.npz", images=images)
    load = ImageLoader()
    np.testing.assert_array_equal(load(f"{tmp_path}/shard-00000.npz#3"), images[3])
    with pytest.raises(FileNotFoundError, match="shard-00009.npz"):
        load(f"{tmp_path}/shard-00009.npz#0")
    with pytest.raises(ValueError, match="FILE.npz#ROW"):
        load("no-row.npz")
    with pytest.raises(ValueError, match=r"samples\[0\]: missing keys \['action_id'\]"):
        check_samples([{"image": images[0], "instruction": "x", "supervision": "y"}], "samples")
    data = colour_task(80, 0)
    train, held = split_heldout(data, 0.2, seed=0)
    assert len(held) == 16 and {s["episode"] for s in held}.isdisjoint({s["episode"] for s in train})


def test_one_worker_learns_in_a_task_then_a_nan_resume_keeps_the_last_good(ray_local, ela_home, tmp_path):
    data, held = colour_task(160, 0), colour_task(40, 1)
    cfg = LearnerConfig(epochs=2, lr=1e-3, batch_size=16, storage_path=str(tmp_path / "ray"), name="one")
    out = tmp_path / "final" / "cliprt.pt"
    result = train_cliprt(data, VOCAB, tiny_cfg(), cfg, heldout=held, out_path=out)
    assert result.stopped == ""
    assert [h["epoch"] for h in result.history] == [1, 2]
    assert result.history[1]["loss"] < result.history[0]["loss"]
    assert result.metrics["heldout_accuracy"] > 0.5 and result.metrics["heldout_steps"] == 40  # chance 0.25
    majority = float(majority_correct(data, held).mean())  # the offline check's baseline, every epoch
    assert [h["heldout_majority"] for h in result.history] == [majority, majority] and 0 < majority < 0.5
    assert result.checkpoint == str(out) and out.is_file()
    assert state_hash(load_cliprt(out)) == result.rank_hashes[0]
    assert read_cliprt(out).vocabulary == VOCAB.records()  # the policy's actions travel with it
    assert not [p.name for p in out.parent.iterdir() if ".tmp" in p.name]  # copied atomically
    # one worker trains in a plain Ray task: its checkpoints are folders of the run, the latest two kept
    folders = sorted(p.name for p in Path(result.run_dir).iterdir())
    assert folders == ["checkpoint_000000", "checkpoint_000001"]

    # The finished run started again (its driver killed before it took the result): the same end.
    again = train_cliprt(data, VOCAB, tiny_cfg(), cfg, heldout=held, out_path=tmp_path / "again.pt")
    assert again.history == result.history and again.metrics == result.metrics
    assert again.rank_hashes == result.rank_hashes and again.stopped == ""

    # The same run (same name) resumes from epoch 2 at an absurd learning rate: NaN within steps.
    bad = LearnerConfig(**{**cfg.__dict__, "epochs": 4, "lr": 1e30, "max_grad_norm": 0.0})
    kept_path = tmp_path / "kept.pt"
    stopped = train_cliprt(data, VOCAB, tiny_cfg(), bad, heldout=held, out_path=kept_path)
    assert "non-finite loss at epoch 2" in stopped.stopped
    assert stopped.metrics["epoch"] == 2 and len(stopped.history) == 2  # nothing after the last good epoch
    kept = load_cliprt(kept_path)
    assert state_hash(kept) == result.rank_hashes[0] == stopped.rank_hashes[0]
    assert all(torch.isfinite(v).all() for v in kept.state_dict().values())


def test_a_ray_dataset_of_samples_becomes_sample_dicts(ray_local, tmp_path: Path):
    import ray.data

    images = np.random.default_rng(0).integers(0, 256, (3, 8, 8, 3), dtype=np.uint8)
    np.savez(tmp_path / "shard-00000.npz", images=images)
    rows = [
        {
            "image": f"{tmp_path}/shard-00000.npz#{i}",
            "instruction": "x",
            "supervision": "go left",
            "action_id": i,
        }
        for i in range(3)
    ]
    samples = check_samples(as_samples(ray.data.from_items(rows)), "samples")
    assert sorted(int(s["action_id"]) for s in samples) == [0, 1, 2]
    load = ImageLoader()
    for s in samples:
        np.testing.assert_array_equal(load(s["image"]), images[int(s["action_id"])])


def test_bad_backbone_fails_before_training(tmp_path: Path):
    data = colour_task(16, 0)
    cfg = LearnerConfig(batch_size=8, storage_path=str(tmp_path))
    with pytest.raises(ValueError, match="not an open_clip architecture"):
        train_cliprt(data, VOCAB, CLIPRTConfig(clip=ClipConfig(name="ViT-Q-99")), cfg)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        train_cliprt(data, VOCAB, CLIPRTConfig(clip=ClipConfig(pretrained=str(tmp_path / "missing.pt"))), cfg)
    other = tmp_path / "other.pt"
    from ela.models.clip.model import create_clip

    save_checkpoint(create_clip(ClipConfig(image_size=64))[0], ClipConfig(image_size=64), other)
    with pytest.raises(ValueError, match="other.pt"):
        train_cliprt(data, VOCAB, CLIPRTConfig(clip=ClipConfig(image_size=SIZE, pretrained=str(other))), cfg)


def test_samples_of_another_vocabulary_fail_before_training(tmp_path: Path):
    three = Vocabulary.from_records(VOCAB.records()[:3], source="three.yaml")
    cfg = LearnerConfig(batch_size=8, storage_path=str(tmp_path))
    with pytest.raises(ValueError, match=r"action ids \[3\] are not in the action vocabulary three.yaml"):
        train_cliprt(colour_task(16, 0), three, tiny_cfg(), cfg)


def pretrained_checkpoint(path: Path, cfg: CLIPRTConfig | None = None) -> Path:
    """A CLIP-RT checkpoint unlike a fresh model: another init seed, logit scale 23 and bias -3.5."""
    torch.manual_seed(7)
    model = CLIPRT(cfg or tiny_cfg())
    with torch.no_grad():
        model.clip.logit_scale.fill_(np.log(23.0))
        model.logit_bias_param.fill_(-3.5)
    return save_cliprt(model, path, VOCAB.records(), meta={"epoch": 3})


def test_init_checkpoint_starts_from_its_weights_logit_scale_and_bias(tmp_path):
    path = pretrained_checkpoint(tmp_path / "pretrain.pt")
    saved = torch.load(path, weights_only=True)["weights"]
    torch.manual_seed(0)  # as the Ray Train worker seeds before building the model
    fresh = CLIPRT(tiny_cfg())
    assert fresh.logit_scale.item() == pytest.approx(10.0) and fresh.logit_bias.item() == -10.0

    torch.manual_seed(0)
    model = build_model(tiny_cfg(), LearnerConfig(init_checkpoint=str(path)))  # before step 0
    state = model.state_dict()
    assert set(state) == set(saved) and all(torch.equal(state[k], saved[k]) for k in saved)
    assert model.logit_scale.item() == pytest.approx(23.0) and model.logit_bias.item() == -3.5
    assert not torch.equal(fresh.state_dict()["clip.text_projection"], saved["clip.text_projection"])


@pytest.mark.slow  # the one test that pays Ray Train's start-up (DDP over two workers)
def test_ray_train_two_workers_start_from_an_init_checkpoint_end_identical(ray_local, ela_home, tmp_path):
    """Both replicas load the checkpoint (scale 23, bias -3.5, not a fresh model's 10 / -10), train on
    their halves of each global batch, and end with the same weights."""
    path = pretrained_checkpoint(tmp_path / "pretrain.pt")
    cfg = LearnerConfig(epochs=1, lr=1e-3, logit_lr=0.0, batch_size=16, num_workers=2, name="two",
                        storage_path=str(tmp_path / "ray"), init_checkpoint=str(path))  # fmt: skip
    result = train_cliprt(colour_task(64, 0), VOCAB, tiny_cfg(), cfg, heldout=colour_task(8, 1))
    assert len(result.rank_hashes) == 2 and result.rank_hashes[0] == result.rank_hashes[1]
    assert state_hash(load_cliprt(result.checkpoint)) == result.rank_hashes[0]
    assert result.metrics["heldout_steps"] == 8  # both replicas' shares counted
    assert result.history[0]["steps"] == 4  # 64 samples / global batch 16
    # 4 AdamW steps of 1e-3 (logit_lr=0: the weights' rate) move the log-scale and the bias by 0.004
    assert result.history[0]["logit_scale"] == pytest.approx(23.0, rel=0.01)
    assert result.history[0]["logit_bias"] == pytest.approx(-3.5, abs=0.01)
    assert torch.load(result.checkpoint, weights_only=True)["extra"]["learner"]["init_checkpoint"] == str(
        path
    )


def test_a_bad_init_checkpoint_fails_before_training(tmp_path: Path):
    from ela.models.clip.model import create_clip

    def start(path: Path) -> None:
        cfg = LearnerConfig(batch_size=8, storage_path=str(tmp_path), init_checkpoint=str(path))
        train_cliprt(colour_task(16, 0), VOCAB, tiny_cfg(), cfg)

    with pytest.raises(FileNotFoundError, match=r"LearnerConfig.init_checkpoint=.*missing.pt"):
        start(tmp_path / "missing.pt")
    wide = pretrained_checkpoint(tmp_path / "wide.pt", CLIPRTConfig(clip=ClipConfig(image_size=64)))
    with pytest.raises(ValueError, match=r"init_checkpoint=.*wide.pt.*vision_cfg.image_size=64 \(file\)"):
        start(wide)
    opaque = pretrained_checkpoint(tmp_path / "opaque.pt", tiny_cfg(action_text="opaque"))
    with pytest.raises(ValueError, match=r"init_checkpoint=.*opaque.pt.*action_text='opaque'"):
        start(opaque)
    backbone = save_checkpoint(create_clip(ClipConfig(image_size=SIZE))[0], ClipConfig(image_size=SIZE),
                               tmp_path / "clip.pt")  # fmt: skip
    with pytest.raises(ValueError, match=r"init_checkpoint=.*clip.pt.*holds a 'clip' model"):
        start(backbone)
