"""Closed-loop CLIP-RT control: the cached policy chooses what the naive one chooses, encodes the
text tower once per model and per episode, and `ela bench policy` reports both rates."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import torch

from ela.models.clip.model import ClipConfig
from ela.models.cliprt.model import CLIPRT, CLIPRTConfig, save_cliprt
from ela.sim.cliprt.actions import Vocabulary
from ela.workers.cliprt.learner import CliprtLearner, LearnerConfig
from ela.workers.cliprt.policy import NaivePolicy, Policy

SIZE = 32


COLOURS = np.array([[220, 30, 30], [30, 200, 30], [30, 30, 220], [220, 220, 30]])  # frame colour -> action


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """One torch thread: two cores are shared with other test runs, and spinning threads thrash."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def vocabulary() -> Vocabulary:
    return Vocabulary.default()


def _frames(n: int, seed: int = 0) -> list[np.ndarray]:
    """Frames of the four colours (in a seeded order) with noise."""
    rng = np.random.default_rng(seed)
    colours = COLOURS[rng.integers(0, len(COLOURS), n)]
    return [np.clip(c + rng.normal(0, 20, (48, 48, 3)), 0, 255).astype(np.uint8) for c in colours]


@pytest.fixture(scope="module")
def model(_one_thread, vocabulary) -> CLIPRT:
    """A tiny CLIP-RT taught for a few steps that frame colour k means vocabulary action k, so that
    its choices vary from frame to frame (a random one picks the same action everywhere)."""
    torch.manual_seed(0)
    model = CLIPRT(ClipConfig(image_size=SIZE))
    samples = []
    for image in _frames(96, seed=5):
        k = int(np.argmin(np.abs(COLOURS - image.reshape(-1, 3).mean(0)).sum(1)))
        samples.append(
            {
                "image": image,
                "instruction": "push the block",
                "supervision": vocabulary.texts[k],
                "action_id": k,
            }
        )
    learner = CliprtLearner(model, LearnerConfig(lr=1e-3, batch_size=16, seed=0))
    for epoch in range(2):
        learner.fit_epoch(samples, epoch)
    return model.eval()


class _TextCalls:
    """Counts forward passes of the text tower (the part caching should save)."""

    def __init__(self, model: CLIPRT):
        self.rows = 0
        self.handle = model.clip.transformer.register_forward_pre_hook(self._count)

    def _count(self, module, inputs) -> None:
        self.rows += inputs[0].shape[0]


def test_cached_policy_chooses_what_the_naive_policy_chooses(model, vocabulary):
    ids = vocabulary.ids
    cached, naive = Policy(model, vocabulary), NaivePolicy(model, vocabulary)
    choices = []
    for episode, instruction in enumerate(["push the block", "push the ball to the left"]):
        cached.reset(instruction)
        naive.reset(instruction)
        for frame in _frames(6, seed=episode):
            a, b = cached.act(frame), naive.act(frame)
            np.testing.assert_allclose(cached.last_scores, naive.last_scores, rtol=1e-5, atol=1e-5)
            assert a == b and a == ids[int(np.argmax(cached.last_scores))]
            choices.append(a)
    assert len(set(choices)) > 1  # the frames really change the choice; not one constant answer


def test_cache_encodes_actions_once_and_instruction_once_per_episode(model, vocabulary):
    counter = _TextCalls(model)
    try:
        policy = Policy(model, vocabulary)
        assert counter.rows == 50
        policy.reset("pick up the red mug")
        for frame in _frames(4):
            policy.act(frame)
        assert counter.rows == 51  # 50 actions + 1 instruction, whatever the number of steps
        naive = NaivePolicy(model, vocabulary)
        start = counter.rows
        naive.reset("pick up the red mug")
        for frame in _frames(4):
            naive.act(frame)
        assert counter.rows - start == 4 * 51
    finally:
        counter.handle.remove()


def test_instruction_matters_and_act_needs_reset(model, vocabulary):
    policy = Policy(model, vocabulary)
    with pytest.raises(RuntimeError, match="reset"):
        policy.act(_frames(1)[0])
    frame = _frames(1)[0]
    policy.reset("pick up the red mug")
    first = policy.scores(frame)
    policy.reset("open the drawer")
    assert not np.allclose(first, policy.scores(frame))
    with pytest.raises(ValueError, match="expected a Vocabulary"):
        Policy(model, vocabulary.texts)


def test_policy_from_checkpoint_uses_the_vocabulary_stored_in_it(model, tmp_path):
    """A checkpoint trained on another vocabulary (three actions, ids that are not positions): the
    policy picks from that one, by the same scores as a policy handed it directly."""
    mine = Vocabulary.from_records(
        [
            {"id": 10, "text": "move arm left", "delta": [0, 0.05, 0, 0, 0, 0, None]},
            {"id": 30, "text": "move arm right", "delta": [0, -0.05, 0, 0, 0, 0, None]},
            {"id": 20, "text": "open gripper", "delta": [0, 0, 0, 0, 0, 0, 1]},
        ]
    )
    path = save_cliprt(model, tmp_path / "cliprt.pt", mine.records())
    policy = Policy.from_checkpoint(str(path))
    assert policy.ids == [10, 30, 20] and policy.texts == mine.texts
    assert policy.vocabulary.records() == mine.records() and str(path) in policy.vocabulary.source
    direct = Policy(model, mine)
    for frame in _frames(4, seed=2):
        policy.reset("push the block")
        direct.reset("push the block")
        assert policy.act(frame) == direct.act(frame) in (10, 20, 30)
        np.testing.assert_allclose(policy.last_scores, direct.last_scores, rtol=1e-5, atol=1e-5)
    torch.manual_seed(1)
    opaque = CLIPRT(CLIPRTConfig(clip=ClipConfig(image_size=SIZE), action_text="opaque"))
    policy = Policy.from_checkpoint(str(save_cliprt(opaque, tmp_path / "opaque.pt", mine.records())))
    assert policy.model.cfg.action_text == "opaque"  # encodes "action 10", "action 30", "action 20"
    policy.reset("pick up the red mug")
    assert policy.act(_frames(1)[0]) in (10, 20, 30)


def test_bench_policy_prints_both_rates_and_same_choices(capsys):
    from ela.orchestration.bench import policy as bench_policy

    parser = argparse.ArgumentParser()
    bench_policy.configure(parser)
    args = parser.parse_args(["--steps", "3", "--models", "ela-tiny", "--threads", "1", "--size", "64"])
    assert bench_policy.run(args) == 0
    out = capsys.readouterr().out
    assert "ela-tiny" in out and "yes (3/3)" in out
    assert "policy step only" in out and "rendered beforehand" in out
