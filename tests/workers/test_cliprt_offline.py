"""The CLIP-RT offline check: the majority-action baseline on constructed samples, and a checkpoint's
held-out top-1 outcomes step by step, agreeing with the learner's held-out accuracy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ela.models.clip.model import ClipConfig
from ela.models.cliprt.bc import BCConfig, BCModel, save_bc
from ela.models.cliprt.model import CLIPRT, CLIPRTConfig, save_cliprt
from ela.sim.cliprt.actions import Vocabulary
from ela.workers.cliprt.learner import CliprtLearner, LearnerConfig, step_correct
from ela.workers.cliprt.offline import heldout_correct
from ela.workers.cliprt.policy import Policy
from ela.workers.cliprt.samples import majority_actions, majority_correct

SIZE = 32


def _step(task: str, action_id: int, image: np.ndarray | None = None) -> dict:
    image = np.zeros((SIZE, SIZE, 3), np.uint8) if image is None else image
    return {"image": image, "instruction": f"do {task}", "supervision": "s", "action_id": action_id,
            "task": task}  # fmt: skip


def test_the_majority_action_is_each_tasks_most_frequent_training_action():
    train = [_step("pick_up", a) for a in (4, 4, 7, 4, 7)] + [_step("flip", a) for a in (9, 2, 2, 9)]
    assert majority_actions(train) == {"pick_up": 4, "flip": 2}  # flip: a tie goes to the smaller id
    held = [_step("pick_up", 4), _step("pick_up", 7), _step("flip", 2), _step("flip", 9), _step("push_to", 4)]
    hits = majority_correct(train, held)
    assert hits.tolist() == [1, 0, 1, 0, 0]  # push_to has no training steps: no majority, a miss
    assert hits.dtype == np.int64 and majority_correct(train, []).tolist() == []
    with pytest.raises(ValueError, match=r"samples\[0\]: no 'task' key"):
        majority_actions([{"action_id": 1}])


def _frames(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (SIZE, SIZE, 3), dtype=np.uint8) for _ in range(n)]


def test_a_checkpoints_heldout_outcomes_match_the_learners_accuracy(tmp_path):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    vocab = Vocabulary.default()
    model = CLIPRT(ClipConfig(image_size=SIZE))
    path = save_cliprt(model, tmp_path / "cliprt.pt", vocab.records())
    held = [
        _step("pick_up", int(a), image) for a, image in zip([0, 1, 2, 3, 4, 5], _frames(6, 1), strict=True)
    ]
    policy = Policy(model, vocab)  # the closed-loop policy's choice, step by step
    chosen = []
    for s in held:
        policy.reset(s["instruction"])
        chosen.append(policy.act(s["image"]))
    # a random model picks one action everywhere: make that action right on two steps
    held[1]["action_id"] = held[4]["action_id"] = chosen[1]
    hits = heldout_correct(str(path), "cliprt", held)
    assert hits == [int(c == s["action_id"]) for c, s in zip(chosen, held, strict=True)] and sum(hits) >= 2
    assert step_correct(model, held, vocab.texts, vocab.ids, batch_size=4).tolist() == hits  # batches agree
    learner = CliprtLearner(model, LearnerConfig(eval_batch_size=4))
    result = learner.evaluate(held, vocab.texts, vocab.ids)
    assert result["heldout_accuracy"] == pytest.approx(sum(hits) / 6) and result["heldout_steps"] == 6


def test_a_bc_checkpoint_is_scored_by_its_heads_choice(tmp_path):
    torch.manual_seed(0)
    vocab = Vocabulary.default()
    bc = BCModel(BCConfig(encoder=CLIPRTConfig(clip=ClipConfig(image_size=SIZE))), vocab.records())
    path = save_bc(bc, tmp_path / "bc.pt")
    held = [_step("flip", 0, image) for image in _frames(3, 2)]
    with torch.no_grad():
        rows = [int(bc.logits(s["image"][None], [s["instruction"]])[0].argmax()) for s in held]
    held[0]["action_id"] = bc.ids[rows[0]]
    assert heldout_correct(str(path), "bc", held) == [
        int(bc.ids[r] == s["action_id"]) for r, s in zip(rows, held, strict=True)
    ]
    with pytest.raises(ValueError, match="kind 'random'"):
        heldout_correct(str(path), "random", held)
