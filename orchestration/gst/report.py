"""What the GST job shows: the teacher-vs-students table, metrics over iterations, and Fig. 3.5-style
samples (a scene beside its gold and its silver dialog)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from ela.orchestration.job import metric_name  # noqa: E402

COLUMNS = [
    ("ndcg", "NDCG↑"),
    ("mrr", "MRR↑"),
    ("r@1", "R@1↑"),
    ("r@5", "R@5↑"),
    ("r@10", "R@10↑"),
    ("mean", "Mean↓"),
]


def format_table(rows: dict[str, dict]) -> Table:
    table = Table(title="GST on the validation split (percent; Mean is a rank)")
    table.add_column("model")
    for _, title in COLUMNS:
        table.add_column(title, justify="right")
    for name, m in rows.items():
        cells = [f"{m[k]:.2f}" if k == "mean" else f"{100 * m[k]:.2f}" if k in m else "-" for k, _ in COLUMNS]
        table.add_row(name, *cells)
    return table


def metrics_figure(rows: dict[str, dict]):
    names = list(rows)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, title in COLUMNS[:5]:
        axes[0].plot(names, [100 * rows[n].get(key, np.nan) for n in names], marker="o", label=title)
    axes[0].set_ylabel("percent")
    axes[0].legend(fontsize=8)
    axes[1].plot(names, [rows[n].get("mean", np.nan) for n in names], marker="o", color="tab:red")
    axes[1].set_ylabel("mean rank (lower is better)")
    for ax in axes:
        ax.tick_params(axis="x", rotation=20)
        ax.grid(alpha=0.3)
    fig.suptitle("teacher and students over GST iterations")
    fig.tight_layout()
    return fig


def log_report(tracker, rows: dict[str, dict], say: Callable[[str], None]) -> None:
    """Print and log the table, and log the plot; say whether the last student beat the teacher."""
    console = Console(record=True, width=110)
    console.print(format_table(rows))
    tracker.log_text(console.export_text(), "report/table.txt")
    fig = metrics_figure(rows)
    tracker.log_figure(fig, "report/metrics.png")
    plt.close(fig)
    last = list(rows)[-1]
    for key, _ in COLUMNS:
        if key in rows[last]:
            tracker.log_metrics({metric_name(f"final_{key}"): rows[last][key]})
    if "ndcg" in rows["teacher"] and "ndcg" in rows[last]:
        delta = 100 * (rows[last]["ndcg"] - rows["teacher"]["ndcg"])
        say(f"{last} vs teacher: NDCG {delta:+.2f} points")


def kind_ndcg(units: Mapping[str, Mapping], kinds: Mapping[tuple[int, int], str]) -> dict[str, dict]:
    """Mean NDCG per question kind: ``units`` name → per-round values (``image_id``, ``round`` 1-based,
    ``ndcg``, as workers/gst/roles.visdial_protocol writes them), ``kinds`` (image_id, round) → the
    round's question kind. → ``{name: {kind: mean}}`` over the annotated rounds, with ``"all"``."""
    out = {}
    for name, u in units.items():
        values: dict[str, list[float]] = {}
        for image_id, t, v in zip(u["image_id"], u["round"], u["ndcg"], strict=True):
            if v is not None:
                values.setdefault(kinds.get((image_id, t), "other"), []).append(v)
                values.setdefault("all", []).append(v)
        out[name] = {kind: float(np.mean(v)) for kind, v in values.items()}
    return out


def log_kinds(tracker, units: Mapping[str, Mapping], kinds: Mapping[tuple[int, int], str]) -> str:
    """report/kinds.txt: NDCG by question kind for the answer prior and every model, the rounds of each
    kind counted: where a model reads the image and the caption, and where it only knows the prior."""
    means = kind_ndcg(units, kinds)
    first = next(iter(units.values()))  # the rounds counted: the annotated ones every model is scored on
    rounds = zip(first["image_id"], first["round"], first["ndcg"], strict=True)
    annotated = [kinds.get((image_id, t), "other") for image_id, t, v in rounds if v is not None]
    counts = Counter(annotated)
    table = Table(title="NDCG by question kind (percent, validation dense rounds)")
    table.add_column("kind")
    table.add_column("rounds", justify="right")
    for name in means:
        table.add_column(name, justify="right")
    order = [kind for kind, _ in counts.most_common()] + ["all"]
    for kind in order:
        cells = [f"{100 * m[kind]:.1f}" if kind in m else "-" for m in means.values()]
        table.add_row(kind, str(len(annotated) if kind == "all" else counts[kind]), *cells)
    console = Console(record=True, width=40 + 14 * len(means))
    console.print(table)
    text = console.export_text()
    tracker.log_text(text, "report/kinds.txt")
    return text


def sample_figure(samples: Sequence[tuple]):
    """``samples``: (image [H, W, 3] or None, gold dialog, silver dialog) → one row per scene."""
    fig, axes = plt.subplots(len(samples), 3, figsize=(14, 3.6 * len(samples)), squeeze=False,
                             gridspec_kw={"width_ratios": [1, 1.6, 1.6]})  # fmt: skip
    for row, (image, gold, silver) in zip(axes, samples, strict=True):
        if image is not None:
            row[0].imshow(image)
        row[0].set_title(f"image {gold['image_id']}", fontsize=9)
        for ax, dialog, title in (
            (row[1], gold, "gold (SimDial)"),
            (row[2], silver, "silver (questioner + teacher)"),
        ):
            lines = [dialog["caption"]] + [f"Q: {r['question']}\nA: {r['answer']}" + (
                f"  (ppl {r['ppl']:.1f})" if "ppl" in r else "") for r in dialog["rounds"][:6]]  # fmt: skip
            ax.text(0, 1, "\n".join(lines), va="top", fontsize=7.5, family="monospace", wrap=True)
            ax.set_title(title, fontsize=9)
        for ax in row:
            ax.axis("off")
    fig.tight_layout()
    return fig


def log_robustness(tracker, results: dict[str, dict], epsilons, rates, say: Callable[[str], None]) -> None:
    """Fig. 3.3 (NDCG under FGSM by ε) and Table 3.4 (history attacks) for every model."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for name, r in results.items():
        axes[0].plot([0.0, *epsilons], [100 * r["clean"], *(100 * r[f"fgsm_{e:g}"] for e in epsilons)],
                     marker="o", label=name)  # fmt: skip
        means = [100 * r[f"tokens_{p:g}"] for p in rates]
        stds = [100 * r[f"tokens_{p:g}_std"] for p in rates]
        axes[1].errorbar([100 * p for p in rates], means, yerr=stds, marker="o", capsize=3, label=name)
    axes[0].set(xlabel="FGSM ε", ylabel="NDCG (%)", title="visual attack (eq. 3.4)")
    axes[1].set(xlabel="masked history tokens (%)", ylabel="NDCG (%)", title="random token attack")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    tracker.log_figure(fig, "report/robustness.png")
    plt.close(fig)
    table = Table(title="robustness (NDCG %, validation dense rounds)")
    cols = ["clean", *(f"fgsm_{e:g}" for e in epsilons), "coreference", *(f"tokens_{p:g}" for p in rates)]
    table.add_column("model")
    for col in cols:
        table.add_column(col.replace("tokens_", "mask ").replace("fgsm_", "ε="), justify="right")
    for name, r in results.items():
        table.add_row(name, *(f"{100 * r[c]:.2f}" for c in cols))
    console = Console(record=True, width=140)
    console.print(table)
    tracker.log_text(console.export_text(), "report/robustness.txt")
    say("robustness table logged")
