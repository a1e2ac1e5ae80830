"""PROGrasp's pragmatic inference (Algorithm 1, line 7) and its dialog loop (Algorithm 1, §4.3.3).

Pragmatic inference picks, among the accumulated candidate regions R, the region that best
explains both the dialog (visual grounding, VG) and the last answer (answer interpretation, A-int):

    r̂ = argmax_{r ∈ R} log( P_A(ã_t | I, r, q̃_t)^λ · P_V(r | I, D≤t)^(1-λ) )
      = argmax_{r ∈ R} λ · log P_A(ã_t | I, r, q̃_t) + (1 - λ) · log P_V(r | I, D≤t)

λ is the rationality parameter in 0..1 (0.9 is best in §4.5.1, Figure 4.5). λ = 0 is LiteralGrasp
(VG only), λ = 1 is A-int-only. A term whose weight is 0 is left out of the sum rather than
multiplied, so a candidate with zero probability under the ignored module (log = -inf) does not
turn its score into NaN (0 · -inf).

The modules are plain callables over boxes ``(x1, y1, x2, y2)`` in pixels; the image I is whatever
the callables close over. Dialog histories are lists of strings ``[ℓ, q̃_1, ã_1, q̃_2, ã_2, ...]``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ela.platform.checks import at_least, probability

Box = tuple[float, float, float, float]


@dataclass
class PragmaticConfig:
    """Algorithm 1's hyperparameters."""

    rounds: int = at_least(1, default=3)  # T, dialog rounds before grasping (§4.5.1 studies T = 1..3)
    # λ, weight of A-int against VG in line 7 (0 = LiteralGrasp, 1 = A-int-only)
    lam: float = probability(default=0.9)
    seed: int = at_least(0, default=0)  # seed of the generator that samples r_t^q in line 4


def _log_probs(values: Any, name: str) -> np.ndarray:
    if hasattr(values, "detach"):  # a torch tensor
        values = values.detach().cpu().numpy()
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1 or array.shape[0] == 0:
        raise ValueError(f"{name}: expected [R] log-probabilities with R >= 1, got shape {list(array.shape)}")
    if np.any(np.isnan(array)) or np.any(array == np.inf):
        raise ValueError(f"{name}: expected log-probabilities (finite or -inf), got {array.tolist()}")
    return array


def pragmatic_scores(log_p_answer: Any, log_p_region: Any, lam: float = 0.9) -> np.ndarray:
    """The ``[R]`` scores λ · log P_A + (1 - λ) · log P_V of line 7, in nats.

    Args:
        log_p_answer: ``[R]`` log P_A(ã_t | I, r, q̃_t) for each candidate r (A-int).
        log_p_region: ``[R]`` log P_V(r | I, D≤t) for each candidate r (VG).
        lam: λ in 0..1. At λ = 0 the scores are exactly ``log_p_region``, at λ = 1 ``log_p_answer``.
    """
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"lam: expected the rationality parameter λ in 0..1, got {lam!r}")
    a = _log_probs(log_p_answer, "log_p_answer")
    v = _log_probs(log_p_region, "log_p_region")
    if a.shape != v.shape:
        raise ValueError(
            f"log_p_answer/log_p_region: expected the same [R], got {list(a.shape)} and {list(v.shape)}"
        )
    if lam == 0.0:
        return v.copy()
    if lam == 1.0:
        return a.copy()
    return lam * a + (1.0 - lam) * v


def pragmatic_inference(log_p_answer: Any, log_p_region: Any, lam: float = 0.9) -> int:
    """The index of the chosen candidate r̂ (Algorithm 1, line 7).

    Args:
        log_p_answer: ``[R]`` log P_A(ã_t | I, r, q̃_t) over the accumulated candidates.
        log_p_region: ``[R]`` log P_V(r | I, D≤t) over the same candidates.
        lam: λ in 0..1 (0.9 default; 0 = LiteralGrasp, 1 = A-int-only).

    Returns:
        The argmax index in ``0..R-1``; ties (including all scores -inf) go to the lowest index.
    """
    return int(np.argmax(pragmatic_scores(log_p_answer, log_p_region, lam)))


class VisualGrounding(Protocol):
    """VG (P_V): proposes regions from a dialog and scores given regions under a dialog."""

    def propose(self, dialog: Sequence[str]) -> Sequence[Box]:
        """R̃ ~ P_V(· | I, D): the regions VG predicts given the dialog so far."""
        ...

    def log_prob(self, dialog: Sequence[str], regions: Sequence[Box]) -> Any:
        """``[len(regions)]`` log P_V(r | I, D) of each region."""
        ...


@dataclass
class GroundingFns:
    """A :class:`VisualGrounding` made of two plain functions."""

    propose_fn: Callable[[Sequence[str]], Sequence[Box]]
    log_prob_fn: Callable[[Sequence[str], Sequence[Box]], Any]

    def propose(self, dialog: Sequence[str]) -> Sequence[Box]:
        return self.propose_fn(dialog)

    def log_prob(self, dialog: Sequence[str], regions: Sequence[Box]) -> Any:
        return self.log_prob_fn(dialog, regions)


@dataclass
class PragmaticRound:
    """What happened in round t of Algorithm 1."""

    proposals: list[Box]  # R̃_{t-1} from VG (line 2)
    asked: Box  # r_t^q, the sampled candidate the question is about (line 4)
    question: str  # q̃_t
    answer: str  # ã_t
    scores: list[float]  # line 7's score of each candidate in R at this round
    chosen: int  # index into PragmaticResult.candidates of r̂ after this round


@dataclass
class PragmaticResult:
    """The outcome of :func:`pragmatic_dialog`."""

    region: Box  # r̂ after the last round, the box handed to the grasping module (line 9)
    index: int  # position of ``region`` in ``candidates``
    candidates: list[Box]  # R, accumulated over rounds in first-seen order
    dialog: list[str]  # D = [ℓ, q̃_1, ã_1, ...]
    rounds: list[PragmaticRound] = field(default_factory=list)


def _box(value: Any, where: str) -> Box:
    try:
        box = tuple(float(c) for c in value)
    except (TypeError, ValueError):
        box = ()
    if len(box) != 4 or not (box[2] >= box[0] and box[3] >= box[1]):
        raise ValueError(f"{where}: expected a box (x1, y1, x2, y2) with x2 >= x1, y2 >= y1, got {value!r}")
    return box  # type: ignore[return-value]


def pragmatic_dialog(
    vg: VisualGrounding,
    qgen: Callable[[Sequence[str], Box], str],
    answer_fn: Callable[[str], str],
    aint: Callable[[str, str, Sequence[Box]], Any],
    instruction: str,
    T: int = 3,
    lam: float = 0.9,
    rng: np.random.Generator | int = 0,
) -> PragmaticResult:
    """Run Algorithm 1's dialog (lines 1-8) and return r̂ for the grasping module (line 9).

    Args:
        vg: VG, :class:`VisualGrounding` (``propose(dialog)``, ``log_prob(dialog, regions)``).
        qgen: Q-gen, ``qgen(dialog, region) -> question``: q̃_t ~ P_Q(· | I, D≤t-1, r_t^q).
        answer_fn: the user, ``answer_fn(question) -> answer``.
        aint: A-int, ``aint(question, answer, regions) -> [R]`` log P_A(ã_t | I, r, q̃_t).
        instruction: ℓ, the intention-oriented instruction, D_0.
        T: rounds of dialog, >= 1.
        lam: λ in 0..1.
        rng: a numpy Generator or a seed, for sampling r_t^q uniformly from R.
    """
    if T < 1:
        raise ValueError(f"T: expected at least 1 round of dialog, got {T}")
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"lam: expected the rationality parameter λ in 0..1, got {lam!r}")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    dialog: list[str] = [instruction]  # D ← {ℓ}
    candidates: list[Box] = []  # R = ∅
    seen: set[Box] = set()
    rounds: list[PragmaticRound] = []
    chosen = 0
    for t in range(1, T + 1):  # line 1: for t ← 1 to T
        history = list(dialog)  # D≤t-1
        # line 2: R̃_{t-1} ← P_V(· | I, D≤t-1)
        proposals = [
            _box(b, f"vg.propose at round {t}, region {i}") for i, b in enumerate(vg.propose(history))
        ]
        # line 3: R ← R ∪ R̃_{t-1} (a set: a box proposed again is not added twice)
        for box in proposals:
            if box not in seen:
                seen.add(box)
                candidates.append(box)
        if not candidates:
            raise ValueError(
                f"vg.propose returned no regions by round {t}; pragmatic inference needs candidates"
            )
        # line 4: q̃_t ← P_Q(· | I, D≤t-1, r_t^q) where r_t^q ~ R
        asked = candidates[int(rng.integers(len(candidates)))]
        question = qgen(history, asked)
        # line 5: the user provides an answer ã_t to the question q̃_t
        answer = answer_fn(question)
        # line 6: D ← D ∪ {q̃_t, ã_t}
        dialog.extend([question, answer])
        # line 7: r̂ ← argmax_{r ∈ R} λ log P_A(ã_t | I, r, q̃_t) + (1 - λ) log P_V(r | I, D≤t)
        log_p_answer = aint(question, answer, list(candidates))
        log_p_region = vg.log_prob(list(dialog), list(candidates))
        scores = pragmatic_scores(log_p_answer, log_p_region, lam)
        if scores.shape[0] != len(candidates):
            raise ValueError(
                f"aint/vg.log_prob at round {t}: expected {len(candidates)} scores, got {scores.shape[0]}"
            )
        chosen = int(np.argmax(scores))
        rounds.append(PragmaticRound(proposals, asked, question, answer, scores.tolist(), chosen))
    # line 8: end for; line 9 (grasp O(r̂, P)) belongs to the grasping module: ela.sim.prograsp.grasp_target
    return PragmaticResult(candidates[chosen], chosen, candidates, dialog, rounds)


def silent_grasp(vg: VisualGrounding, instruction: str) -> tuple[int, list[Box]]:
    """The SilentGrasp / Zero-Shot baseline (§4.4.3): r̂ = argmax_{r ∈ R̃} P_V(r | I, D = ℓ).

    Returns ``(index, proposals)``: the chosen index into VG's proposals for the instruction alone.
    """
    proposals = [_box(b, f"vg.propose region {i}") for i, b in enumerate(vg.propose([instruction]))]
    if not proposals:
        raise ValueError("vg.propose returned no regions for the instruction")
    log_p = _log_probs(vg.log_prob([instruction], proposals), "vg.log_prob")
    if log_p.shape[0] != len(proposals):
        raise ValueError(f"vg.log_prob: expected {len(proposals)} scores, got {log_p.shape[0]}")
    return int(np.argmax(log_p)), proposals
