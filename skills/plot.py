"""Plots of demonstrations: the paper's Figure 2 view and the demonstration coloured by rule.

Top row (Figure 2): every demonstration shifted so that the object grasp is at t = 0 and at the
origin (its x, y, z minus the grasp position), one panel per axis, with the mean over the
demonstrations (red, dotted) and one standard deviation around it (grey). Bottom: the TCP paths
in 3-D and the rule timeline of each demonstration, coloured by rule.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from handloop.executive.rules import STEPS

from .demonstration import Demonstration
from .segmentation import Segmentation

GRID_DT = 0.01


def _rule_colours() -> dict[str, tuple[float, float, float, float]]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return {step: cmap(i % 10) for i, step in enumerate(STEPS)}


def aligned(demos: Sequence[Demonstration], segmentations: Sequence[Segmentation]) -> tuple[np.ndarray, np.ndarray]:
    """Time grid (M,) relative to the grasp and positions (len(demos), M, 3) relative to the grasp
    position, NaN where a demonstration does not cover the time."""
    shifted = []
    for demo, seg in zip(demos, segmentations):
        i = seg.rule("pickup").start
        shifted.append((demo.t - demo.t[i], demo.position - demo.position[i]))
    lo = min(t[0] for t, _ in shifted)
    hi = max(t[-1] for t, _ in shifted)
    grid = np.arange(np.floor(lo / GRID_DT), np.ceil(hi / GRID_DT) + 1) * GRID_DT
    out = np.full((len(demos), len(grid), 3), np.nan)
    for k, (t, p) in enumerate(shifted):
        inside = (grid >= t[0]) & (grid <= t[-1])
        for axis in range(3):
            out[k, inside, axis] = np.interp(grid[inside], t, p[:, axis])
    return grid, out


def plot_demos(demos: Sequence[Demonstration], segmentations: Sequence[Segmentation],
               out: str | os.PathLike[str], labels: Sequence[str] | None = None) -> Path:
    """Write the figure to ``out`` (format from its suffix, e.g. ``.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(labels) if labels is not None else [f"demo {i + 1}" for i in range(len(demos))]
    colours = _rule_colours()
    grid, pos = aligned(demos, segmentations)
    fig = plt.figure(figsize=(14, 9), constrained_layout=True)
    spec = fig.add_gridspec(2, 3, height_ratios=[1.0, 1.15])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no demonstration covers some edge times
        mean = np.nanmean(pos, axis=0)
        std = np.nanstd(pos, axis=0)
    for axis, name in enumerate("xyz"):
        ax = fig.add_subplot(spec[0, axis])
        for k in range(len(demos)):
            ax.plot(grid, pos[k, :, axis] * 1000.0, lw=0.9, alpha=0.8, label=labels[k])
        ax.fill_between(grid, (mean[:, axis] - std[:, axis]) * 1000.0, (mean[:, axis] + std[:, axis]) * 1000.0,
                        color="0.6", alpha=0.45, lw=0, label="mean ± std")
        ax.plot(grid, mean[:, axis] * 1000.0, "r:", lw=1.8, label="mean")
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set_xlabel("time relative to the grasp [s]")
        ax.set_ylabel(f"{name} - {name}(grasp) [mm]")
        ax.set_title(f"{name} axis")
        if axis == 0:
            ax.legend(fontsize=7, loc="best")
    ax3 = fig.add_subplot(spec[1, 0:2], projection="3d")
    for demo, seg in zip(demos, segmentations):
        for rule in seg.rules:
            sl = slice(rule.start, rule.end + 1)
            p = demo.position[sl]
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=colours[rule.step], lw=1.6)
        for e in demo.events:
            p = demo.position[demo.index_at(e.t)]
            ax3.scatter(*p, marker="x" if e.kind == "grasp" else "o", color="k", s=28)
    for step in STEPS:
        if any(r.step == step for seg in segmentations for r in seg.rules):
            ax3.plot([], [], color=colours[step], label=step)
    ax3.scatter([], [], marker="x", color="k", label="grasp")
    ax3.scatter([], [], marker="o", color="k", label="release")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title("TCP path coloured by rule")
    ax3.legend(fontsize=7, loc="upper left", ncol=2)
    axt = fig.add_subplot(spec[1, 2])
    for k, (demo, seg) in enumerate(zip(demos, segmentations)):
        for rule in seg.rules:
            t0, t1 = demo.t[rule.start], demo.t[rule.end]
            axt.barh(k, t1 - t0, left=t0 - demo.t[0], color=colours[rule.step], edgecolor="white", height=0.6)
    axt.set_yticks(range(len(demos)), labels)
    axt.invert_yaxis()
    axt.set_xlabel("time [s]")
    axt.set_title(f"rules ({segmentations[0].method if segmentations else ''} segmentation)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
