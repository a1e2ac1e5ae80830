"""What the PROGrasp evaluation shows: Table 4.1 (Acc@0.5/0.9 per method and split), Table 4.4
(questions until IoU > 0.5) and Fig. 4.5 (Acc@0.9 on val over λ and T, with the upper bound per T),
all computed from the per-record rows of ``workers/prograsp/evaluator.py``; Table 4.5 (online
object discovery / grasp success) from ``workers/prograsp_online.summarize``."""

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

# method -> λ of line 7 (None: not a pragmatic-inference method)
PRAGMATIC = {"PROGrasp": None, "LiteralGrasp": 0.0, "A-int-only": 1.0}  # PROGrasp's λ is configured
METHODS = ("Random", "SilentGrasp", "GDH", "A-int-only", "LiteralGrasp", "PROGrasp", "Upper bound")
EFFICIENCY = ("Random", "A-int-only", "LiteralGrasp", "PROGrasp")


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
    if method == "Random":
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


def questions_needed(rows: Sequence[dict], method: str, T: int, lam: float) -> float:
    """Table 4.4: the mean number of rounds until r̂ has IoU > 0.5 with the target, at most ``T``
    (the dialog ends as soon as it does; a dialog that never gets there counts T)."""
    counts = []
    for row in rows:
        n = T
        for t in range(1, T + 1):
            if float(iou(predicted(row, method, t, lam), row["target"])) > 0.5:
                n = t
                break
        counts.append(n)
    return float(np.mean(counts))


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


def metric_name(key: str) -> str:
    """An MLflow-legal metric name (``acc@0.5`` → ``acc_at_0.5``)."""
    return key.replace("@", "_at_")


ONLINE_GROUPS = (("ambiguous", "Ambiguous"), ("non_ambiguous", "Non-Ambiguous"), (None, "Total"))


def online_metrics(summary: dict) -> dict[str, float]:
    """One method's Table 4.5 figures (``prograsp_online.summarize``) as flat metrics: ``discovery``,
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
