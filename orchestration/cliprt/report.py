"""What the CLIP-RT ablation shows: success per task, one bar per variant (Fig. 5.26), and a table.

Tasks are ordered by their average episode length (the teleoperated demonstrations' steps, shortest
first), as in the figure; the table adds the Common and Novel averages, the held-out top-1 step
accuracy of the offline check and the control rate. The claims, with their intervals and the margins
over the reference baselines, are the findings' (orchestration/cliprt/findings.py).
"""

from __future__ import annotations

from collections.abc import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ela.models.stats import wilson_interval  # noqa: E402
from ela.orchestration.cliprt.config import LABELS  # noqa: E402
from ela.sim.tasks import TASKS  # noqa: E402

__all__ = [
    "LABELS",
    "log_report",
    "success_chart",
    "success_interval",
    "success_of",
    "summary_table",
    "task_order",
]


def task_order(tasks: list[str], lengths: dict[str, float]) -> list[str]:
    """``tasks`` sorted by average episode length (steps; a task without one by its step limit)."""
    return sorted(tasks, key=lambda t: (lengths.get(t, float(TASKS[t].max_steps)), t))


def success_of(metrics: dict, task: str) -> float:
    """The success rate of ``task`` in a variant's metrics (NaN when it was not evaluated)."""
    return float(metrics.get(f"success/{TASKS[task].family}/{task}", np.nan))


def success_interval(metrics: dict, task: str) -> tuple[float, float]:
    """The 95% Wilson interval (low, high) of ``task``'s success rate from its trial count
    (``trials/<task>``); (NaN, NaN) without one."""
    rate, n = success_of(metrics, task), metrics.get(f"trials/{task}", 0)
    if not n or np.isnan(rate):
        return float("nan"), float("nan")
    interval = wilson_interval(int(round(rate * n)), int(n))
    return interval.low, interval.high


def success_chart(results: dict[str, dict], tasks: list[str]):
    """A matplotlib figure: success rate (%) per task (x, in the given order), one bar per variant,
    with its 95% interval over the task's trials as an error bar."""
    names = list(results)
    width = 0.8 / max(1, len(names))
    x = np.arange(len(tasks))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(tasks) + 2), 3.8))
    for k, name in enumerate(names):
        values = np.array([100 * success_of(results[name], t) for t in tasks])
        low, high = np.array([success_interval(results[name], t) for t in tasks]).T.reshape(2, -1) * 100
        errors = np.nan_to_num(np.stack([values - low, high - values]), nan=0.0)
        ax.bar(x + (k - (len(names) - 1) / 2) * width, values, width, label=LABELS.get(name, name),
               yerr=errors, error_kw={"elinewidth": 0.6, "capsize": 1.5, "alpha": 0.7})  # fmt: skip
    ax.set_xticks(x, [f"{t}\n({TASKS[t].family})" for t in tasks], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8, ncol=min(5, len(names)))
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("CLIP-RT ablation: success per task, 95% intervals (tasks by average episode length)")
    fig.tight_layout()
    return fig


def summary_table(results: dict[str, dict], tasks: list[str]) -> str:
    """A plain-text table: one row per variant, success (%) per task, Common, Novel, held-out top-1
    step accuracy (%, "-" without an offline check), control Hz."""
    head = ["variant", *tasks, "common", "novel", "held-out", "Hz"]
    rows = []
    for name, m in results.items():
        cells = [f"{100 * success_of(m, t):.0f}" for t in tasks]
        for key in ("success/common", "success/novel", "heldout/accuracy"):
            cells.append(f"{100 * m[key]:.1f}" if key in m else "-")
        rows.append([LABELS.get(name, name), *cells, f"{m.get('control_hz', 0.0):.1f}"])
    widths = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]

    def line(cells: list) -> str:
        return "  ".join(
            str(c).rjust(w) if i else str(c).ljust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    return "\n".join([line(head), line(["-" * w for w in widths]), *map(line, rows)])


def log_report(tracker, results: dict[str, dict], tasks: list[str], say: Callable[[str], None]) -> str:
    """Log the chart (report/success.png) and the table (report/table.txt) to the tracker's current
    run and print the table; returns the table."""
    table = summary_table(results, tasks)
    fig = success_chart(results, tasks)
    tracker.log_figure(fig, "report/success.png")
    plt.close(fig)
    tracker.log_text(table + "\n", "report/table.txt")
    say("success per task (%), tasks by average episode length:\n" + table)
    return table
