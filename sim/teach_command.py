"""``handloop teach --task T [--config K] --out DEMO [--seed S]``: record a scripted demonstration.

The scripted teacher (:mod:`sim.teacher`) demonstrates the task once in the sim and the
recorded demonstration is written to ``DEMO`` (``.json`` or ``.json.gz``, docs/demonstration.md),
ready for ``handloop learn DEMO``. Progress (one line per rule as the teacher marks it) goes to
stderr; a demonstration that did not succeed in the sim is not written.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from handloop.executive.scene import SceneError
from handloop.sim.configurations import CONFIGURATIONS, TASKS

DESCRIPTION = (
    "The scripted teacher demonstrates the task once in the MuJoCo sim, teleoperating the robot as a "
    "person with a VR controller would, and the recorded demonstration is written to DEMO "
    "(.json or .json.gz; see docs/demonstration.md), ready for 'handloop learn DEMO'. A demonstration "
    "that did not succeed in the sim is not written."
)


def add_teach_arguments(sub: argparse._SubParsersAction) -> None:
    """The ``teach`` sub-command's parser."""
    p = sub.add_parser("teach", help="record a demonstration with the scripted teacher", description=DESCRIPTION)
    p.add_argument("--task", required=True, choices=TASKS, help="the task kind to demonstrate")
    p.add_argument("--config", type=int, default=1, choices=sorted(CONFIGURATIONS),
                   help="where source and sink stand (default 1, the teaching configuration)")
    p.add_argument("--out", required=True, metavar="DEMO", help="demonstration file to write (.json or .json.gz)")
    p.add_argument("--seed", type=int, default=0, help="seed of the teacher's human timing and tremor (default 0)")


def _n(k: int, what: str) -> str:
    return f"{k} {what}{'' if k == 1 else 's'}"


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_teach(args: argparse.Namespace) -> int:
    """Run the scripted teacher; 0 on a recorded, successful demonstration, 1 otherwise."""
    from handloop.sim.teacher import TeachError, teach
    from handloop.skills.demonstration import DemonstrationError

    out = Path(args.out)
    if out.is_dir():
        _say(f"handloop teach: --out {out} is a directory; give a file name such as {out / (args.task + '.demo.json')}")
        return 1
    _say(f"teach: the scripted teacher demonstrates {args.task} in configuration {args.config} (seed {args.seed})")
    wall0 = time.perf_counter()
    try:
        demo = teach(args.task, config=args.config, seed=args.seed, out=out, progress=lambda m: _say(f"  mark: {m}"))
    except (TeachError, SceneError, DemonstrationError) as e:
        _say(f"handloop teach: {e}")
        return 1
    except OSError as e:
        _say(f"handloop teach: cannot write {out}: {e.strerror or e}")
        return 1
    grasps = sum(e.kind == "grasp" for e in demo.events)
    releases = len(demo.events) - grasps
    _say(f"teach: wrote {out}: {demo.duration:.1f} s at {demo.rate_hz:.0f} Hz ({len(demo.t)} samples), "
         f"{_n(len(demo.marks), 'mark')}, {_n(grasps, 'grasp')}, {_n(releases, 'release')}; "
         f"judged successful in the sim; {time.perf_counter() - wall0:.1f} s wall")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.teach_command")
    sub = parser.add_subparsers(dest="command", required=True)
    add_teach_arguments(sub)
    return run_teach(parser.parse_args(["teach", *(sys.argv[1:] if argv is None else argv)]))


if __name__ == "__main__":
    sys.exit(main())
