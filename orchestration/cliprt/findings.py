"""The CLIP-RT study's findings (DESIGN.md principle 8): chapter 5's ablation claims (Fig. 5.26)
measured on paired closed-loop trials, and every learned variant's margin over the reference
baselines, as one ``FindingsReport`` (orchestration/findings.py).

Two kinds of evaluation unit, each shared by every variant:

- a *trial*, keyed by ``(task, scene seed)``: trial i of every task starts from scene seed
  ``eval.seed + i`` for every variant, so two variants pair trial by trial; a family's row pools
  the trials of the study's tasks of that family (success 1/0, exact McNemar);
- a *held-out step*: the teleoperated steps of the episodes the study's ``heldout`` stage keeps out
  of every variant's finetuning, in one fixed order; 1 where the variant's top-1 action is the
  step's action. The majority-action baseline scores the same steps.

The inputs, per training seed (``seeds=N``; the arms of one seed pair on the same units, the seeds
pool by the two-level bootstrap)::

    {"trials": {variant: [the evaluator's trial records: task, family, seed, success, ...]},
     "heldout": {variant: [1/0 per held-out step]}}

and the majority baseline's ``[1/0 per held-out step]`` (the same for every seed). A variant absent
from a seed, a family without tasks, or no held-out steps give ``missing`` rows that say why. The
ids (``claim_ids()``), with ``<family>`` common or novel:

    fig5.26/<family>/cliprt-vs-passive     STD helps
    fig5.26/<family>/cliprt-vs-action      language supervision helps
    fig5.26/<family>/cliprt-vs-zero        finetuning on the study's tasks helps
    fig5.26/<family>/cliprt-vs-bc          choosing by language beats a classifier head
    deviation/<family>/film-vs-cliprt      the film context (not the paper's) beats eq. 5.3's sum
    deviation/point_to/film-vs-cliprt      the same on point_to, whose target only the instruction names
    fig5.26/heldout/cliprt-vs-<other>      each of the four ablations on the held-out steps (offline)
    deviation/heldout/film-vs-cliprt       the film context on the held-out steps (offline)
    baseline/heldout/<variant>-vs-majority   the offline check, for each learned variant
    baseline/<family>/<variant>-vs-random    closed-loop success over the random policy
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ela.orchestration.cliprt.config import LABELS
from ela.orchestration.findings import Claim, FindingsReport, Row, baseline_claim, baseline_margin, evaluate

FAMILIES = ("common", "novel")
LEARNED = ("cliprt", "cliprt_action", "cliprt_passive", "cliprt_zero", "bc", "cliprt_film")  # with margins
FUSION_TASK = "point_to"  # the task an additive context cannot solve: three objects, the target named
RANDOM, MAJORITY = "random", "majority"
HELDOUT = "heldout"  # where a claim is read on the held-out steps, not on trials
SUCCESS = "success (1/0 per trial, pooled over the family's tasks)"
STEP = "held-out top-1 step accuracy (1/0 per teleoperated step)"
MAJORITY_LABEL = "Majority action"
MAJORITY_REF = "reference baseline: each task's most frequent action in the finetuning demonstrations"
RANDOM_REF = "reference baseline: a seeded policy drawing uniformly among the vocabulary's actions"
# Fig. 5.26's averages (%, §5.5): CLIP-RT 54 Common / 40 Novel; CLIP-RT-Action 11 / 17 points lower.
# The figure shows Passive and Zero on Common only, and no BC (its action-as-token model is OpenVLA).
ABLATIONS = {  # arm B -> (id part, what CLIP-RT's win over it shows, the paper per family)
    "cliprt_passive": ("cliprt-vs-passive", "STD helps", {
        "common": "Fig. 5.26 (Common): CLIP-RT 54% on average; CLIP-RT-Passive 'struggles in most tasks'",
        "novel": "Fig. 5.26 shows CLIP-RT-Passive on Common only; the paper's direction, on Novel"}),
    "cliprt_action": ("cliprt-vs-action", "language supervision helps", {
        "common": "Fig. 5.26 (Common): CLIP-RT 54%, CLIP-RT-Action 11 points lower",
        "novel": "Fig. 5.26 (Novel): CLIP-RT 40%, CLIP-RT-Action 17 points lower"}),
    "cliprt_zero": ("cliprt-vs-zero", "finetuning on the trained tasks helps", {
        "common": "Fig. 5.26 (Common): CLIP-RT 54%; CLIP-RT-Zero (no in-domain data) lower",
        "novel": "Fig. 5.26 shows CLIP-RT-Zero on Common only; here it is pretrained on Common tasks alone"}),
    "bc": ("cliprt-vs-bc", "choosing the action by its language beats a classifier head", {
        "common": "not in Fig. 5.26 (its action-as-token model, OpenVLA: 51% vs CLIP-RT 54%)",
        "novel": "not in Fig. 5.26 (its action-as-token model, OpenVLA: 23% vs CLIP-RT 40%)"}),
}  # fmt: skip
OFFLINE_REF = (
    "Fig. 5.26 measures closed-loop success; this row reads the same direction offline, on the held-out "
    "teleoperated steps every variant is checked on (top-1 action = the step's)"
)
DEVIATION_REF = (
    "not in the paper: eq. 5.3 adds f(v) and g(l'), so the instruction adds a vote per action and cannot "
    "change the image's; the film context scales and shifts f(v) by g(l') (docs/cliprt.md)"
)


# ------------------------------------------------------------------------------- the units


def trial_outcomes(
    trials: Sequence[Mapping[str, Any]], family: str | None = None
) -> dict[tuple[str, int], int]:
    """``{(task, scene seed): success 1/0}`` of a variant's trial records (the evaluator's), those of
    ``family`` only when given (a family, or a task's name for that task alone); ValueError on a trial
    key seen twice."""
    out: dict[tuple[str, int], int] = {}
    for i, t in enumerate(trials):
        if family is not None and family not in (t["family"], t["task"]):
            continue
        key = (str(t["task"]), int(t["seed"]))
        if key in out:
            raise ValueError(f"trials[{i}]: trial {key} (task, scene seed) appears twice")
        out[key] = int(bool(t["success"]))
    return out


def paired_trials(
    a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], family: str | None = None
) -> tuple[list[tuple[str, int]], np.ndarray, np.ndarray]:
    """(the shared ``(task, scene seed)`` keys, sorted; arm a's and arm b's 1/0 success on them).
    Two variants of one study run the same trials: ValueError naming the keys when they do not."""
    sa, sb = trial_outcomes(a, family), trial_outcomes(b, family)
    if sa.keys() != sb.keys():
        only = sorted(sa.keys() ^ sb.keys())
        raise ValueError(
            f"the two arms ran different trials: {only[:5]} in one arm only ({len(only)} in all)"
        )
    keys = sorted(sa)
    return (
        keys,
        np.array([sa[k] for k in keys], dtype=np.int64),
        np.array([sb[k] for k in keys], dtype=np.int64),
    )


# ------------------------------------------------------------------------------- the claims


def _scope(where: str) -> tuple[str, str]:
    """(what a claim on ``where`` is measured on, in words; its metric): a family's trials, one
    task's (point_to), or ``HELDOUT``, the held-out steps (the offline reading of the same claim)."""
    if where == HELDOUT:
        return "held-out top-1 step accuracy", STEP
    return (f"the {where.capitalize()} tasks" if where in FAMILIES else where), SUCCESS


def ablation_claims(where: str) -> list[tuple[Claim, str, str]]:
    """Fig. 5.26's claims on ``where`` (a family, or ``HELDOUT``), each with the variants of its arms."""
    on, metric = _scope(where)
    out = []
    for other, (part, shows, references) in ABLATIONS.items():
        text = f"CLIP-RT beats {LABELS[other]} on {on} ({shows})"
        reference = OFFLINE_REF if where == HELDOUT else references[where]
        claim = Claim(f"fig5.26/{where}/{part}", text, reference, LABELS["cliprt"], LABELS[other], metric, 1,
                      "mcnemar")  # fmt: skip
        out.append((claim, "cliprt", other))
    return out


def deviation_claims() -> list[tuple[Claim, str, str, str]]:
    """The film context against eq. 5.3's sum, each with its arms and where it is measured (a
    family's trials, point_to's alone, or the held-out steps)."""
    out = []
    for where in (*FAMILIES, FUSION_TASK, HELDOUT):
        on, metric = _scope(where)
        text = f"{LABELS['cliprt_film']} beats CLIP-RT on {on} (the instruction can change the image's vote)"
        claim = Claim(f"deviation/{where}/film-vs-cliprt", text, DEVIATION_REF, LABELS["cliprt_film"],
                      LABELS["cliprt"], metric, 1, "mcnemar")  # fmt: skip
        out.append((claim, "cliprt_film", "cliprt", where))
    return out


def heldout_claims() -> list[tuple[Claim, str]]:
    """The offline check's rows: each learned variant's held-out top-1 step accuracy over the
    majority action's."""
    return [(baseline_claim(f"baseline/{HELDOUT}/{v}-vs-{MAJORITY}", LABELS[v], MAJORITY_LABEL, STEP,
                            reference=MAJORITY_REF, test="mcnemar"), v) for v in LEARNED]  # fmt: skip


def random_claims(family: str) -> list[tuple[Claim, str]]:
    """Each learned variant's closed-loop success over the random policy on ``family``."""
    return [(baseline_claim(f"baseline/{family}/{v}-vs-{RANDOM}", LABELS[v], LABELS[RANDOM], SUCCESS,
                            reference=RANDOM_REF, test="mcnemar"), v) for v in LEARNED]  # fmt: skip


def claim_ids() -> list[str]:
    """Every row id of the CLIP-RT findings, in report order."""
    return [r.claim.id for r in cliprt_findings(None, None).rows]


# ------------------------------------------------------------------------------- the report


def _pooled(per_seed: list[np.ndarray]) -> Any:
    return per_seed[0] if len(per_seed) == 1 else per_seed


def _why_absent(variant: str, reasons: Mapping[str, str], what: str = "") -> str:
    """Why ``variant``'s outcomes are absent: it did not run (key ``variant``), or its ``what``
    outcomes were not written (key ``<what>/<variant>``)."""
    default = f"{LABELS[variant]} ({variant}) not run in this preset's variants"
    return reasons.get(variant) or reasons.get(f"{what}/{variant}") or default


def _success_arms(per_seed: Sequence[Mapping] | None, va: str, vb: str, family: str,
                  reasons: Mapping[str, str]) -> tuple[Any, Any, str]:  # fmt: skip
    """Arms a and b of a success row: (one array, or one per seed, each; "") or (None, None, why)."""
    if not per_seed:
        return None, None, reasons.get("trials", "no closed-loop trials in this run")
    arms_a, arms_b = [], []
    for s, seed in enumerate(per_seed):
        for v in (va, vb):
            if v not in seed.get("trials", {}):
                return None, None, _why_absent(v, reasons) + (f" (training seed {s})" if s else "")
        try:
            keys, a, b = paired_trials(seed["trials"][va], seed["trials"][vb], family)
        except ValueError as e:
            raise ValueError(f"{family} trials of {va} and {vb}, training seed {s}: {e}") from None
        if not keys:
            what = f"no {family.capitalize()} task" if family in FAMILIES else f"no {family}"
            return None, None, f"{what} among the study's tasks"
        arms_a.append(a)
        arms_b.append(b)
    return _pooled(arms_a), _pooled(arms_b), ""


def _heldout_arms(per_seed: Sequence[Mapping] | None, variant: str, majority: Sequence[int] | None,
                  reasons: Mapping[str, str]) -> tuple[Any, Any, str]:  # fmt: skip
    """The variant's held-out outcomes and the majority's (repeated for every seed), or why not."""
    if majority is None or len(majority) == 0:
        return None, None, reasons.get("heldout", "no held-out steps in this run")
    if not per_seed:
        return None, None, reasons.get("trials", "no variant ran")
    arms = []
    for s, seed in enumerate(per_seed):
        if variant not in seed.get("heldout", {}):
            return (
                None,
                None,
                _why_absent(variant, reasons, "heldout") + (f" (training seed {s})" if s else ""),
            )
        arms.append(np.asarray(seed["heldout"][variant], dtype=np.int64))
    base = np.asarray(majority, dtype=np.int64)
    return _pooled(arms), _pooled([base] * len(arms)), ""


def _arms(per_seed: Sequence[Mapping] | None, va: str, vb: str, where: str, majority: Sequence[int] | None,
          reasons: Mapping[str, str]) -> tuple[Any, Any, str]:  # fmt: skip
    """Two variants' outcomes on ``where``'s units: paired trials, or on ``HELDOUT`` the same held-out
    steps (one array, or one per seed, each), or (None, None, why)."""
    if where != HELDOUT:
        return _success_arms(per_seed, va, vb, where, reasons)
    a, _, why = _heldout_arms(per_seed, va, majority, reasons)
    if not why:
        b, _, why = _heldout_arms(per_seed, vb, majority, reasons)
    return (None, None, why) if why else (a, b, "")


def cliprt_findings(
    per_seed: Sequence[Mapping[str, Mapping]] | None,
    majority: Sequence[int] | None,
    reasons: Mapping[str, str] | None = None,
    **settings: Any,
) -> FindingsReport:
    """The CLIP-RT findings from per-unit outcomes (module docstring), one row per ``claim_ids()``.

    Args:
        per_seed: one ``{"trials": {variant: records}, "heldout": {variant: 1/0 list}}`` per training
            seed, or None (nothing ran).
        majority: the majority action's 1/0 per held-out step, or None (no held-out steps).
        reasons: why an input is absent, keyed by a variant's name, ``"heldout"`` or ``"trials"``.
        settings: ``n_resamples``, ``seed``, ``confidence`` of ``findings.evaluate``.

    Returns:
        The ``FindingsReport`` of job ``cliprt``: Fig. 5.26's claims on Common, Novel and the held-out
        steps, the film deviation on each, then the offline check's margins over the majority action
        and the margins over the random policy.
    """
    reasons = dict(reasons or {})
    report = FindingsReport("cliprt")
    for where in (*FAMILIES, HELDOUT):
        for claim, va, vb in ablation_claims(where):
            a, b, why = _arms(per_seed, va, vb, where, majority, reasons)
            report.add(evaluate(claim, a, b, reason=why, **settings))
    for claim, va, vb, where in deviation_claims():
        a, b, why = _arms(per_seed, va, vb, where, majority, reasons)
        report.add(evaluate(claim, a, b, reason=why, **settings))
    for claim, variant in heldout_claims():
        a, b, why = _heldout_arms(per_seed, variant, majority, reasons)
        report.add(evaluate(claim, a, b, reason=why, **settings))
    for family in FAMILIES:
        for claim, variant in random_claims(family):
            a, b, why = _success_arms(per_seed, variant, RANDOM, family, reasons)
            report.add(evaluate(claim, a, b, reason=why, **settings))
    return report


def offline_check(variant: str, correct: Sequence[int], majority: Sequence[int], actions: int,
                  **settings: Any) -> tuple[Row, str]:  # fmt: skip
    """One variant's offline check: its margin over the majority action on the held-out steps, as the
    findings' row, and the log line that says it (with chance = 1 / ``actions``)."""
    if variant not in LEARNED:
        raise ValueError(f"offline check: {variant!r} is not a learned variant ({list(LEARNED)})")
    claim = next(c for c, v in heldout_claims() if v == variant)
    row = baseline_margin(claim.id, claim.arm_a, claim.arm_b, STEP, correct, majority, reference=MAJORITY_REF,
                          test="mcnemar", **settings)  # fmt: skip
    f = row.finding
    line = (f"offline check: {LABELS[variant]} held-out top-1 {row.mean_a:.1%} vs majority action "
            f"{row.mean_b:.1%} (chance {1 / actions:.1%}) on {f.n} steps: margin {f.effect:+.1%} "
            f"[{f.low:+.1%}, {f.high:+.1%}], p {f.p_value:.2g}")  # fmt: skip
    if f.verdict != "reproduced":
        line += " - it does not beat the majority action, so expect its trials to show little"
    return row, line
