"""What the PROGrasp evaluation shows: Table 4.1 (Acc@0.5/0.9 per method and split), Table 4.4
(questions until IoU > 0.5) and Fig. 4.5 (Acc@0.9 on val over λ and T, with the upper bound per T),
all computed from the per-record rows of ``workers/prograsp/evaluator.py``; Table 4.5 (online
object discovery / grasp success) from ``workers/prograsp/online.summarize``.

``record_outcomes`` and ``online_outcomes`` are the same results per evaluation unit (a record, an
online scene), every method's list in the same unit order, so that two methods pair on the same
units in the findings (orchestration/prograsp/findings.py)."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rich.table import Table  # noqa: E402

from ela.models.metrics import accuracy_at_iou, iou  # noqa: E402
from ela.models.prograsp.pragmatic import pragmatic_scores  # noqa: E402
from ela.sim.prograsp.sim_user import answer_kind  # noqa: E402
from ela.workers.prograsp.online import METHODS as ONLINE_METHODS  # noqa: E402

# method -> λ of line 7 (None: not a pragmatic-inference method)
PRAGMATIC = {"PROGrasp": None, "LiteralGrasp": 0.0, "A-int-only": 1.0}  # PROGrasp's λ is configured
# the reference baselines first: a random box of the image, a random candidate of R (Table 4.4's Random)
METHODS = ("Random proposal", "Random candidate", "SilentGrasp", "GDH", "A-int-only", "LiteralGrasp",
           "PROGrasp", "Upper bound")  # fmt: skip
EFFICIENCY = ("Random candidate", "A-int-only", "LiteralGrasp", "PROGrasp")
ONLINE_NAMES = dict(zip(ONLINE_METHODS, ("SilentGrasp", "LiteralGrasp", "PROGrasp", "Random proposal"),
                        strict=True))  # fmt: skip


def chosen_box(rnd: dict, lam: float) -> list[float]:
    """r̂ of one traced round under λ (Algorithm 1, line 7)."""
    scores = pragmatic_scores(rnd["log_p_answer"], rnd["log_p_region"], lam)
    return rnd["candidates"][int(np.argmax(scores))]


def predicted(row: dict, method: str, T: int, lam: float) -> list[float] | None:
    """The box ``method`` hands to grasping after ``T`` rounds (None: not defined for this record)."""
    rnd = row["rounds"][min(T, len(row["rounds"])) - 1]
    if method == "SilentGrasp":
        return row["silent"]
    if method == "GDH":
        return row["gdh"]
    if method == "Random proposal":  # absent from rows written before the baseline existed
        return row.get("random_proposal")
    if method == "Random candidate":
        return rnd["candidates"][rnd["random"]]
    if method == "Upper bound":  # the best candidate in the accumulated set R
        return rnd["candidates"][int(np.argmax(np.asarray(iou(rnd["candidates"], row["target"])).ravel()))]
    return chosen_box(rnd, lam if PRAGMATIC[method] is None else PRAGMATIC[method])


def accuracy(rows: Sequence[dict], method: str, T: int, lam: float) -> dict[str, float] | None:
    """``{"acc@0.5", "acc@0.9", "n"}`` of ``method`` (fractions 0..1), None when it has no records."""
    pairs = [(p, r["target"]) for r in rows if (p := predicted(r, method, T, lam)) is not None]
    if not pairs:
        return None
    pred, gt = np.asarray([p for p, _ in pairs]), np.asarray([g for _, g in pairs])
    return {"acc@0.5": accuracy_at_iou(pred, gt, 0.5), "acc@0.9": accuracy_at_iou(pred, gt, 0.9),
            "n": float(len(pairs))}  # fmt: skip


def questions_until_found(row: dict, method: str, T: int, lam: float) -> int:
    """Table 4.4 on one record: the rounds (1..T) until r̂ has IoU > 0.5 with the target (the dialog
    ends as soon as it does; a dialog that never gets there counts T)."""
    for t in range(1, T + 1):
        if float(iou(predicted(row, method, t, lam), row["target"])) > 0.5:
            return t
    return T


def questions_needed(rows: Sequence[dict], method: str, T: int, lam: float) -> float:
    """Table 4.4: the mean of ``questions_until_found`` over the records."""
    return float(np.mean([questions_until_found(row, method, T, lam) for row in rows]))


def record_outcomes(rows: Sequence[dict], T: int, lam: float) -> dict:
    """Every method's result per record of one split, paired by record.

    Returns:
        ``{"ids": [record id, sorted], "hit": {method: [1/0: IoU > 0.5 with the target]},
        "questions": {method: [questions_until_found]}}`` (questions for the dialog methods of Table
        4.4); element i of every list is record ``ids[i]``. A method without a box on every record
        (GDH on a split without dialogs) is left out.
    """
    rows = sorted(rows, key=lambda r: r["id"])
    ids = [r["id"] for r in rows]
    if len(set(ids)) != len(ids):
        twice = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"record_outcomes: record ids {twice[:5]} appear more than once")
    hit, questions = {}, {}
    for method in METHODS:
        boxes = [predicted(r, method, T, lam) for r in rows]
        if not rows or any(b is None for b in boxes):
            continue
        hit[method] = [int(float(iou(b, r["target"])) > 0.5) for b, r in zip(boxes, rows, strict=True)]
        if method in EFFICIENCY:
            questions[method] = [questions_until_found(r, method, T, lam) for r in rows]
    return {"ids": ids, "hit": hit, "questions": questions}


def online_outcomes(episodes: Sequence[dict]) -> dict:
    """Every online method's result per scene, paired by scene (the episodes of one seed).

    Returns:
        ``{"ids": [scene id, by shard index], "discovered": {method: [1/0]}, "grasp_success": {method:
        [1/0]}}`` under the methods' table names (SilentGrasp, ...); a method missing on a scene is
        left out.
    """
    by_index: dict[int, dict[str, dict]] = {}
    for e in episodes:
        by_index.setdefault(int(e["index"]), {})[e["method"]] = e
    order = sorted(by_index)
    ids = [next(iter(by_index[i].values()))["id"] for i in order]
    out: dict = {"ids": ids, "discovered": {}, "grasp_success": {}}
    for method, name in ONLINE_NAMES.items():
        if not order or any(method not in by_index[i] for i in order):
            continue
        for key in ("discovered", "grasp_success"):
            out[key][name] = [int(bool(by_index[i][method][key])) for i in order]
    return out


def split_results(rows: Sequence[dict], T: int, lam: float) -> dict[str, dict[str, float]]:
    """Every method's accuracies (and, for the dialog methods, questions needed) on one split."""
    out = {}
    for method in METHODS:
        acc = accuracy(rows, method, T, lam)
        if acc is not None:
            out[method] = acc
            if method in EFFICIENCY:
                out[method]["questions"] = questions_needed(rows, method, T, lam)
    return out


ANSWER_KINDS = ("yes", "no", "which")


def answer_shares(rows: Sequence[dict]) -> dict[str, float]:
    """How the simulated user took the robot's questions on one split: the share (0..1) of answers
    that say yes, say no, or ask back which object was meant ("which": the question picked out
    nothing in the scene, so the round told the robot nothing), over every traced round."""
    kinds = [answer_kind(rnd["answer"]) for row in rows for rnd in row["rounds"]]
    return {k: float(np.mean([x == k for x in kinds])) if kinds else 0.0 for k in ANSWER_KINDS}


def answers_table(answers: dict[str, dict[str, float]]) -> Table:
    """The user's answers per split: yes / no / which-one in percent (a high "which" means Q-gen's
    questions do not describe the region they are about)."""
    table = Table(title="How the simulated user took the questions (share of answers)")
    table.add_column("split")
    for kind in ANSWER_KINDS:
        table.add_column("which one?" if kind == "which" else kind, justify="right")
    for split, shares in answers.items():
        table.add_row(split, *[f"{100 * shares[k]:.0f}%" for k in ANSWER_KINDS])
    return table


def sweep(rows: Sequence[dict], lams: Sequence[float], Ts: Sequence[int]) -> dict[str, dict]:
    """Fig. 4.5: ``{"acc": {T: [Acc@0.9 per λ]}, "upper": {T: Acc@0.9 of the upper bound}}``."""
    acc = {T: [accuracy(rows, "PROGrasp", T, lam)["acc@0.9"] for lam in lams] for T in Ts}
    upper = {T: accuracy(rows, "Upper bound", T, 0.0)["acc@0.9"] for T in Ts}
    return {"lams": list(lams), "acc": acc, "upper": upper}


def accuracy_table(results: dict[str, dict[str, dict]], title: str) -> Table:
    """Table 4.1: a row per method, Acc@0.5 / Acc@0.9 in percent per split."""
    splits = list(results)
    table = Table(title=title)
    table.add_column("method")
    for s in splits:
        table.add_column(f"{s} @0.5", justify="right")
        table.add_column(f"{s} @0.9", justify="right")
    for method in METHODS:
        cells = []
        for s in splits:
            m = results[s].get(method)
            cells += [f"{100 * m['acc@0.5']:.0f}%", f"{100 * m['acc@0.9']:.0f}%"] if m else ["-", "-"]
        table.add_row(method, *cells)
    return table


def efficiency_table(results: dict[str, dict[str, dict]], T: int) -> Table:
    """Table 4.4: mean questions until IoU > 0.5 (1..T, lower is better) per method and split."""
    table = Table(title=f"Communicative efficiency: questions until IoU > 0.5 (at most T = {T})")
    table.add_column("method")
    for s in results:
        table.add_column(s, justify="right")
    for method in EFFICIENCY:
        table.add_row(method, *[f"{results[s][method]['questions']:.2f}" if method in results[s] else "-"
                                for s in results])  # fmt: skip
    return table


def sweep_figure(result: dict):
    """Fig. 4.5: Acc@0.9 over λ, one line per T, and each T's upper bound dashed."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for k, (T, accs) in enumerate(result["acc"].items()):
        color = f"C{k}"
        ax.plot(result["lams"], [100 * a for a in accs], marker="o", color=color, label=f"T = {T}")
        ax.axhline(
            100 * result["upper"][T], color=color, linestyle="--", alpha=0.6, label=f"upper bound T = {T}"
        )
    ax.set_xlabel("λ (rationality parameter)")
    ax.set_ylabel("Acc@0.9 on val (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


ONLINE_GROUPS = (("ambiguous", "Ambiguous"), ("non_ambiguous", "Non-Ambiguous"), (None, "Total"))


def online_metrics(summary: dict) -> dict[str, float]:
    """One method's Table 4.5 figures (``workers/prograsp/online.summarize``) as flat metrics: ``discovery``,
    ``grasp_success``, ``questions``, ``episodes`` and the same prefixed ``ambiguous_`` and
    ``non_ambiguous_``."""
    out = {k: float(v) for k, v in summary.items() if not isinstance(v, dict)}
    for group, _ in ONLINE_GROUPS[:2]:
        out.update({f"{group}_{k}": float(v) for k, v in summary[group].items()})
    return out


def online_table(online: dict[str, dict], T: int, lam: float) -> Table:
    """Table 4.5: object discovery / grasp success in percent per method, ambiguous, non-ambiguous
    and all scenes (the episode count in each header)."""
    first = next(iter(online.values()))
    table = Table(title=f"Online grasping (Table 4.5): object discovery / success rate, T = {T}, λ = {lam}")
    table.add_column("method")
    for group, title in ONLINE_GROUPS:
        n = (first[group] if group else first)["episodes"]
        table.add_column(f"{title} ({n})", justify="right")
    for method, summary in online.items():
        cells = []
        for group, _ in ONLINE_GROUPS:
            s = summary[group] if group else summary
            cells.append(
                f"{100 * s['discovery']:.0f} / {100 * s['grasp_success']:.0f}" if s["episodes"] else "-"
            )
        table.add_row(method, *cells)
    return table
