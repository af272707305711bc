"""``handloop teach --task T [--config K] --out DEMO [--seed S] [--style NAME|random]``: record a demonstration.

The scripted teacher (:mod:`handloop.sim.teacher`) demonstrates the task once in the sim and the
recorded demonstration is written to ``DEMO`` (``.json`` or ``.json.gz``, docs/demonstration.md),
ready for ``handloop learn DEMO``. Progress (one line per rule as the teacher marks it) goes to
stderr; a demonstration that did not succeed in the sim is not written.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from handloop.cli import options
from handloop.cli.errors import CommandError
from handloop.cli.reproduction import say
from handloop.sim.configurations import CONFIGURATIONS, TASKS
from handloop.sim.styles import STYLES

NAME = "teach"
HELP = "record a demonstration with the scripted teacher"
DESCRIPTION = (
    "The scripted teacher demonstrates the task once in the MuJoCo sim, teleoperating the robot as a "
    "person with a VR controller would, and the recorded demonstration is written to DEMO "
    "(.json or .json.gz; see docs/demonstration.md), ready for 'handloop learn DEMO'. A demonstration "
    "that did not succeed in the sim is not written."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", required=True, choices=TASKS, help="the task kind to demonstrate")
    parser.add_argument("--config", type=int, default=1, choices=sorted(CONFIGURATIONS),
                        help="where source and sink stand (default 1, the teaching configuration)")
    parser.add_argument("--out", required=True, metavar="DEMO", help="demonstration file to write (.json or .json.gz)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the teacher's human timing and tremor (default 0)")
    parser.add_argument("--style", default="scripted", choices=[*STYLES, "random"],
                        help="the teacher's style (docs/teacher.md); 'random' draws every parameter with the seed "
                             "(default scripted)")


def _n(k: int, what: str) -> str:
    return f"{k} {what}{'' if k == 1 else 's'}"


def run(args: argparse.Namespace) -> int:
    """Run the scripted teacher; 0 on a recorded, successful demonstration."""
    from handloop.sim.teacher import teach

    out = Path(args.out)
    if out.is_dir():
        raise CommandError(f"--out {out} is a directory; give a file name such as {out / (args.task + '.demo.json')}")
    options.check_writable(out=args.out)
    say(f"teach: a {args.style} teacher demonstrates {args.task} in configuration {args.config} (seed {args.seed})")
    wall0 = time.perf_counter()
    demo = teach(args.task, config=args.config, seed=args.seed, out=out, progress=lambda m: say(f"  mark: {m}"),
                 style=args.style)
    grasps = sum(e.kind == "grasp" for e in demo.events)
    releases = len(demo.events) - grasps
    say(f"teach: wrote {out}: {demo.duration:.1f} s at {demo.rate_hz:.0f} Hz ({len(demo.t)} samples), "
        f"{_n(len(demo.marks), 'mark')}, {_n(grasps, 'grasp')}, {_n(releases, 'release')}; "
        f"judged successful in the sim; {time.perf_counter() - wall0:.1f} s wall")
    return 0
