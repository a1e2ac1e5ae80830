"""The PROGrasp job's findings (DESIGN.md principle 8): chapter 4's directional claims measured on
paired evaluation units, every learned method's margin over the reference baselines, and the offline
check of the modules, as one ``FindingsReport`` (orchestration/findings.py).

The inputs are the per-unit outcomes the job writes under ``outcomes/`` in its run directory, one of
each per training seed (``seeds=N``; the arms of one seed pair on the same units):

- per evaluated split, ``report.record_outcomes``: every method's hit (IoU > 0.5, 1/0) and questions
  per record;
- ``report.online_outcomes``: every online method's discovery and grasp success (1/0) per scene;
- ``workers/prograsp/evaluator.grounding_check``: VG's and A-int's hit and chance per gold val round.

Every claim keeps its row in every preset: a split, the online stage or the check that did not run
gives ``missing`` rows that say why. The ids (``claim_ids()``) are:

    t4.1/<split>/prograsp-vs-literal, t4.1/<split>/literal-vs-silent     Table 4.1, Acc@0.5
    t4.1/<split>/prograsp-vs-aint-only                                   Table 4.1, Acc@0.5
    t4.4/<split>/prograsp-vs-literal                                     Table 4.4, questions, direction -1
    t4.5/discovery-prograsp-vs-silent, t4.5/grasp-prograsp-vs-silent     Table 4.5, online
    baseline/<split>/<method>-vs-rand-{prop,cand}                        offline margins
    baseline/online/{discovery,grasp}/<method>-vs-rand-prop              online margins
    check/vg-vs-chance, check/aint-vs-chance                             the offline check

(``rand-prop``: the random proposal, ``rand-cand``: the random candidate.)

Table 4.4's claim ("PROGrasp needs no more questions than LiteralGrasp") is tested as PROGrasp <
LiteralGrasp (direction -1, the paper's numbers are fewer): ``reproduced`` means significantly
fewer, ``inconclusive`` is what "no more" allows, and only ``contradicted`` (significantly more)
refutes it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ela.orchestration.findings import Claim, FindingsReport, baseline_claim, evaluate
from ela.orchestration.prograsp.config import EVAL_SPLITS

# Table 4.1, Acc@0.5 in % on IM-Dial (OFA-based modules)
TABLE_4_1 = {
    "val": {"SilentGrasp": 50, "A-int-only": 82, "LiteralGrasp": 84, "PROGrasp": 87},
    "test-seen": {"SilentGrasp": 54, "A-int-only": 81, "LiteralGrasp": 85, "PROGrasp": 90},
    "test-unseen": {"SilentGrasp": 45, "A-int-only": 78, "LiteralGrasp": 73, "PROGrasp": 83},
    "test-cluttered": {"SilentGrasp": 41, "A-int-only": 83, "LiteralGrasp": 84, "PROGrasp": 88},
}
# Table 4.4, mean questions until IoU > 0.5 (test splits only)
TABLE_4_4 = {
    "test-seen": {"LiteralGrasp": 1.55, "PROGrasp": 1.53},
    "test-unseen": {"LiteralGrasp": 1.78, "PROGrasp": 1.72},
    "test-cluttered": {"LiteralGrasp": 1.71, "PROGrasp": 1.69},
}
# Table 4.5, total over 100 scenes: object discovery / success rate in %
TABLE_4_5 = {"discovered": {"SilentGrasp": 56, "PROGrasp": 84},
             "grasp_success": {"SilentGrasp": 33, "PROGrasp": 50}}  # fmt: skip

SLUG = {"PROGrasp": "prograsp", "LiteralGrasp": "literal", "SilentGrasp": "silent",
        "A-int-only": "aint-only", "GDH": "gdh", "Random proposal": "rand-prop",
        "Random candidate": "rand-cand"}  # a method's name in claim ids  # fmt: skip
ACC = "Acc@0.5 (1/0 per record)"
QUESTIONS = "questions until IoU > 0.5 (1..T per record)"
# online outcome field -> (id part, what it is, the metric)
ONLINE = {"discovered": ("discovery", "object discovery", "object discovery (1/0 per scene)"),
          "grasp_success": ("grasp", "grasp success", "grasp success (1/0 per scene)")}  # fmt: skip
LEARNED = ("PROGrasp", "LiteralGrasp", "A-int-only", "SilentGrasp")  # offline methods with a baseline margin
DIALOG = ("PROGrasp", "LiteralGrasp", "A-int-only")  # the methods that choose among the candidates R
ONLINE_LEARNED = ("PROGrasp", "LiteralGrasp", "SilentGrasp")
RANDOM_PROPOSAL = "reference baseline: a seeded random proposal (any object box of the image)"
RANDOM_CANDIDATE = "reference baseline: a seeded random candidate of R (Table 4.4's Random)"
CHECK = {  # the offline check's modules: (id, model, metric, reference)
    "vg": ("check/vg-vs-chance", "VG", "top-1 proposal = target (1/0 per gold val round)",
           "offline check: VG's top-1 proposal on the gold dialog; chance = 1 / proposals"),
    "aint": ("check/aint-vs-chance", "A-int", "top candidate = target (1/0 per gold val round)",
             "offline check: A-int's top candidate for the gold answer; chance = 1 / candidates"),
}  # fmt: skip


# ------------------------------------------------------------------------------- the claims


def offline_claims(split: str) -> list[tuple[Claim, str]]:
    """Table 4.1's and 4.4's claims on ``split``, each with the outcome field it reads (hit, questions)."""
    acc = TABLE_4_1[split]

    def beats(a: str, b: str) -> tuple[Claim, str]:
        reference = f"Table 4.1, {split}: Acc@0.5 {acc[a]}% vs {acc[b]}%"
        claim = Claim(f"t4.1/{split}/{SLUG[a]}-vs-{SLUG[b]}", f"{a} beats {b} in Acc@0.5 on {split}",
                      reference, a, b, ACC, 1, "mcnemar")  # fmt: skip
        return claim, "hit"

    q = TABLE_4_4.get(split)
    reference = (f"Table 4.4, {split}: {q['PROGrasp']} vs {q['LiteralGrasp']} questions" if q
                 else "Table 4.4 reports the test splits only (no number for val)")  # fmt: skip
    questions = Claim(
        f"t4.4/{split}/prograsp-vs-literal",
        f"PROGrasp needs no more questions than LiteralGrasp on {split} (tested as fewer; "
        "contradicted = more)",
        reference, "PROGrasp", "LiteralGrasp", QUESTIONS, -1, "permutation",
    )  # fmt: skip
    return [beats("PROGrasp", "LiteralGrasp"), beats("LiteralGrasp", "SilentGrasp"),
            beats("PROGrasp", "A-int-only"), (questions, "questions")]  # fmt: skip


def online_claims() -> list[tuple[Claim, str]]:
    """Table 4.5's claims, each with the online outcome field it reads."""
    out = []
    for field, (part, what, metric) in ONLINE.items():
        n = TABLE_4_5[field]
        claim = Claim(f"t4.5/{part}-prograsp-vs-silent", f"PROGrasp beats SilentGrasp online in {what}",
                      f"Table 4.5, total: {n['PROGrasp']}% vs {n['SilentGrasp']}%", "PROGrasp", "SilentGrasp",
                      metric, 1, "mcnemar")  # fmt: skip
        out.append((claim, field))
    return out


def baseline_claims(split: str) -> list[tuple[Claim, str]]:
    """Each learned method's margin over the random proposal and (dialog methods) the random
    candidate on ``split``, in Acc@0.5 (GDH on val only: it needs gold dialogs)."""
    out = []
    for model in LEARNED + (("GDH",) if split == "val" else ()):
        for base, reference, models in (("Random proposal", RANDOM_PROPOSAL, LEARNED + ("GDH",)),
                                        ("Random candidate", RANDOM_CANDIDATE, DIALOG)):  # fmt: skip
            if model in models:
                cid = f"baseline/{split}/{SLUG[model]}-vs-{SLUG[base]}"
                claim = baseline_claim(cid, model, base, ACC, reference=reference, test="mcnemar")
                out.append((claim, "hit"))
    return out


def online_baseline_claims() -> list[tuple[Claim, str]]:
    """Each online method's margin over the random proposal in discovery and grasp success."""
    out = []
    for field, (part, _, metric) in ONLINE.items():
        for model in ONLINE_LEARNED:
            cid = f"baseline/online/{part}/{SLUG[model]}-vs-rand-prop"
            claim = baseline_claim(cid, model, "Random proposal", metric, reference=RANDOM_PROPOSAL,
                                   test="mcnemar")  # fmt: skip
            out.append((claim, field))
    return out


def check_claims() -> list[tuple[Claim, str]]:
    """The offline check's rows: each module's hits against chance (permutation: chance is not 1/0)."""
    return [(baseline_claim(cid, model, "chance", metric, reference=reference), module)
            for module, (cid, model, metric, reference) in CHECK.items()]  # fmt: skip


def claim_ids() -> list[str]:
    """Every row id of the PROGrasp findings, in report order (the same in every preset)."""
    return [r.claim.id for r in prograsp_findings({}, None, None).rows]


# ------------------------------------------------------------------------------- the report


def _arm(per_seed: Sequence[dict] | None, field: str, name: str) -> Any | None:
    """``name``'s values under ``field`` of every seed's outcomes: one array (one seed), a list of
    arrays (several seeds), or None when some seed has none."""
    if not per_seed:
        return None
    values = [o.get(field, {}).get(name) for o in per_seed]
    if any(v is None for v in values):
        return None
    return values[0] if len(values) == 1 else values


def _measure(report: FindingsReport, rows: list[tuple[Claim, str]], per_seed: Sequence[dict] | None,
             where: str, why: str, settings: dict) -> None:  # fmt: skip
    """Add a row per claim from the outcomes of one source (``where``: a split, ``online``, ``check``);
    ``why``: the reason the whole source is missing."""
    for claim, field in rows:
        names = ("hit", "chance") if where == "check" else (claim.arm_a, claim.arm_b)  # check: field = module
        a, b = (_arm(per_seed, field, name) for name in names)
        if not per_seed:
            reason = why
        else:
            absent = [arm for arm, v in ((claim.arm_a, a), (claim.arm_b, b)) if v is None]
            reason = f"{' and '.join(absent)}: no {field} on {where} in every seed" if absent else ""
        report.add(evaluate(claim, a, b, reason=reason, **settings))


def prograsp_findings(
    offline: Mapping[str, Sequence[dict] | None],
    online: Sequence[dict] | None,
    checks: Sequence[dict] | None,
    reasons: Mapping[str, str] | None = None,
    **settings: Any,
) -> FindingsReport:
    """The PROGrasp findings from per-unit outcomes (module docstring), one row per ``claim_ids()``.

    Args:
        offline: split -> one ``record_outcomes`` per training seed (None or absent: not evaluated);
            every split of ``EVAL_SPLITS`` gets its rows.
        online: one ``online_outcomes`` per seed, or None (the online stage did not run).
        checks: one ``grounding_check`` per seed, or None (no gold val rounds).
        reasons: why a source is None, keyed by split, ``"online"`` or ``"check"``.
        settings: ``n_resamples``, ``seed``, ``confidence`` of ``findings.evaluate``.

    Returns:
        The ``FindingsReport`` of job ``prograsp``: the claims (Tables 4.1, 4.4, 4.5), then the
        baseline margins and the offline check.
    """
    reasons = dict(reasons or {})
    report = FindingsReport("prograsp")
    for split in EVAL_SPLITS:
        why = reasons.get(split, f"{split} not evaluated")
        _measure(report, offline_claims(split), offline.get(split), split, why, settings)
    why_online = reasons.get("online", "the online stage did not run")
    _measure(report, online_claims(), online, "online", why_online, settings)
    for split in EVAL_SPLITS:
        why = reasons.get(split, f"{split} not evaluated")
        _measure(report, baseline_claims(split), offline.get(split), split, why, settings)
    _measure(report, online_baseline_claims(), online, "online", why_online, settings)
    why_check = reasons.get("check", "no gold val rounds to check")
    _measure(report, check_claims(), checks, "check", why_check, settings)
    return report


def check_text(check: dict, seed: int = 0) -> str:
    """The offline check of one seed as log lines: each module's accuracy beside chance, in %."""
    lines = []
    for module, (_, model, metric, _) in CHECK.items():
        hit, chance = check[module]["hit"], check[module]["chance"]
        if not hit:
            lines.append(f"check (seed {seed}): {model}: no gold rounds")
            continue
        lines.append(f"check (seed {seed}): {model} {metric.split(' (')[0]}: {100 * np.mean(hit):.1f}% "
                     f"(chance {100 * np.mean(chance):.1f}%) on {len(hit)} gold val rounds")  # fmt: skip
    return "\n".join(lines)
