"""A series' outputs: ``runs.csv``, ``summary.md`` (the paper's ✓/✗ table with the cause of each
failure) and ``success_per_configuration.png``."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from handloop.sim.configurations import TASKS
from handloop.sim.series import CAUSES, FIELDS, METHOD_NAMES, SeriesRow, describe
from handloop.sim.study_report import write_csv

_METHOD_ORDER = tuple(METHOD_NAMES.values())


def _lines(rows: list[SeriesRow]) -> list[tuple[str, str]]:
    """The (task, method) lines of the table: tasks by the paper's level, methods as listed."""
    tasks = sorted({r.task for r in rows}, key=lambda t: (TASKS.index(t) if t in TASKS else len(TASKS), t))  # paper's levels
    have = {(r.task, r.method) for r in rows}
    return [(t, m) for t in tasks for m in _METHOD_ORDER if (t, m) in have]


def summary(rows: list[SeriesRow], series: int, header: str = "") -> str:
    """Markdown: success per configuration (✓, or ✗ with a footnote), the configurations, the failures."""
    configs = sorted({r.config for r in rows})
    by = {(r.task, r.method, r.config): r for r in rows}
    out = [header] if header else []
    out += ["| task | method | " + " | ".join(str(c) for c in configs) + " | success |",
            "|---|---|" + "---|" * len(configs) + "---|"]
    notes: list[str] = []
    for task, method in _lines(rows):
        cells = []
        for c in configs:
            r = by.get((task, method, c))
            if r is None:
                cells.append(" ")
            elif r.success:
                cells.append("✓")
            else:
                notes.append(f"{task}, {method}, configuration {c}: **{r.cause}** ({r.detail}): {r.reason}")
                cells.append(f"✗ {CAUSES.index(r.cause) + 1}")
        ok = sum(1 for c in configs if (r := by.get((task, method, c))) is not None and r.success)
        n = sum(1 for c in configs if (task, method, c) in by)
        out.append(f"| {task} | {method} | " + " | ".join(cells) + f" | {ok}/{n} |")
    out += ["", "✗ k: the k-th cause: " + "; ".join(f"{i + 1} {c}" for i, c in enumerate(CAUSES)) + ".", "",
            "Configurations:", ""]
    out += [f"- {c}: {describe(series, c)}" for c in configs]
    counts = Counter(r.cause for r in rows if not r.success)
    out += ["", "Causes of failure: " + (", ".join(f"{c} {counts[c]}" for c in CAUSES if counts[c]) or "none"), ""]
    if notes:
        out += ["Failures:", ""] + [f"- {n}" for n in notes]
    return "\n".join(out) + "\n"


def plot(rows: list[SeriesRow], path: Path, title: str) -> Path:
    """A grid of configurations (columns) x task and method (lines): green ✓, red ✗ with its cause's number."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    configs = sorted({r.config for r in rows})
    lines = _lines(rows)
    by = {(r.task, r.method, r.config): r for r in rows}
    grid = [[(1.0 if by[(t, m, c)].success else 0.0) if (t, m, c) in by else float("nan") for c in configs] for t, m in lines]
    fig, ax = plt.subplots(figsize=(1.0 + 0.6 * len(configs) + 2.5, 0.9 + 0.5 * len(lines)))
    ax.imshow(grid, cmap=ListedColormap(["#d9534f", "#5cb85c"]), vmin=0, vmax=1, aspect="auto")
    for i, (t, m) in enumerate(lines):
        for j, c in enumerate(configs):
            r = by.get((t, m, c))
            if r is not None:
                ax.text(j, i, "✓" if r.success else str(CAUSES.index(r.cause) + 1), ha="center", va="center", color="white")
    ax.set_xticks(range(len(configs)), [str(c) for c in configs])
    ax.set_yticks(range(len(lines)), [f"{t}\n{m}" for t, m in lines], fontsize=8)
    ax.set_xlabel("configuration (a number in a red cell: the cause, as numbered in summary.md)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write(rows: list[SeriesRow], out: Path, series: int, header: str) -> list[Path]:
    """``runs.csv``, ``summary.md`` and ``success_per_configuration.png`` in ``out``; the paths written."""
    write_csv(rows, out / "runs.csv", FIELDS, cell=lambda v: str(v).lower() if isinstance(v, bool) else v)
    (out / "summary.md").write_text(summary(rows, series, header))
    return [out / "runs.csv", out / "summary.md",
            plot(rows, out / "success_per_configuration.png", f"series {series}: success per configuration")]
