"""The study's outputs: the CSV of runs, a markdown summary with Wilson intervals, and plots.

Success rates count only runs on placements the reachability check classed reachable; the
summary says how many placements it classed unreachable, per task and style, so nothing a method
failed at is hidden there.
"""

from __future__ import annotations

import csv
import math
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from handloop.sim.configurations import configuration
from handloop.sim.study import FIELDS, METHODS, Row

Z95 = 1.959964


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``k / n`` (``(0, 1)`` when ``n == 0``)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, centre - half), min(1.0, centre + half)


def write_csv(rows: list, path: Path, fields: tuple[str, ...] = FIELDS, cell=lambda v: "" if v is None else v) -> None:
    """One line per row (a dataclass with ``fields``), each value written as ``cell`` makes it (``None``: empty)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: cell(v) for k, v in r.__dict__.items()})


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def placement_counts(rows: list[Row], wanted: int | None = None) -> list[str]:
    """Per task kind: placements drawn (with rows), classed unreachable and reachable (a placement is
    reachable when every style that reproduces it is), and whether ``wanted`` reachable ones were found."""
    from handloop.sim.study import DRAWS_PER_REACHABLE

    out = []
    for task in sorted({r.task for r in rows}):
        verdicts: dict[int, bool] = {}
        for r in rows:
            if r.task == task:
                verdicts[r.placement] = verdicts.get(r.placement, True) and r.reachable
        k = sum(verdicts.values())
        line = f"- {task}: {len(verdicts)} placements drawn, {len(verdicts) - k} classed unreachable, {k} reachable"
        if wanted is not None:
            line += (f" (--reachable {wanted})" if k >= wanted else
                     f": fewer than the {wanted} asked for, drawing stopped at its bound of {DRAWS_PER_REACHABLE * wanted} draws")
        out.append(line)
    return out


def summary(rows: list[Row], untaught: dict[tuple[str, str], str], header: str = "", wanted: int | None = None) -> str:
    """Markdown: placements drawn and classed unreachable, success per task, style and method with 95 %
    intervals, causes. ``wanted``: the study's ``--reachable`` (placements drawn until that many are reachable)."""
    out = [header] if header else []
    out += ["Placements:", ""] + placement_counts(rows, wanted) + [""]
    placements: dict[tuple[str, str], set] = defaultdict(set)
    unreachable: dict[tuple[str, str], set] = defaultdict(set)
    for r in rows:
        placements[(r.task, r.style)].add(r.placement)
        if not r.reachable:
            unreachable[(r.task, r.style)].add(r.placement)
    out += ["| task | style | method | reachable placements | success | rate | Wilson 95 % |", "|---|---|---|---|---|---|---|"]
    groups: dict[tuple[str, str, str], list[Row]] = defaultdict(list)
    studied = {(r.task, r.style, r.method) for r in rows}
    for r in rows:
        if r.reachable:
            groups[(r.task, r.style, r.method)].append(r)
    for task in sorted({t for t, _ in placements}):
        styles = sorted(s for t, s in placements if t == task)
        for style in styles + (["all"] if len(styles) > 1 else []):
            # "all": every style's runs of the task together (with --spread-styles, one per placement).
            of = styles if style == "all" else [style]
            label = f"all {len(styles)} styles" if style == "all" else style
            for m in METHODS:
                if not any((task, s, m) in studied for s in of):
                    continue  # a method this study did not run
                g = [r for s in of for r in groups.get((task, s, m), [])]
                k, n = sum(bool(r.success) for r in g), len(g)
                lo, hi = wilson(k, n)
                rate = f"{100 * k / n:.0f} %" if n else "-"
                total = sum(len(placements[(task, s)]) for s in of)
                out.append(f"| {task} | {label} | {m} | {n} of {total} | {k}/{n} | {rate} | {100 * lo:.0f}-{100 * hi:.0f} % |")
    out += ["", "Placements classed unreachable before any run (an entry or grasp pose without an IK solution with clearance, "
            "or a lid arc or shelf pull-out without one continuous IK branch):", ""]
    for (task, style), ps in sorted(placements.items()):
        out.append(f"- {task}, {style}: {len(unreachable[(task, style)])} of {len(ps)}")
    for (task, style), why in sorted(untaught.items()):
        out.append(f"- {task}, {style}: not taught: {why}")
    out += ["", "Causes of failure (reachable placements):", "", "| task | method | cause | runs |", "|---|---|---|---|"]
    causes = Counter((r.task, r.method, r.cause) for r in rows if r.reachable and not r.success)
    for (task, m, c), k in sorted(causes.items(), key=lambda x: (x[0][0], METHODS.index(x[0][1]), -x[1])):
        out.append(f"| {task} | {m} | {c} | {k} |")
    repairs = Counter((r.task, r.method, r.repair) for r in rows if r.repair)
    if repairs:
        out += ["", "Repairs (runs where a rule planned only after a repair):", "", "| task | method | repair | runs | of which succeeded |",
                "|---|---|---|---|---|"]
        for (task, m, rep), k in sorted(repairs.items()):
            ok = sum(1 for r in rows if (r.task, r.method, r.repair) == (task, m, rep) and r.success)
            out.append(f"| {task} | {m} | {rep} | {k} | {ok} |")
    return "\n".join(out) + "\n"


def _turn(r: Row) -> float:
    return max(abs(r.source_yaw), abs(r.sink_yaw))


def _offset(r: Row) -> float:
    """How far (m) source and sink stand from where the task was taught, the larger of the two."""
    src, snk = configuration(1).poses(r.task)
    return max(math.hypot(r.source_x - src[0], r.source_y - src[1]), math.hypot(r.sink_x - snk[0], r.sink_y - snk[1]))


def plots(rows: list[Row], out: Path) -> list[Path]:
    """success_vs_yaw.png, success_vs_offset.png, causes.png in ``out``; the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if r.reachable]
    tasks = sorted({r.task for r in done})
    paths = []
    for name, of, edges, label in (("success_vs_yaw", _turn, np.arange(0, 61, 15), "larger |yaw| of source and sink (deg)"),
                                   ("success_vs_offset", _offset, np.arange(0, 0.61, 0.1), "larger distance from the taught pose (m)")):
        fig, axes = plt.subplots(1, max(len(tasks), 1), figsize=(4.5 * max(len(tasks), 1), 3.6), squeeze=False)
        for ax, task in zip(axes[0], tasks):
            for m in METHODS:
                g = [r for r in done if r.task == task and r.method == m]
                if not g:
                    continue
                x = np.array([of(r) for r in g])
                ok = np.array([bool(r.success) for r in g])
                idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
                centres, rates = [], []
                for b in range(len(edges) - 1):
                    sel = idx == b
                    if sel.any():
                        centres.append(0.5 * (edges[b] + edges[b + 1]))
                        rates.append(100 * ok[sel].mean())
                ax.plot(centres, rates, marker="o", label=m)
            ax.set_title(task)
            ax.set_xlabel(label)
            ax.set_ylabel("success (%)")
            ax.set_ylim(-5, 105)
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=8)
        fig.tight_layout()
        p = out / f"{name}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    causes = Counter((r.method, r.cause) for r in done if not r.success)
    fig, ax = plt.subplots(figsize=(8, 0.35 * max(len(causes), 3) + 1.2))
    labels = [f"{m}: {c}" for (m, c) in sorted(causes)]
    ax.barh(labels, [causes[k] for k in sorted(causes)])
    ax.set_xlabel("failed runs")
    ax.set_title("causes of failure, all tasks")
    fig.tight_layout()
    p = out / "causes.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return paths + [p]
