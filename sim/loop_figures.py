"""The loop study's figure: blocks moved per teacher style, with 95 % intervals, and what stopped the rest.

One panel per loop task; a bar per style (and one for all styles together) shows the share of
the blocks of every run the reachability class let run that physics found in the sink, with the
Wilson interval over those blocks. Given the rows of an earlier study (``before``, e.g. the same
command on an older commit), each style gets a second, paler bar, so a change is seen against
what it replaced. A second panel row counts the causes of the blocks not moved.

Rows are read by field name, so the rows of a study just run (:class:`sim.loop_study.LoopRow`)
and those read back from a ``runs.csv`` (dicts of strings) plot alike.
"""

from __future__ import annotations

import textwrap
from collections import Counter
from pathlib import Path
from typing import Any, Iterable

from handloop.sim.study_report import wilson

FIGURE = "blocks_by_style.png"


def _field(row: Any, name: str) -> Any:
    return row[name] if isinstance(row, dict) else getattr(row, name)


def _ran(row: Any) -> bool:
    return str(_field(row, "reachable")) == "True"


def tally(rows: Iterable[Any]) -> dict[tuple[str, str], tuple[int, int]]:
    """(task, style) -> (blocks moved, blocks) over the runs that ran; (task, "all") as well."""
    out: dict[tuple[str, str], list[int]] = {}
    for r in rows:
        if not _ran(r):
            continue
        task, moved, blocks = _field(r, "task"), int(_field(r, "moved") or 0), int(_field(r, "blocks"))
        for key in ((task, _field(r, "style")), (task, "all")):
            k = out.setdefault(key, [0, 0])
            k[0] += moved
            k[1] += blocks
    return {key: (m, n) for key, (m, n) in out.items()}


def causes(rows: Iterable[Any]) -> Counter:
    """(task, cause) -> blocks not moved (or contacts refused) for that cause."""
    return Counter((_field(r, "task"), c) for r in rows if _ran(r) for c in str(_field(r, "causes")).split("; ") if c)


def plot(rows: list[Any], out: Path, before: list[Any] | None = None) -> Path:
    """Write :data:`FIGURE` into ``out`` and return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.ticker import MaxNLocator

    now, then = tally(rows), tally(before or [])
    tasks = list(dict.fromkeys(k[0] for k in now))
    why = causes(rows)
    fig, axes = plt.subplots(2, max(len(tasks), 1), figsize=(5.2 * max(len(tasks), 1), 7.4), squeeze=False)
    for col, task in enumerate(tasks):
        styles = [s for (t, s) in now if t == task and s != "all"] + ["all"]
        ax = axes[0][col]
        y = np.arange(len(styles))
        series = [("before", then, 0.2, "#9db8d9"), ("now", now, -0.2, "#1f5fa8")] if then else [("now", now, 0.0, "#1f5fa8")]
        for label, counts, dy, colour in series:
            for i, s in enumerate(styles):
                if (task, s) not in counts:
                    continue
                k, n = counts[(task, s)]
                lo, hi = wilson(k, n)
                rate = 100.0 * k / n if n else 0.0
                ax.barh(i + dy, rate, height=0.38 if then else 0.6, color=colour,
                        xerr=[[rate - 100 * lo], [100 * hi - rate]], capsize=2, label=label if i == 0 else None)
                ax.text(min(rate, 100) + 1, i + dy, f"{k}/{n}", va="center", fontsize=7)
        ax.set_yticks(y, styles)
        ax.invert_yaxis()
        ax.set_xlim(0, 112)
        ax.set_xlabel("blocks moved (%), 95 % interval")
        ax.set_title(task)
        ax.grid(axis="x", alpha=0.3)
        mine = sorted(((c, k) for (t, c), k in why.items() if t == task), key=lambda x: -x[1])
        ax = axes[1][col]
        if mine:
            ax.barh([textwrap.fill(c, 28) for c, _ in mine], [k for _, k in mine], color="#b5523b")
            ax.invert_yaxis()
            ax.tick_params(axis="y", labelsize=7)
        else:
            ax.text(0.5, 0.5, "every block moved", ha="center", va="center", transform=ax.transAxes)
            ax.set_yticks([])
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("blocks not moved, by cause")
    if then:
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="upper right", fontsize=8, ncol=2)
    fig.tight_layout(rect=(0, 0, 1, 0.97) if then else None)
    path = out / FIGURE
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
