"""Pragmatic inference (Algorithm 1, line 7) on hand-computed cases and the dialog loop, line by line."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ela.models.prograsp.pragmatic import (
    GroundingFns,
    PragmaticConfig,
    pragmatic_dialog,
    pragmatic_inference,
    pragmatic_scores,
    silent_grasp,
)

LOG_A = [math.log(0.1), math.log(0.7), math.log(0.2)]  # A-int prefers candidate 1
LOG_V = [math.log(0.6), math.log(0.1), math.log(0.3)]  # VG prefers candidate 0


def test_hand_computed_scores_and_choices():
    scores = pragmatic_scores(LOG_A, LOG_V, lam=0.9)
    expected = [0.9 * a + 0.1 * v for a, v in zip(LOG_A, LOG_V, strict=True)]
    np.testing.assert_allclose(scores, expected, rtol=1e-15)
    np.testing.assert_allclose(scores, [-2.1234090, -0.5512660, -1.5688914], atol=1e-6)
    assert pragmatic_inference(LOG_A, LOG_V) == 1  # λ = 0.9 default
    assert pragmatic_inference(LOG_A, LOG_V, lam=0.3) == 0  # -1.0484 vs -1.7188 vs -1.3256


def test_lambda_zero_is_literal_grasp_and_one_is_aint_only():
    np.testing.assert_array_equal(pragmatic_scores(LOG_A, LOG_V, lam=0.0), LOG_V)
    np.testing.assert_array_equal(pragmatic_scores(LOG_A, LOG_V, lam=1.0), LOG_A)
    assert pragmatic_inference(LOG_A, LOG_V, lam=0.0) == int(np.argmax(LOG_V)) == 0
    assert pragmatic_inference(LOG_A, LOG_V, lam=1.0) == int(np.argmax(LOG_A)) == 1


def test_zero_probability_candidates_do_not_make_nan():
    log_a = [-math.inf, -1.0, -2.0]
    log_v = [0.0, -5.0, -math.inf]
    for lam, chosen in [(0.0, 0), (1.0, 1), (0.9, 1), (0.5, 1)]:
        scores = pragmatic_scores(log_a, log_v, lam)
        assert not np.any(np.isnan(scores)), (lam, scores)
        assert pragmatic_inference(log_a, log_v, lam) == chosen
    assert pragmatic_scores(log_a, log_v, 0.0).tolist() == [0.0, -5.0, -math.inf]
    assert pragmatic_inference([-math.inf] * 3, [-math.inf] * 3) == 0  # all impossible: lowest index


def test_tensor_inputs_and_errors():
    assert pragmatic_inference(torch.tensor(LOG_A), torch.tensor(LOG_V)) == 1
    with pytest.raises(ValueError, match="lam: expected the rationality parameter"):
        pragmatic_inference(LOG_A, LOG_V, lam=1.1)
    with pytest.raises(ValueError, match="the same"):
        pragmatic_inference(LOG_A, LOG_V[:2])
    with pytest.raises(ValueError, match="log_p_answer"):
        pragmatic_inference([math.nan, 0.0, 0.0], LOG_V)
    with pytest.raises(ValueError, match="log_p_region"):
        pragmatic_inference(LOG_A, [math.inf, 0.0, 0.0])
    with pytest.raises(ValueError, match="R >= 1"):
        pragmatic_inference([], [])


A, B, C = (0.0, 0.0, 10.0, 10.0), (20.0, 0.0, 30.0, 10.0), (40.0, 0.0, 50.0, 10.0)
NAMES = {A: "apple", B: "banana", C: "cup"}


def vg_scores(dialog, regions):
    return [math.log(0.5) if r == A else math.log(0.25) for r in regions]  # VG always leans to A


def aint_scores(question, answer, regions):
    about = [r for r in regions if NAMES[r] in question][0]
    p_yes = [0.9 if r == about else 0.1 for r in regions]
    return [math.log(p if answer == "yes" else 1 - p) for p in p_yes]


class Recorder:
    """Scripted modules over three boxes; the user means B. Records every call it gets."""

    def __init__(self, proposals_by_round):
        self.proposals_by_round = proposals_by_round
        self.calls: list[tuple] = []

    def propose(self, dialog):
        self.calls.append(("propose", list(dialog)))
        return self.proposals_by_round[(len(dialog) - 1) // 2]

    def vg_log_prob(self, dialog, regions):
        self.calls.append(("vg_log_prob", list(dialog), list(regions)))
        return vg_scores(dialog, regions)

    def qgen(self, dialog, region):
        self.calls.append(("qgen", list(dialog), region))
        return f"Should I get the {NAMES[region]}?"

    def user(self, question):
        self.calls.append(("user", question))
        return "yes" if "banana" in question else "no"

    def aint(self, question, answer, regions):
        self.calls.append(("aint", question, answer, list(regions)))
        return aint_scores(question, answer, regions)


def _run(rec: Recorder, T: int, lam: float, seed: int):
    vg = GroundingFns(rec.propose, rec.vg_log_prob)
    return pragmatic_dialog(vg, rec.qgen, rec.user, rec.aint, "I am hungry", T=T, lam=lam, rng=seed)


def test_dialog_follows_algorithm_1_line_by_line():
    rec = Recorder([[A, C], [B, A], [C]])
    result = _run(rec, T=3, lam=0.9, seed=4)
    assert result.candidates == [A, C, B]  # line 3: accumulated, a repeated proposal not added twice
    sampler = np.random.default_rng(4)  # line 4: r_t^q ~ R, uniform, seeded
    pools = [[A, C], [A, C, B], [A, C, B]]
    assert [r.asked for r in result.rounds] == [pool[sampler.integers(len(pool))] for pool in pools]
    assert len(rec.calls) == 5 * 3
    dialog = ["I am hungry"]
    for t, rnd in enumerate(result.rounds):
        calls = rec.calls[5 * t : 5 * t + 5]
        assert calls[0] == ("propose", dialog)  # line 2 sees D<=t-1
        assert calls[1] == ("qgen", dialog, rnd.asked)  # line 4 sees D<=t-1 and r_t^q
        assert calls[2] == ("user", rnd.question)  # line 5
        dialog = dialog + [rnd.question, rnd.answer]  # line 6
        assert calls[3] == ("aint", rnd.question, rnd.answer, pools[t])  # line 7, A-int over R
        assert calls[4] == ("vg_log_prob", dialog, pools[t])  # line 7, VG over R given D<=t
        expected = pragmatic_scores(
            aint_scores(rnd.question, rnd.answer, pools[t]), vg_scores(dialog, pools[t])
        )
        assert rnd.scores == expected.tolist() and rnd.chosen == int(np.argmax(expected))
    assert result.dialog == dialog and len(dialog) == 7
    assert result.region == result.candidates[result.index] == result.candidates[result.rounds[-1].chosen]


def test_one_round_choices_for_lambda():
    # T = 1, R = [A, B]. Asked B -> "yes"; asked A -> "no": either way A-int favours B, VG favours A.
    for seed in range(6):
        assert _run(Recorder([[A, B]]), T=1, lam=0.9, seed=seed).region == B  # PROGrasp
        assert _run(Recorder([[A, B]]), T=1, lam=1.0, seed=seed).region == B  # A-int-only
        assert _run(Recorder([[A, B]]), T=1, lam=0.0, seed=seed).region == A  # LiteralGrasp


def test_lambda_zero_and_one_reduce_to_the_single_module_argmax():
    for lam in (0.0, 1.0):
        rec = Recorder([[A, C], [B, A], [C]])
        result = _run(rec, T=3, lam=lam, seed=1)
        last = result.rounds[-1]
        log_v = vg_scores(result.dialog, result.candidates)
        log_a = aint_scores(last.question, last.answer, result.candidates)
        assert result.index == int(np.argmax(log_v if lam == 0.0 else log_a))


def test_same_seed_same_dialog_and_errors():
    first = _run(Recorder([[A, C], [B, A], [C]]), T=3, lam=0.9, seed=7)
    again = _run(Recorder([[A, C], [B, A], [C]]), T=3, lam=0.9, seed=7)
    assert first.dialog == again.dialog and first.region == again.region
    with pytest.raises(ValueError, match="T: expected at least 1"):
        _run(Recorder([[A]]), T=0, lam=0.9, seed=0)
    with pytest.raises(ValueError, match="no regions by round 1"):
        _run(Recorder([[]]), T=1, lam=0.9, seed=0)
    with pytest.raises(ValueError, match="round 1, region 0"):
        _run(Recorder([[(5.0, 0.0, 1.0, 1.0)]]), T=1, lam=0.9, seed=0)
    assert PragmaticConfig().lam == 0.9 and PragmaticConfig().rounds == 3


def test_silent_grasp_is_the_vg_argmax_on_the_instruction():
    rec = Recorder([[C, A, B]])
    index, proposals = silent_grasp(GroundingFns(rec.propose, rec.vg_log_prob), "I am hungry")
    assert proposals == [C, A, B] and index == 1
