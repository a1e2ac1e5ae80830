"""The findings report every job ends with (DESIGN.md principle 8): one row per directional claim of
the paper's chapter, and one per reference baseline, each with its effect, 95% interval, p and verdict.

- ``Claim``: what the paper says, as data: an id, the claim in words, the paper's table or figure and
  its numbers, the two arms (A, B), the metric, the direction (+1: A > B) and the paired test.
- ``evaluate(claim, a, b)``: the claim measured on the arms' per-unit values (one array per arm, or
  one array per training seed, pooled), as a ``Row``; an arm given as ``None`` makes a ``missing`` row
  that says why, so every claim keeps its row in every preset.
- ``baseline_margin(...)``: a learned model's margin over a reference baseline (a text-only answer
  prior, a random candidate, the majority action), as a ``Row`` of kind ``baseline``.
- ``FindingsReport``: the rows; ``write`` puts ``report/findings.json`` and ``report/findings.md`` in
  the run directory, ``log`` sends both to MLflow with ``finding/<id>/...`` metrics, ``text`` is the
  table the job's log ends with.

The statistics are ``models/stats.py``'s: ``compare`` for one seed, ``compare_seeds`` for several.
"""

from __future__ import annotations

import io
import json
import os
import posixpath
import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from ela.models.stats import CONFIDENCE, TESTS, VERDICTS, Finding, compare, compare_seeds
from ela.platform.store import RunStore, atomic_file
from ela.platform.tracking import Tracker

JSON_NAME = "report/findings.json"  # in the run directory and among the parent run's artifacts
MD_NAME = "report/findings.md"
MISSING = "missing"  # the verdict of a row whose arm was not run
KINDS = ("claim", "baseline")  # a claim of the chapter, or a model's margin over a reference baseline
VERDICT_CODES = {"reproduced": 1, "inconclusive": 0, "contradicted": -1}  # finding/<id>/verdict in MLflow
SEED_BOOTSTRAP = "seed-bootstrap"  # the test of a row pooled over seeds (compare_seeds' bootstrap p)
# One or more plain components joined by "/": always inside MLflow's metric-name characters
# ([/\w.\- :]) and never normalized into another name ("..", "//", a leading "/").
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*(/[A-Za-z0-9][A-Za-z0-9_.-]*)*$")
_MAX_ID = 200  # MLflow keys hold 250 characters; "finding/<id>/verdict" must fit


@dataclass(frozen=True)
class Claim:
    """One directional claim of the paper, tested on two paired arms."""

    id: str  # short key, e.g. "t3.2/ndcg": the row's name and its MLflow metrics' (finding/<id>/...)
    text: str  # the claim in words: "the student (iteration 1) beats the teacher on NDCG"
    reference: str  # the paper's table or figure and its numbers: "Table 3.2: NDCG 56.9 vs 55.4"
    arm_a: str  # the arm the claim is about, e.g. "student-1"
    arm_b: str  # the arm it is compared with, e.g. "teacher"
    metric: str  # the per-unit metric, in its unit: "NDCG (0-1, per round)"
    direction: int = 1  # +1: the claim says A > B; -1: A < B (fewer questions, a smaller drop)
    test: str = "permutation"  # "permutation" for continuous scores, "mcnemar" for paired 1/0 outcomes
    kind: str = "claim"  # "claim", or "baseline" for a model's margin over a reference baseline

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not _ID.match(self.id) or len(self.id) > _MAX_ID:
            raise ValueError(
                f"claim id {self.id!r}: expected at most {_MAX_ID} characters of plain names joined by '/' "
                "(letters, digits, '_', '.', '-'; each name starting with a letter or digit)"
            )
        for key in ("text", "reference", "arm_a", "arm_b", "metric"):
            if not isinstance(getattr(self, key), str) or not getattr(self, key).strip():
                raise ValueError(
                    f"claim {self.id!r}: {key} must be a non-empty string, got {getattr(self, key)!r}"
                )
        if self.direction not in (1, -1):
            raise ValueError(
                f"claim {self.id!r}: direction must be +1 (A > B) or -1 (A < B), got {self.direction!r}"
            )
        if self.test not in TESTS:
            raise ValueError(f"claim {self.id!r}: test must be one of {TESTS}, got {self.test!r}")
        if self.kind not in KINDS:
            raise ValueError(f"claim {self.id!r}: kind must be one of {KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class Row:
    """A claim and what was measured: a ``Finding``, or nothing and the reason (a missing arm)."""

    claim: Claim
    finding: Finding | None  # None: the row is missing
    mean_a: float | None = None  # arm A's mean (over seeds of each seed's mean), in the metric's unit
    mean_b: float | None = None  # arm B's mean
    test: str = ""  # the p-value's test: the claim's, or SEED_BOOTSTRAP when seeds were pooled
    reason: str = ""  # why the row is missing

    @property
    def verdict(self) -> str:
        """``reproduced``, ``contradicted``, ``inconclusive`` or ``missing``."""
        return MISSING if self.finding is None else self.finding.verdict

    def to_dict(self) -> dict[str, Any]:
        """The row as plain JSON values: the claim's fields, then n, means, effect, interval, p, verdict
        (the numbers ``None`` on a missing row)."""
        c, f = self.claim, self.finding
        out: dict[str, Any] = {
            "id": c.id, "kind": c.kind, "claim": c.text, "reference": c.reference, "arm_a": c.arm_a,
            "arm_b": c.arm_b, "metric": c.metric, "direction": c.direction, "test": self.test or c.test,
        }  # fmt: skip
        numbers = {"n": None, "seeds": None, "mean_a": self.mean_a, "mean_b": self.mean_b, "effect": None,
                   "low": None, "high": None, "confidence": None, "p_value": None}  # fmt: skip
        if f is not None:
            numbers.update({k: v for k, v in f.to_dict().items() if k in numbers})
        return {**out, **numbers, "verdict": self.verdict, "reason": self.reason}


# ------------------------------------------------------------------------------- evaluating a claim


def missing(claim: Claim, reason: str) -> Row:
    """The row of a claim that could not be measured (an arm not run in this preset), saying why."""
    if not reason.strip():
        raise ValueError(f"claim {claim.id!r}: a missing row needs a reason")
    return Row(claim, None, reason=reason)


def _per_seed(values: Any) -> list[Any] | None:
    """``values`` as one array per seed when it is a sequence of arrays or a 2-D array, else None."""
    if isinstance(values, list | tuple) and values and all(np.ndim(v) >= 1 for v in values):
        return list(values)
    if not isinstance(values, list | tuple) and np.ndim(values) == 2:
        return list(values)
    return None


def _array(values: Any) -> np.ndarray:
    """A float64 numpy array of per-unit values (a torch tensor on any device too)."""
    if hasattr(values, "detach"):  # torch.Tensor, without importing torch here
        values = values.detach().cpu().numpy()
    return np.asarray(values, dtype=np.float64)


def _check_binary(seeds: list[Any], arm: str) -> None:
    for s, values in enumerate(seeds):
        array = _array(values)
        if not np.all((array == 0) | (array == 1)):
            raise ValueError(
                f"{arm} seed {s}: mcnemar needs 1/0 outcomes, got {array[(array != 0) & (array != 1)][0]}"
            )


def evaluate(
    claim: Claim,
    a: Any | None,
    b: Any | None,
    *,
    reason: str = "",
    confidence: float = CONFIDENCE,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Row:
    """The claim measured on two paired arms.

    Args:
        claim: what is tested (its direction and test are used).
        a, b: arm A's and arm B's per-unit values (element i of both on evaluation unit i): each one
            ``[n]`` array (numpy, list, tensor), or one ``[n_s]`` array per training seed (a list of
            arrays or an ``[S, n]`` array; seed s of both arms on the same units). ``None``: the arm
            was not run, and the row is ``missing``.
        reason: why an arm is ``None`` (default: which arm was not run).
        confidence, n_resamples, seed: the interval's level and the resampling's settings.

    Returns:
        A ``Row``: one seed goes through ``compare`` (paired BCa interval, the claim's test for p),
        several through ``compare_seeds`` (two-level bootstrap, its bootstrap p).

    Raises:
        ValueError naming the claim: unpaired lengths, empty or non-finite values, non-binary values
        for a McNemar claim, or one arm per seed and the other not.
    """
    if a is None or b is None:
        absent = " and ".join(repr(arm) for arm, v in ((claim.arm_a, a), (claim.arm_b, b)) if v is None)
        return missing(claim, reason or f"{absent} not run")
    try:
        seeds_a, seeds_b = _per_seed(a), _per_seed(b)
        if (seeds_a is None) != (seeds_b is None):
            shape = ["one array", "one array per seed"]
            raise ValueError(f"a is {shape[seeds_a is not None]} but b is {shape[seeds_b is not None]}")
        seeds_a, seeds_b = seeds_a or [a], seeds_b or [b]
        if claim.test == "mcnemar":
            _check_binary(seeds_a, "a")
            _check_binary(seeds_b, "b")
        settings = {"confidence": confidence, "n_resamples": n_resamples, "seed": seed}
        test = claim.test if len(seeds_a) == len(seeds_b) == 1 else SEED_BOOTSTRAP
        if test == SEED_BOOTSTRAP:
            finding = compare_seeds(seeds_a, seeds_b, claim.direction, **settings)
        else:
            finding = compare(seeds_a[0], seeds_b[0], claim.direction, test=claim.test, **settings)
    except ValueError as e:
        where = f"claim {claim.id!r} (a = {claim.arm_a!r}, b = {claim.arm_b!r}, metric {claim.metric!r})"
        raise ValueError(f"{where}: {e}") from None
    means = [float(np.mean([np.mean(_array(v)) for v in arm])) for arm in (seeds_a, seeds_b)]
    return Row(claim, finding, means[0], means[1], test)


def baseline_claim(
    id: str,
    model: str,
    baseline: str,
    metric: str,
    *,
    reference: str = "reference baseline (DESIGN.md principle 8)",
    direction: int = 1,
    test: str = "permutation",
) -> Claim:
    """The claim that ``model`` beats the reference ``baseline`` on ``metric`` (direction +1: higher is
    better; -1: lower is better), as a ``Claim`` of kind ``baseline``."""
    better = "higher" if direction == 1 else "lower"
    text = f"{model} beats the {baseline} baseline on {metric} ({better} is better)"
    return Claim(id, text, reference, model, baseline, metric, direction, test, kind="baseline")


def baseline_margin(
    id: str,
    model: str,
    baseline: str,
    metric: str,
    model_values: Any | None,
    baseline_values: Any | None,
    *,
    reference: str = "reference baseline (DESIGN.md principle 8)",
    direction: int = 1,
    test: str = "permutation",
    **settings: Any,
) -> Row:
    """A learned model's margin over a reference baseline (e.g. the text-only answer prior, a random
    candidate, the majority action) on the same units, with its paired interval.

    Args:
        id, model, baseline, metric, reference, direction, test: as in ``baseline_claim``.
        model_values, baseline_values: the per-unit values, as ``a`` and ``b`` of ``evaluate``.
        settings: ``reason``, ``confidence``, ``n_resamples``, ``seed`` of ``evaluate``.

    Returns:
        The ``Row`` (kind ``baseline``): effect = model - baseline, in the metric's unit.
    """
    claim = baseline_claim(id, model, baseline, metric, reference=reference, direction=direction, test=test)
    return evaluate(claim, model_values, baseline_values, **settings)


# ------------------------------------------------------------------------------- the report


def _decimals(row: Row) -> int:
    """Decimals that show two significant digits of the interval's half-width (3 when it is 0)."""
    f = row.finding
    half = 0.0 if f is None else (f.high - f.low) / 2
    return 3 if half <= 0 else int(np.clip(1 - np.floor(np.log10(half)), 0, 6))


def _num(row: Row, x: float | None) -> str:
    return "—" if x is None else f"{x:.{_decimals(row)}f}"


def _effect(row: Row) -> str:
    f, d = row.finding, _decimals(row)
    return "—" if f is None else f"{f.effect:+.{d}f} [{f.low:+.{d}f}, {f.high:+.{d}f}]"


def _p(row: Row) -> str:
    return "—" if row.finding is None else f"{row.finding.p_value:.3g}"


def _n(row: Row) -> str:
    f = row.finding
    return "—" if f is None else f"{f.n}" + (f" ({f.seeds} seeds)" if f.seeds > 1 else "")


def _verdict(row: Row) -> str:
    return f"{MISSING}: {row.reason}" if row.finding is None else row.verdict


def _md(cell: str) -> str:
    return cell.replace("|", "\\|").replace("\n", " ")


class FindingsReport:
    """The findings of one job: rows in the order added, claims of the chapter and baseline margins."""

    def __init__(self, job: str, rows: Iterable[Row] = ()) -> None:
        self.job = job  # the job's name ("gst", "prograsp", "cliprt"), in titles
        self.rows: list[Row] = []
        for row in rows:
            self.add(row)

    def add(self, row: Row) -> Row:
        """Append ``row``; ValueError if a row with its claim id is already there."""
        if any(r.claim.id == row.claim.id for r in self.rows):
            raise ValueError(
                f"findings of {self.job!r}: a row with claim id {row.claim.id!r} is already there"
            )
        self.rows.append(row)
        return row

    def evaluate(self, claim: Claim, a: Any | None, b: Any | None, **settings: Any) -> Row:
        """``add(evaluate(claim, a, b, **settings))``."""
        return self.add(evaluate(claim, a, b, **settings))

    def counts(self) -> dict[str, int]:
        """How many rows have each verdict (``missing`` included), zeros kept."""
        found = Counter(r.verdict for r in self.rows)
        return {v: found[v] for v in (*VERDICTS, MISSING)}

    def to_dict(self) -> dict[str, Any]:
        """``{"job", "confidence", "counts", "rows"}``: what ``findings.json`` holds."""
        return {"job": self.job, "confidence": CONFIDENCE, "counts": self.counts(),
                "rows": [r.to_dict() for r in self.rows]}  # fmt: skip

    def to_json(self) -> str:
        """``to_dict()`` as the text of ``findings.json``."""
        return json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"

    def markdown(self) -> str:
        """``findings.md``: a table of the chapter's claims, then one of the reference baselines."""
        lines = [
            f"# Findings: {self.job}",
            "",
            f"Effect = mean(A - B) over paired evaluation units, with its {CONFIDENCE:.0%} interval (paired "
            "BCa bootstrap; over several seeds, the two-level bootstrap) and the two-sided p of no "
            "difference. `reproduced`: the interval excludes 0 in the paper's direction and p <= "
            f"{1 - CONFIDENCE:.2f}; `contradicted`: both say the other way; `inconclusive`: otherwise.",
        ]
        header = ["id", "claim", "paper", "A", "B", "metric", "n", "mean A", "mean B",
                  "A - B [95% CI]", "p", "test", "verdict"]  # fmt: skip
        for kind, title in (("claim", "Claims of the chapter"), ("baseline", "Reference baselines")):
            rows = [r for r in self.rows if r.claim.kind == kind]
            if not rows:
                continue
            lines += ["", f"## {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            for r in rows:
                c = r.claim
                cells = [f"`{c.id}`", c.text, c.reference, c.arm_a, c.arm_b, c.metric, _n(r)]
                cells += [_num(r, r.mean_a), _num(r, r.mean_b), _effect(r), _p(r), r.test or c.test]
                cells.append(f"**{_verdict(r)}**")
                lines.append("| " + " | ".join(_md(x) for x in cells) + " |")
        return "\n".join(lines) + "\n"

    def table(self) -> Table:
        """The rich table the job's log ends with (claims, then a section of baseline margins)."""
        table = Table(title=f"findings: {self.job} ({CONFIDENCE:.0%} intervals over paired units)")
        for name in ("id", "claim", "A vs B", "metric", "n", "A - B [95% CI]", "p", "verdict"):
            number = name in ("n", "A - B [95% CI]", "p")
            table.add_column(name, justify="right" if number else "left", no_wrap=number or name == "id")
        for i, kind in enumerate(KINDS):
            rows = [r for r in self.rows if r.claim.kind == kind]
            if i and rows and len(table.rows):
                table.add_section()
            for r in rows:
                c = r.claim
                table.add_row(c.id, c.text, f"{c.arm_a} vs {c.arm_b}", c.metric, _n(r), _effect(r), _p(r),
                              _verdict(r))  # fmt: skip
        return table

    def text(self, width: int = 140) -> str:
        """``table()`` rendered as plain text (no colour codes), ``width`` characters wide."""
        console = Console(file=io.StringIO(), record=True, width=width, color_system=None)
        console.print(self.table())
        return console.export_text()

    def metrics(self) -> dict[str, float]:
        """The MLflow metrics: ``finding/<id>/{effect,low,high,p,verdict}`` per measured row (verdict
        coded by ``VERDICT_CODES``; a missing row has none) and ``findings/<verdict>`` counts."""
        out: dict[str, float] = {}
        for r in self.rows:
            if r.finding is not None:
                f, key = r.finding, f"finding/{r.claim.id}"
                out |= {f"{key}/effect": f.effect, f"{key}/low": f.low, f"{key}/high": f.high,
                        f"{key}/p": f.p_value, f"{key}/verdict": float(VERDICT_CODES[f.verdict])}  # fmt: skip
        return out | {f"findings/{v}": float(k) for v, k in self.counts().items()}

    def write(self, run_dir: RunStore | str | os.PathLike) -> tuple[str, str]:
        """Write ``report/findings.json`` and ``report/findings.md`` under the run directory (a
        ``RunStore`` or its path), each atomically; returns the two paths."""
        root = run_dir.root if isinstance(run_dir, RunStore) else os.fspath(run_dir)
        paths = []
        for name, text in ((JSON_NAME, self.to_json()), (MD_NAME, self.markdown())):
            path = posixpath.join(root, name)
            with atomic_file(path) as f:
                f.write(text.encode())
            paths.append(path)
        return paths[0], paths[1]

    def log(self, tracker: Tracker) -> None:
        """Log both files as artifacts (``report/findings.json``, ``report/findings.md``) and
        ``metrics()`` to the tracker's current run (the parent run when called from a job's report)."""
        tracker.log_text(self.to_json(), JSON_NAME)
        tracker.log_text(self.markdown(), MD_NAME)
        tracker.log_metrics(self.metrics())

    def save(self, run_dir: RunStore | str | os.PathLike, tracker: Tracker) -> str:
        """``write`` and ``log``; returns ``text()`` for the job's log to end with."""
        self.write(run_dir)
        self.log(tracker)
        return self.text()
