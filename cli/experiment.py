"""``handloop experiment study|series1|series2``: runs judged by physics.

``study``: random placements x teacher styles x methods (or, with ``--spread-styles``, each
placement from one style in turn); in worker processes (``--jobs``) or on a Ray cluster (``--ray``).
``loops``: the same for the many-objects loops, x block layouts (:mod:`handloop.cli.loop_study`).

Writes into ``--out`` (default ``study``): ``runs.csv`` (one row per run), ``summary.md`` (success
per task, style and method with Wilson 95 % intervals, placements classed unreachable, causes) and
``success_vs_yaw.png``, ``success_vs_offset.png``, ``causes.png``. The rows depend only on
``--seed`` (not on ``--jobs``). See :mod:`handloop.sim.study`.

``series1`` and ``series2``: the paper's two experiment series (:mod:`handloop.sim.series`), each
writing ``runs.csv``, ``summary.md`` (the paper's ✓/✗ table with causes) and
``success_per_configuration.png`` into ``--out``; series 1 also the paper's Figure 2
(``figure2_demonstrations.png``) and Figure 11 (``figure11_adapted.png``, :mod:`handloop.sim.figures`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from handloop.cli import loop_study, options
from handloop.cli.errors import CommandError, UsageError
from handloop.sim.configurations import CONFIGURATIONS, TASKS
from handloop.sim.series import SERIES1_METHODS, SERIES2_METHODS, grid
from handloop.sim.study import DRAWS_PER_REACHABLE, METHODS

DEFAULT_N = 20

NAME = "experiment"
HELP = "run a study (random placements; of the object loops too) or the paper's experiment series 1 and 2"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="experiment", required=True, metavar="{study,loops,series1,series2}")
    s = sub.add_parser("study", help="random placements of source and sink, every method, judged by physics")
    s.add_argument("--task", default="all", choices=(*TASKS, "all"), help="task kind, or 'all' three (default)")
    count = s.add_mutually_exclusive_group()
    count.add_argument("--n", type=int, default=None, help=f"random placements drawn per task kind (default {DEFAULT_N})")
    count.add_argument("--reachable", type=int, default=None, metavar="R",
                       help="draw placements until R per task kind are classed reachable (at most "
                            f"{DRAWS_PER_REACHABLE} x R draws; the summary says when that bound stops it)")
    s.add_argument("--seed", type=options.seed, default=0, help="seed of the placements and the teachers (default 0)")
    s.add_argument("--styles", nargs="+", default=["scripted"], metavar="STYLE",
                   help=f"teacher styles to demonstrate with ({', '.join(options.STYLE_NAMES)}; default: scripted)")
    s.add_argument("--spread-styles", action="store_true",
                   help="placement i is reproduced from style i mod (number of styles) only, not from every style")
    s.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS,
                   help="methods to reproduce with (default: all three)")
    s.add_argument("--jobs", type=int, default=1, help="worker processes (default 1); results do not depend on it")
    s.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run the jobs on a Ray cluster instead (auto, HOST:PORT, ray://HOST:PORT, or local for an "
                        "instance started for the run; needs handloop[ray]); results do not depend on it")
    s.add_argument("--out", default="study", metavar="DIR", help="folder for runs.csv, summary.md and the plots (default ./study)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    options.speed(s)
    loop_study.add_arguments(sub.add_parser("loops", help="the many-objects loops over random placements, teacher styles "
                                                          "and block layouts, every block judged by physics"))

    s1 = sub.add_parser("series1", help="the paper's series 1: every task kind taught in configuration 1, reproduced in 1-8")
    s1.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, help="task kinds (default: all three)")
    s1.add_argument("--configs", nargs="+", type=int, default=sorted(CONFIGURATIONS), metavar="N",
                    help="the paper's configurations to reproduce in (default 1-8)")
    s1.add_argument("--no-figures", action="store_true",
                    help="skip the paper's Figures 2 and 11 (demonstrations aligned at the grasp; demonstrated vs adapted)")
    _series_arguments(s1, SERIES1_METHODS, "series1")
    s2 = sub.add_parser("series2", help="the paper's series 2 (Table 2): shelf_to_crate, segmented vs unsegmented, "
                                        "source on a 3 x 3 grid of +-10 cm")
    s2.add_argument("--configs", nargs="+", type=int, default=[p.number for p in grid()], metavar="N",
                    help="grid points to reproduce at (default 1-9; 1 is the centre, configuration 1)")
    _series_arguments(s2, SERIES2_METHODS, "series2")


def _series_arguments(parser: argparse.ArgumentParser, methods: tuple[str, ...], default_out: str) -> None:
    from handloop.sim.realistic_camera import CAMERAS  # OpenCV: only when this command's parser is built

    parser.add_argument("--methods", nargs="+", default=list(methods), choices=METHODS,
                        help=f"methods to reproduce with (default: {' '.join(methods)}; frameless is segmented_no_frames)")
    parser.add_argument("--perception", default="truth", choices=("truth", "camera"),
                        help="container poses from physics (truth, default) or the rendered camera")
    parser.add_argument("--camera", default="clean", choices=CAMERAS,
                        help="with --perception camera: clean renders (default) or a realistic camera's noise, blur, "
                             "exposure, JPEG, residual distortion and calibration error (docs/perception.md)")
    parser.add_argument("--seed", type=options.seed, default=0, help="seed of the teacher (default 0)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1); results do not depend on it")
    parser.add_argument("--out", default=default_out, metavar="DIR",
                        help=f"folder for runs.csv, summary.md and the plot (default ./{default_out})")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _out_dir(text: str) -> Path:
    out = Path(text)
    if not out.parent.exists():
        raise CommandError(f"--out {out}: folder {out.parent} does not exist")
    out.mkdir(exist_ok=True)
    return out


def run(args: argparse.Namespace) -> int:
    if args.jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {args.jobs}")
    if args.experiment == "loops":
        loop_study.check(args)
        return loop_study.run(args, _out_dir(args.out))
    if args.experiment != "study":
        return _run_series(args)
    from handloop.sim.study import run_study
    from handloop.sim.study_report import plots, summary, write_csv

    if args.reachable is not None and args.reachable < 1:
        raise UsageError(f"--reachable must be at least 1, got {args.reachable}")
    n = None if args.reachable is not None else DEFAULT_N if args.n is None else args.n
    if n is not None and n < 1:
        raise UsageError(f"--n must be at least 1, got {n}")
    options.check_styles(args.styles)
    styles = list(dict.fromkeys(args.styles))
    if args.ray is not None:
        from handloop.sim.parallel import ray_module

        try:
            ray_module()
        except RuntimeError as e:
            raise CommandError(str(e)) from None
    out = _out_dir(args.out)
    tasks = list(TASKS) if args.task == "all" else [args.task]
    t0 = time.perf_counter()
    rows, untaught = run_study(tasks, n, args.seed, styles, args.methods, args.jobs, progress=not args.no_progress,
                               spread=args.spread_styles, ray=args.ray, reachable=args.reachable, speed=args.speed)
    wall = time.perf_counter() - t0
    write_csv(rows, out / "runs.csv")
    where = f"on Ray ({args.ray})" if args.ray is not None else f"with {args.jobs} worker(s)"
    spread = " spread over the placements (placement i from style i mod " + str(len(styles)) + ")" if args.spread_styles else ""
    from handloop.executive.motion.pace import describe_speed

    count = f"n = {n} placements" if n is not None else f"placements drawn until {args.reachable} are reachable"
    header = (f"# Study: {', '.join(tasks)}, {count} per task, seed {args.seed}, styles "
              f"{', '.join(styles)}{spread}, methods {', '.join(args.methods)}, speed {describe_speed(args.speed)}\n\n"
              f"{len(rows)} rows, {wall:.0f} s wall {where}.\n")
    (out / "summary.md").write_text(summary(rows, untaught, header, wanted=args.reachable))
    written = plots(rows, out)
    print((out / "summary.md").read_text())
    print(f"wrote {out / 'runs.csv'}, {out / 'summary.md'}, " + ", ".join(str(p) for p in written))
    return 0


def _run_series(args: argparse.Namespace) -> int:
    from handloop.sim.series import SERIES2_TASK, run_series, series1_placements, series2_placements
    from handloop.sim.series_report import write

    series = 1 if args.experiment == "series1" else 2
    known = sorted(CONFIGURATIONS) if series == 1 else [p.number for p in grid()]
    unknown = [c for c in args.configs if c not in known]
    if unknown:
        raise UsageError(f"--configs: {unknown[0]} is not a configuration of series {series} (have {known[0]}-{known[-1]})")
    configs = sorted(set(args.configs))
    if args.camera != "clean" and args.perception != "camera":
        raise UsageError(f"--camera {args.camera} needs --perception camera")
    perception = args.perception if args.camera == "clean" else f"camera:{args.camera}"
    out = _out_dir(args.out)
    tasks = args.tasks if series == 1 else [SERIES2_TASK]
    placements = series1_placements(tasks, configs) if series == 1 else series2_placements(configs)
    t0 = time.perf_counter()
    try:
        rows = run_series(placements, args.methods, perception=perception, seed=args.seed, jobs=args.jobs,
                          progress=not args.no_progress)
    except RuntimeError as e:
        raise CommandError(str(e)) from None
    wall = time.perf_counter() - t0
    header = (f"# Series {series}: {', '.join(tasks)}, taught in configuration 1 (seed {args.seed}), reproduced in "
              f"configurations {', '.join(map(str, configs))}; perception {perception}\n\n"
              f"{len(rows)} runs, {wall:.0f} s wall with {args.jobs} worker(s).\n")
    written = write(rows, out, series, header)
    if series == 1 and not args.no_figures:
        written += _figures(tasks, configs, out, args.seed, not args.no_progress)
    print((out / "summary.md").read_text())
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _figures(tasks: list[str], configs: list[int], out: Path, seed: int, progress: bool) -> list[Path]:
    """Figure 2 (the shelf task, as in the paper, when it is run) over the series' configurations, and
    Figure 11 for the paper's case (box_to_box in configuration 3) or the nearest the series has."""
    import sys

    from handloop.sim.figures import figure2, figure11

    def say(msg: str) -> None:
        if progress:
            print(msg, file=sys.stderr, flush=True)

    fig2_task = "shelf_to_crate" if "shelf_to_crate" in tasks else tasks[0]
    fig11_task = "box_to_box" if "box_to_box" in tasks else tasks[0]
    turned = next((k for k in (3, 2, 8) if k in configs), 3)
    return [figure2(fig2_task, configs, out / "figure2_demonstrations.png", seed, say),
            figure11(fig11_task, turned, out / "figure11_adapted.png", seed, say)]
