"""CLIP-RT's contrastive imitation loss (eq. 5.4) against a double loop, its gradients, the prompt."""

from __future__ import annotations

import math

import pytest
import torch

from ela.models.cliprt.loss import CLIPRT_PROMPT, cil_labels, contrastive_imitation_loss, format_prompt


def _double_loop(context, action, action_ids, scale, bias=0.0) -> float:
    """Eq. 5.4 written out term by term in Python floats."""
    m = context.shape[0]
    total = 0.0
    for i in range(m):
        c = context[i] / context[i].norm()
        for j in range(m):
            z = action[j] / action[j].norm()
            p = 1.0 / (1.0 + math.exp(-(scale * float(c @ z) + bias)))
            y = 1.0 if i == j or int(action_ids[i]) == int(action_ids[j]) else 0.0
            total += y * math.log(p) + (1.0 - y) * math.log(1.0 - p)
    return -total / m**2


def test_labels_include_shared_actions():
    labels = cil_labels(torch.tensor([3, 1, 3, 7]))
    expected = torch.tensor([[1, 0, 1, 0], [0, 1, 0, 0], [1, 0, 1, 0], [0, 0, 0, 1]], dtype=torch.float32)
    torch.testing.assert_close(labels, expected)


@pytest.mark.parametrize("scale,bias", [(1.0, None), (10.0, -10.0), (4.5, 0.3)])
def test_loss_matches_the_double_loop(scale, bias):
    gen = torch.Generator().manual_seed(0)
    context = torch.randn(9, 16, generator=gen, dtype=torch.float64) * 3.0
    action = torch.randn(9, 16, generator=gen, dtype=torch.float64)
    action_ids = torch.tensor([0, 1, 2, 1, 0, 5, 6, 1, 8])  # shared actions: {0, 4}, {1, 3, 7}
    got = contrastive_imitation_loss(context, action, action_ids, scale, bias)
    assert got.ndim == 0
    assert float(got) == pytest.approx(
        _double_loop(context, action, action_ids, scale, bias or 0.0), rel=1e-12
    )


def test_shared_action_positives_change_the_loss():
    gen = torch.Generator().manual_seed(1)
    context, action = torch.randn(6, 8, generator=gen), torch.randn(6, 8, generator=gen)
    distinct = contrastive_imitation_loss(context, action, torch.arange(6), 5.0)
    shared = contrastive_imitation_loss(context, action, torch.tensor([0, 0, 1, 2, 3, 4]), 5.0)
    assert float(distinct) == pytest.approx(_double_loop(context, action, torch.arange(6), 5.0), rel=1e-5)
    assert float(shared) == pytest.approx(
        _double_loop(context, action, torch.tensor([0, 0, 1, 2, 3, 4]), 5.0), rel=1e-5
    )
    assert float(shared) != pytest.approx(float(distinct))


def test_scale_of_one_is_eq_5_4_as_printed_and_inputs_are_normalized():
    action = torch.eye(3)
    loss = contrastive_imitation_loss(7.0 * torch.eye(3), action, torch.arange(3), 1.0)
    # cosines: 1 on the diagonal, 0 off it
    expected = -(3 * math.log(1 / (1 + math.exp(-1))) + 6 * math.log(0.5)) / 9
    assert float(loss) == pytest.approx(expected, rel=1e-6)


def test_gradients_flow_to_embeddings_scale_and_bias():
    gen = torch.Generator().manual_seed(2)
    context = torch.randn(5, 4, generator=gen, requires_grad=True)
    action = torch.randn(5, 4, generator=gen, requires_grad=True)
    log_scale = torch.tensor(math.log(10.0), requires_grad=True)
    bias = torch.tensor(-10.0, requires_grad=True)
    loss = contrastive_imitation_loss(context, action, torch.tensor([0, 1, 0, 2, 3]), log_scale.exp(), bias)
    loss.backward()
    for tensor in (context, action, log_scale, bias):
        assert tensor.grad is not None and torch.isfinite(tensor.grad).all() and tensor.grad.abs().sum() > 0


def test_a_few_steps_of_descent_separate_positives_from_negatives():
    gen = torch.Generator().manual_seed(3)
    context = torch.randn(6, 8, generator=gen, requires_grad=True)
    action = torch.randn(6, 8, generator=gen, requires_grad=True)
    ids = torch.tensor([0, 1, 2, 0, 1, 2])
    opt = torch.optim.SGD([context, action], lr=0.5)
    first = None
    for _ in range(200):
        opt.zero_grad()
        loss = contrastive_imitation_loss(context, action, ids, 10.0, -5.0)
        first = loss.item() if first is None else first
        loss.backward()
        opt.step()
    assert loss.item() < 0.5 * first
    with torch.no_grad():
        sims = (
            torch.nn.functional.normalize(context, dim=-1) @ torch.nn.functional.normalize(action, dim=-1).T
        )
    positive = cil_labels(ids).bool()
    assert sims[positive].min() > sims[~positive].max()


def test_errors():
    with pytest.raises(ValueError, match="context/action: expected the same shape"):
        contrastive_imitation_loss(torch.zeros(3, 4), torch.zeros(3, 5), torch.arange(3), 1.0)
    with pytest.raises(ValueError, match=r"action_ids: expected \[3\] integer ids"):
        contrastive_imitation_loss(torch.ones(3, 4), torch.ones(3, 4), torch.zeros(3), 1.0)


def test_prompt_text():
    assert (
        CLIPRT_PROMPT == "What motion should the robot arm perform to complete the instruction {instruction}?"
    )
    assert format_prompt("  pick up the red cup ") == (
        "What motion should the robot arm perform to complete the instruction pick up the red cup?"
    )
    assert format_prompt("open {the} drawer").endswith("instruction open {the} drawer?")
    with pytest.raises(ValueError, match="instruction: expected a non-empty string"):
        format_prompt("   ")
