"""``handloop experiment study``: random placements x teacher styles x methods, judged by physics.

Writes into ``--out`` (default ``study``): ``runs.csv`` (one row per run), ``summary.md`` (success
per task, style and method with Wilson 95 % intervals, placements classed unreachable, causes) and
``success_vs_yaw.png``, ``success_vs_offset.png``, ``causes.png``. The rows depend only on
``--seed`` (not on ``--jobs``). See :mod:`handloop.sim.study`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from handloop.cli.errors import CommandError, UsageError
from handloop.sim.configurations import TASKS
from handloop.sim.study import METHODS

NAME = "experiment"
HELP = "run a study: random placements x teacher styles x methods"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="experiment", required=True, metavar="{study}")
    s = sub.add_parser("study", help="random placements of source and sink, every method, judged by physics")
    s.add_argument("--task", default="all", choices=(*TASKS, "all"), help="task kind, or 'all' three (default)")
    s.add_argument("--n", type=int, default=20, help="random placements per task kind (default 20)")
    s.add_argument("--seed", type=int, default=0, help="seed of the placements and the teachers (default 0)")
    s.add_argument("--styles", nargs="+", default=["scripted"], metavar="STYLE",
                   help="teacher styles to demonstrate with (default: scripted)")
    s.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS,
                   help="methods to reproduce with (default: all three)")
    s.add_argument("--jobs", type=int, default=1, help="worker processes (default 1); results do not depend on it")
    s.add_argument("--out", default="study", metavar="DIR", help="folder for runs.csv, summary.md and the plots (default ./study)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    from handloop.sim.study import run_study
    from handloop.sim.study_report import plots, summary, write_csv

    if args.n < 1:
        raise UsageError(f"--n must be at least 1, got {args.n}")
    if args.jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {args.jobs}")
    out = Path(args.out)
    if not out.parent.exists():
        raise CommandError(f"--out {out}: folder {out.parent} does not exist")
    out.mkdir(exist_ok=True)
    tasks = list(TASKS) if args.task == "all" else [args.task]
    t0 = time.perf_counter()
    rows, untaught = run_study(tasks, args.n, args.seed, args.styles, args.methods, args.jobs, progress=not args.no_progress)
    wall = time.perf_counter() - t0
    write_csv(rows, out / "runs.csv")
    header = (f"# Study: {', '.join(tasks)}, n = {args.n} placements per task, seed {args.seed}, styles "
              f"{', '.join(args.styles)}, methods {', '.join(args.methods)}\n\n{len(rows)} rows, {wall:.0f} s wall "
              f"with {args.jobs} worker(s).\n")
    (out / "summary.md").write_text(summary(rows, untaught, header))
    written = plots(rows, out)
    print((out / "summary.md").read_text())
    print(f"wrote {out / 'runs.csv'}, {out / 'summary.md'}, " + ", ".join(str(p) for p in written))
    return 0
