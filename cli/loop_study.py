"""``handloop experiment loops``: the many-objects loops over random placements, teacher styles and block layouts.

For each loop task (``empty_crate``, ``empty_box``, ``empty_shelf``) and teacher style the loop's
transfer is taught once; ``--n`` placements of the loop's containers are drawn and classed by the
study's reachability check; every reachable one is run with each layout seed (or, with
``--spread-styles``, placement i from style i mod k with layout seed L + i), every block judged by
physics. Writes ``runs.csv`` (one row per run), ``summary.md`` (blocks moved per task and style,
runs with all moved, causes counted) and ``blocks_by_style.png`` (:mod:`handloop.sim.loop_figures`;
with ``--compare`` an earlier study's bars beside them) into ``--out``. See :mod:`handloop.sim.loop_study`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from handloop.cli import options
from handloop.cli.errors import UsageError
from handloop.sim.configurations import LOOPS, MAX_OBJECTS

DEFAULT_N = 10


def add_arguments(s: argparse.ArgumentParser) -> None:
    """The options of ``handloop experiment loops``."""
    s.add_argument("--task", default="empty_crate", choices=(*LOOPS, "all"), help="loop task, or 'all' three (default empty_crate)")
    s.add_argument("--n", type=int, default=DEFAULT_N, help=f"random placements drawn per loop task (default {DEFAULT_N})")
    s.add_argument("--seed", type=options.seed, default=0, help="seed of the placements and the teachers (default 0)")
    s.add_argument("--styles", nargs="+", default=["scripted"], metavar="STYLE",
                   help=f"teacher styles to demonstrate with ({', '.join(options.STYLE_NAMES)}; default: scripted)")
    s.add_argument("--layouts", type=int, default=1, metavar="K",
                   help="block layouts per placement and style: layout seeds L, L+1, ..., L+K-1 (default 1)")
    s.add_argument("--layout-seed", type=options.seed, default=None, metavar="L", help="the first layout seed (default: --seed)")
    s.add_argument("--spread-styles", action="store_true",
                   help="one run per placement: placement i from style i mod (number of styles), layout seed L + i")
    s.add_argument("--objects", type=options.objects, default=None, metavar="N",
                   help=f"blocks in the source, 1-{MAX_OBJECTS} (default as handloop demo: 6, a box or the shelf 3)")
    s.add_argument("--jobs", type=int, default=1, help="worker processes (default 1); results do not depend on it")
    s.add_argument("--out", default="loop-study", metavar="DIR", help="folder for runs.csv and summary.md (default ./loop-study)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    s.add_argument("--compare", default=None, metavar="RUNS.csv",
                   help="an earlier study's runs.csv, drawn beside this one's in the figure (before / now)")


def check(args: argparse.Namespace) -> None:
    """Refuse bad options before anything is written."""
    if args.n < 1:
        raise UsageError(f"--n must be at least 1, got {args.n}")
    if args.layouts < 1:
        raise UsageError(f"--layouts must be at least 1, got {args.layouts}")
    if args.spread_styles and args.layouts != 1:
        raise UsageError("--spread-styles gives each placement its own layout (L + i); --layouts goes without it")
    options.check_styles(args.styles)
    if args.compare is not None and not Path(args.compare).is_file():
        raise UsageError(f"--compare: no such file {args.compare}")


def run(args: argparse.Namespace, out: Path) -> int:
    """The study, after :func:`check`; its outputs go into ``out``."""
    from handloop.cli.objects_demo import default_objects
    from handloop.sim.loop_study import FIELDS, run_loop_study, summary
    from handloop.sim.loop_figures import plot
    from handloop.sim.study_report import read_csv, write_csv

    styles = list(dict.fromkeys(args.styles))
    tasks = list(LOOPS) if args.task == "all" else [args.task]
    objects = {t: args.objects or default_objects(t) for t in tasks}
    first = args.seed if args.layout_seed is None else args.layout_seed
    layouts = list(range(first, first + args.layouts))
    t0 = time.perf_counter()
    rows, untaught = run_loop_study(tasks, args.n, args.seed, styles, layouts, objects, args.jobs,
                                    progress=not args.no_progress, spread=args.spread_styles)
    wall = time.perf_counter() - t0
    write_csv(rows, out / "runs.csv", FIELDS)
    how = (f"placement i from style i mod {len(styles)}, layout seed {first} + i" if args.spread_styles
           else f"layout seeds {', '.join(map(str, layouts))} at every placement and style")
    blocks = ", ".join(f"{t} {k}" for t, k in objects.items())
    header = (f"# Loop study: {', '.join(tasks)}, n = {args.n} placements per task, seed {args.seed}, styles "
              f"{', '.join(styles)}, {how}; blocks: {blocks}\n\n{len(rows)} rows, {wall:.0f} s wall with {args.jobs} worker(s).\n")
    (out / "summary.md").write_text(summary(rows, untaught, header))
    figure = plot(rows, out, read_csv(Path(args.compare)) if args.compare else None)
    print((out / "summary.md").read_text())
    print(f"wrote {out / 'runs.csv'}, {out / 'summary.md'}, {figure}")
    return 0 if all(r.moved == r.blocks for r in rows if r.reachable) and not untaught else 1
