"""The GST job's findings (DESIGN.md principle 8): chapter 3's directional claims measured on paired
evaluation units, and every model's margin over the reference baselines.

A *unit* is one validation dialog round, keyed by ``(image_id, round)``; two models are paired on the
rounds both were scored on. A run's results (``report/units.json`` in its run directory, written by
the job's report) are plain JSON::

    {"config": {"ppl", "mcr", "iir", "copy", "gold_fraction", "tau", "iterations", "seed", "seeds"},
     "seeds": [{"eval": {model: units}, "robustness": {model: units} | None,
                "silver": {"kept_right", "kept_judged", "dropped_right", "dropped_judged"} | None,
                "judge": {"judged", "win", "lose", "first_right", "second_right"} | None,
                "other_image": units | None}, ...]}

with one entry per training seed; ``units`` are ``visdial_protocol``'s (``image_id``, ``round``,
``rank``, ``ndcg``) or the robustness report's (``clean``, ``fgsm_<ε>``); ``other_image`` the teacher's
on val with every image's regions swapped for another val image's (what it scores without looking).
The rows of the PPL/MCR/IIR ablations and of Table 3.3's other gold fraction read the same layout from
the job's own sweep arms (orchestration/gst/sweep.py) or from another job's ``report/units.json``
(``findings.*`` in the config); without either they are ``missing`` and say why.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ela.models.stats import compare_unpaired
from ela.orchestration.findings import Claim, FindingsReport, Row, baseline_margin, evaluate, missing
from ela.platform.checks import above, at_least
from ela.platform.store import RunStore

__all__ = [
    "CLAIMS",
    "FindingsConfig",
    "FindingsReport",
    "gst_findings",
    "image_margin",
    "load_results",
    "teacher_margin",
]

UNITS = "report/units.json"  # a run's per-unit results, in its run directory
TEACHER, STUDENT = "teacher", "student-iter1"
BASELINES = {"prior": "answer prior", "random": "random ranking"}  # row name → the baseline in words
METRICS = {"ndcg": "NDCG", "mrr": "MRR (1/rank)"}  # per round: NDCG (0-1), 1 / rank of the gold answer
RIGHT = "right (1/0)"  # an answer judged against the scene graph
# row → (the switch in a run's config, its label, the paper's NDCG without it, the job's override)
ABLATIONS = {
    "no-ppl": ("ppl", "PPL", 63.96, "ppl=false"),
    "no-mcr": ("mcr", "MCR", 63.71, "dialog.mcr=false"),
    "no-iir": ("iir", "IIR", 64.57, "iir.enabled=false"),
}
UNPAIRED = "unpaired-permutation"  # the test of the kept-vs-dropped row (two different sets of answers)


@dataclass
class FindingsConfig:
    """Which other GST jobs fill the ablation and low-data rows where the job's own sweep does not run
    them (run ids; empty: missing), and the resampling of every row. A finished job recomputes its
    findings when resumed with these set."""

    no_ppl: str = ""  # run id of the same job with ppl=false: the t3.2/no-ppl row
    no_mcr: str = ""  # run id of the same job with dialog.mcr=false: the t3.2/no-mcr row
    no_iir: str = ""  # run id of the same job with iir.enabled=false: the t3.2/no-iir row
    regime: str = ""  # run id of the same job with another gold_fraction: the t3.3/low-data row
    epsilon: float = above(0, default=0.1)  # the FGSM ε of the fig3.3 row (one of the job's epsilons)
    resamples: int = at_least(1, default=10_000)  # bootstrap and permutation resamples per row


CLAIMS = {
    "t3.2/ndcg": Claim("t3.2/ndcg", "the student beats its teacher on NDCG", "Table 3.2: NDCG 65.06 vs 64.50",
                       STUDENT, TEACHER, METRICS["ndcg"]),
    "t3.2/mrr": Claim("t3.2/mrr", "the student beats its teacher on MRR", "Table 3.2: MRR 52.84 vs 52.06",
                      STUDENT, TEACHER, METRICS["mrr"]),
    "t3.2/iter-ndcg": Claim("t3.2/iter-ndcg", "the last iteration's student beats the teacher on NDCG",
                            "Table 3.2: NDCG 65.47 (iteration 3) vs 64.50", "last student", TEACHER,
                            METRICS["ndcg"]),
    "t3.2/iter-mrr": Claim("t3.2/iter-mrr", "the last iteration's student beats the teacher on MRR",
                           "Table 3.2: MRR 53.19 (iteration 3) vs 52.06", "last student", TEACHER,
                           METRICS["mrr"]),
    "t3.3/low-data": Claim("t3.3/low-data", "the student's NDCG gain is larger with less gold data",
                           "Table 3.3: NDCG +11.09 at 1% gold, +2.42 at 30%", "gain, less gold",
                           "gain, more gold", METRICS["ndcg"]),
    **{f"t3.2/{key}": Claim(f"t3.2/{key}", f"removing {label} costs the student NDCG",
                            f"Table 3.2: NDCG 65.06 vs {ndcg} without {label}", STUDENT,
                            f"{STUDENT} w/o {label}", METRICS["ndcg"])
       for key, (_, label, ndcg, _) in ABLATIONS.items()},
    "fig3.3/fgsm": Claim("fig3.3/fgsm", "the student loses less NDCG than the teacher under FGSM",
                         "Fig. 3.3, eps 0.1: NDCG 65.47 -> 45.43 (student-iter3), 64.50 -> 21.60 (teacher)",
                         "last student", TEACHER, "NDCG drop", direction=-1),
    "t3.5/judge": Claim("t3.5/judge", "the student answers right more often than its teacher",
                        "Table 3.5: student wins 0.39, loses 0.13 (500 judgments)", STUDENT, TEACHER, RIGHT,
                        test="mcnemar"),
    "s3.3/ppl-filter": Claim("s3.3/ppl-filter", "silver answers the filter keeps are right more often",
                             "§3.3: low perplexity marks confident, accurate answers (no number given)",
                             "kept", "dropped", RIGHT),
}  # fmt: skip


# ------------------------------------------------------------------------------- pairing units


def load_results(run_id: str, key: str, what: str) -> Mapping | str:
    """The results (``report/units.json``) of the GST job ``run_id``, or why there are none: the reason
    of the rows it would fill. ``key`` names the config key that gave ``run_id``, ``what`` the setting
    that job must differ in ("ppl=false")."""
    if not run_id:
        return f"not run: set {key}=<run id> of this job with {what}, or run the arm in this job (sweep.*)"
    try:
        results = RunStore(run_id).read_json(UNITS)
    except ValueError as e:  # a malformed run id or file
        return f"{key}={run_id}: {e}"
    if results is None:
        return f"{key}={run_id}: no {UNITS} in that run (not finished, or under another ELA_HOME)"
    return results


def unit_values(units: Mapping[str, Sequence], metric: str) -> dict[tuple[int, int], float]:
    """``{(image_id, round): value}`` of ``metric`` on the rounds that have it: ``mrr`` is the round's
    reciprocal rank 1 / rank (its mean is MRR), any other name a list of ``units`` (``ndcg``: None on
    rounds without dense relevance)."""
    values = [1.0 / r for r in units["rank"]] if metric == "mrr" else units[metric]
    keys = zip(units["image_id"], units["round"], strict=True)
    return {(int(i), int(t)): float(v) for (i, t), v in zip(keys, values, strict=True) if v is not None}


def paired(
    a: Mapping[str, Sequence], b: Mapping[str, Sequence], metric: str
) -> tuple[np.ndarray, np.ndarray]:
    """``metric`` of two models on the rounds both have, in ``a``'s order: ``([n], [n])`` arrays whose
    element i is the same (image_id, round); ValueError when they share no round."""
    va, vb = unit_values(a, metric), unit_values(b, metric)
    keys = [k for k in va if k in vb]
    if not keys:
        raise ValueError(f"the two arms share no (image_id, round) with a value of {metric!r}")
    return np.array([va[k] for k in keys]), np.array([vb[k] for k in keys])


def drops(units: Mapping[str, Sequence], epsilon: float) -> dict[str, list]:
    """Robustness ``units`` as units of ``drop`` = clean NDCG - NDCG under FGSM at ``epsilon``, per round."""
    attacked = units[f"fgsm_{epsilon:g}"]
    return {"image_id": units["image_id"], "round": units["round"],
            "drop": [c - f for c, f in zip(units["clean"], attacked, strict=True)]}  # fmt: skip


def _arms(pairs: list[tuple[np.ndarray, np.ndarray]]) -> tuple[Any, Any]:
    """One (a, b) pair: the arrays; several seeds: the two lists, for ``evaluate`` to pool."""
    if len(pairs) == 1:
        return pairs[0]
    return [a for a, _ in pairs], [b for _, b in pairs]


def _paired_seeds(seeds_a: Sequence[Mapping], seeds_b: Sequence[Mapping], metric: str) -> tuple[Any, Any]:
    return _arms([paired(a, b, metric) for a, b in zip(seeds_a, seeds_b, strict=False)])


# ------------------------------------------------------------------------------- the report


def gst_findings(
    run: Mapping,
    baselines: Mapping[str, Mapping] | None,
    *,
    ablations: Mapping[str, Mapping | str] | None = None,
    regime: Mapping | str = "no run with another gold_fraction given (findings.regime=<run id>)",
    epsilon: float = 0.1,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> FindingsReport:
    """Every row of the GST findings, from per-unit results.

    Args:
        run: this job's results (module docstring).
        baselines: ``{"prior": units, "random": units}`` on the same validation rounds, or None.
        ablations: ``"no-ppl"``, ``"no-mcr"``, ``"no-iir"`` → the ablation job's results, or a string:
            why that arm is missing (a key left out: not run).
        regime: the results of the same job at another gold fraction, or why there is none.
        epsilon: the FGSM ε of the Fig. 3.3 row.
        n_resamples, seed: every row's resampling.

    Returns:
        A ``FindingsReport`` with a row for every claim in ``CLAIMS`` (``missing`` with its reason where
        an arm was not run) and a baseline row per model, baseline and metric (NDCG, MRR).
    """
    settings = {"n_resamples": n_resamples, "seed": seed}
    report = FindingsReport("gst")
    seeds = run["seeds"]
    models = [m for m in seeds[0]["eval"] if all(m in s["eval"] for s in seeds)]
    evals = {m: [s["eval"][m] for s in seeds] for m in models}
    for metric, key in (("ndcg", "t3.2/ndcg"), ("mrr", "t3.2/mrr")):
        report.add(_two_models(CLAIMS[key], evals, STUDENT, TEACHER, metric, settings))
    iterations = run["config"]["iterations"]
    for metric, key in (("ndcg", "t3.2/iter-ndcg"), ("mrr", "t3.2/iter-mrr")):
        if iterations < 2:
            report.add(missing(CLAIMS[key], f"iterations={iterations}: no student after a later iteration"))
        else:
            last, c = f"student-iter{iterations}", CLAIMS[key]
            claim = Claim(c.id, c.text, c.reference, last, c.arm_b, c.metric)
            report.add(_two_models(claim, evals, last, TEACHER, metric, settings))
    report.add(_regime(run, regime, settings))
    for key in ABLATIONS:
        arm = (ablations or {}).get(key, f"the {key} ablation was not run (findings.{key.replace('-', '_')})")
        report.add(_ablation(key, run, arm, settings))
    report.add(_fgsm(run, epsilon, settings))
    report.add(_judge(seeds, settings))
    report.add(_ppl_filter(run, settings))
    if TEACHER in evals:
        report.add(image_margin(evals[TEACHER], [s.get("other_image") for s in seeds], **settings))
    for model in models:
        for name, label in BASELINES.items():
            for metric in METRICS:
                report.add(_baseline(model, name, label, metric, evals[model], baselines, settings))
    return report


def _two_models(claim: Claim, evals: Mapping, a: str, b: str, metric: str, settings: dict) -> Row:
    absent = [m for m in (a, b) if m not in evals]
    if absent:
        return missing(claim, f"{' and '.join(absent)} not evaluated (iterations=0?)")
    return evaluate(claim, *_paired_seeds(evals[a], evals[b], metric), **settings)


def _gains(run: Mapping) -> list[dict]:
    """Per seed, the units of the student's NDCG gain over its teacher (``ndcg``: student - teacher)."""
    out = []
    for s in run["seeds"]:
        student, teacher = unit_values(s["eval"][STUDENT], "ndcg"), unit_values(s["eval"][TEACHER], "ndcg")
        keys = [k for k in student if k in teacher]
        out.append({"image_id": [i for i, _ in keys], "round": [t for _, t in keys],
                    "ndcg": [student[k] - teacher[k] for k in keys]})  # fmt: skip
    return out


def _regime(run: Mapping, other: Mapping | str, settings: dict) -> Row:
    claim = CLAIMS["t3.3/low-data"]
    if isinstance(other, str):
        return missing(claim, other)
    here, there = run["config"]["gold_fraction"], other["config"]["gold_fraction"]
    if here == there:
        return missing(claim, f"the regime run has the same gold_fraction ({here:g}); it needs another")
    if _copy(run) != _copy(other):
        return missing(
            claim, "the regime run's decoders copy where this run's do not, or the other way (dialog.copy)"
        )
    for name, r in (("this run", run), ("the regime run", other)):
        if any(m not in s["eval"] for s in r["seeds"] for m in (STUDENT, TEACHER)):
            return missing(claim, f"{name} has no {STUDENT} or no {TEACHER}")
    low, high = (run, other) if here < there else (other, run)
    fl, fh = low["config"]["gold_fraction"], high["config"]["gold_fraction"]
    claim = Claim(claim.id, claim.text, claim.reference, f"gain, {fl:.0%} gold", f"gain, {fh:.0%} gold",
                  claim.metric)  # fmt: skip
    return evaluate(claim, *_paired_seeds(_gains(low), _gains(high), "ndcg"), **settings)


def _ablation(key: str, run: Mapping, other: Mapping | str, settings: dict) -> Row:
    claim = CLAIMS[f"t3.2/{key}"]
    switch, label, _, override = ABLATIONS[key]
    if isinstance(other, str):
        return missing(claim, other)
    here, there = run["config"], other["config"]
    if not here[switch]:
        return missing(claim, f"this run has {switch}=false: it is itself the {key} arm")
    if there[switch]:
        return missing(claim, f"the {key} run has {switch}=true; it must turn {label} off ({override})")
    shared = [k for k in ("ppl", "mcr", "iir", "gold_fraction", "seed") if k != switch]
    differ = [k for k in shared if here[k] != there[k]] + (
        ["dialog.copy"] if _copy(run) != _copy(other) else []
    )
    if differ:
        return missing(claim, f"the {key} run differs in {', '.join(differ)} as well as {switch}")
    theirs = [s["eval"].get(STUDENT) for s in other["seeds"]]
    if STUDENT not in run["seeds"][0]["eval"] or None in theirs:
        return missing(claim, f"{STUDENT} missing in this run or the {key} run")
    ours = [s["eval"][STUDENT] for s in run["seeds"]]
    return evaluate(claim, *_paired_seeds(ours, theirs, "ndcg"), **settings)


def _copy(run: Mapping) -> bool:
    """Whether the run's decoders copy from their context (``dialog.copy``; runs from before it did not)."""
    return bool(run["config"].get("copy", False))


def _fgsm(run: Mapping, epsilon: float, settings: dict) -> Row:
    claim = CLAIMS["fig3.3/fgsm"]
    robust = [s.get("robustness") for s in run["seeds"]]
    if any(r is None for r in robust):
        return missing(claim, "the robustness stage did not run (robustness=false)")
    if f"fgsm_{epsilon:g}" not in robust[0].get(TEACHER, {}):
        return missing(claim, f"no FGSM attack at eps {epsilon:g} (epsilons={run['config'].get('epsilons')})")
    last = f"student-iter{run['config']['iterations']}"
    if any(last not in r for r in robust):
        return missing(claim, f"{last} has no robustness results")
    claim = Claim(claim.id, claim.text, f"{claim.reference}; here eps {epsilon:g}", last, claim.arm_b,
                  f"NDCG drop at eps {epsilon:g}", direction=-1)  # fmt: skip
    pairs = [paired(drops(r[last], epsilon), drops(r[TEACHER], epsilon), "drop") for r in robust]
    return evaluate(claim, *_arms(pairs), **settings)


def _outcomes(right: int, wrong: int) -> np.ndarray:
    return np.r_[np.ones(int(right)), np.zeros(int(wrong))]


def _judge(seeds: Sequence[Mapping], settings: dict) -> Row:
    """Table 3.5 automated: per judged question, student right (1/0) beside teacher right (1/0)."""
    claim = CLAIMS["t3.5/judge"]
    judged = [s.get("judge") for s in seeds]
    if any(j is None or not j.get("judged") for j in judged):
        return missing(claim, "no answer judged against a scene graph (real VisDial, or no judge stage)")
    pairs = []
    for j in judged:  # win: student right, teacher wrong; lose: the other way; ties both or neither
        n, win, lose = int(j["judged"]), round(j["win"] * j["judged"]), round(j["lose"] * j["judged"])
        both = int(j["second_right"]) - win
        student = np.r_[np.ones(win), np.zeros(lose), np.ones(both), np.zeros(n - win - lose - both)]
        teacher = np.r_[np.zeros(win), np.ones(lose), np.ones(both), np.zeros(n - win - lose - both)]
        pairs.append((student, teacher))
    return evaluate(claim, *_arms(pairs), **settings)


def _ppl_filter(run: Mapping, settings: dict) -> Row:
    """Kept vs dropped silver answers: two different sets of answers, so unpaired; seeds concatenated."""
    claim = CLAIMS["s3.3/ppl-filter"]
    silver = [s.get("silver") for s in run["seeds"]]
    if any(x is None for x in silver):
        return missing(claim, "no silver answer judged against a scene graph (real VisDial?)")
    if not run["config"]["ppl"]:
        return missing(claim, "ppl=false: the filter keeps every answer")
    kept = np.concatenate([_outcomes(x["kept_right"], x["kept_judged"] - x["kept_right"]) for x in silver])
    dropped = [_outcomes(x["dropped_right"], x["dropped_judged"] - x["dropped_right"]) for x in silver]
    dropped = np.concatenate(dropped)
    if kept.size == 0 or dropped.size == 0:
        side = "kept" if kept.size == 0 else "dropped"
        return missing(claim, f"the filter {side} none of the judged answers (tau={run['config']['tau']:g})")
    finding = compare_unpaired(kept, dropped, claim.direction, **settings)
    return Row(claim, finding, float(kept.mean()), float(dropped.mean()), UNPAIRED)


def _baseline(model: str, name: str, label: str, metric: str, units: list, baselines, settings: dict) -> Row:
    id, text = f"baseline/{model}/{name}/{metric}", METRICS[metric]
    if not baselines or name not in baselines:
        reason = f"the {name} baseline was not scored"
        return baseline_margin(id, model, label, text, None, None, reason=reason)
    a, b = _paired_seeds(units, [baselines[name]] * len(units), metric)
    return baseline_margin(id, model, label, text, a, b, **settings)


def image_margin(teacher: Sequence[Mapping], other: Sequence[Mapping | None], **settings: Any) -> Row:
    """What the image adds: the teacher's NDCG on each val round with its own image's regions against
    the same teacher with another val image's (per seed; ``other`` None where a run did not score it)."""
    id, label = f"baseline/{TEACHER}/other-image/ndcg", "teacher-on-another-image"
    if any(o is None for o in other):
        reason = "the teacher was not scored on other images' regions (a run from before the row)"
        return baseline_margin(id, TEACHER, label, METRICS["ndcg"], None, None, reason=reason)
    a, b = _paired_seeds(teacher, other, "ndcg")
    return baseline_margin(id, TEACHER, label, METRICS["ndcg"], a, b, **settings)


def teacher_margin(teacher: Mapping, prior: Mapping, **settings: Any) -> Row:
    """The offline check before silver generation: the teacher's NDCG margin over the answer prior."""
    a, b = paired(teacher, prior, "ndcg")
    return baseline_margin(f"baseline/{TEACHER}/prior/ndcg", TEACHER, BASELINES["prior"],
                           METRICS["ndcg"], a, b, **settings)  # fmt: skip
