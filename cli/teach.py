"""``handloop teach``: record a demonstration with the scripted teacher, in-process or over zenoh.

- ``handloop teach --task T [--config K] --out DEMO [--seed S] [--style NAME|random]``: the
  scripted teacher (:mod:`handloop.sim.teacher`) demonstrates the task once in an in-process sim
  and the recorded demonstration is written to ``DEMO`` (``.json`` or ``.json.gz``,
  docs/demonstration.md), ready for ``handloop learn DEMO``.
- ``handloop teach --robot NAME --publish --task T [--config K] [--seed S] [--style ...]``: the
  same teacher teleoperates robot NAME over zenoh: it publishes its hand and buttons on
  ``handloop/NAME/teleop/...`` (:mod:`handloop.sim.remote_teacher`) and the executive drives the robot.
- ``handloop teach --robot NAME --record --task T [--config K] [--out DEMO] [--library DB]``:
  the executive's end: drive robot NAME from that stream, record it, have the sim judge it,
  learn it and store the skill (:mod:`handloop.skills.teach_in`).

Progress goes to stderr; a demonstration that did not succeed in the sim is not written.
"""

from __future__ import annotations

import argparse
import json
import signal
import time
from pathlib import Path

from handloop.cli import options
from handloop.cli.errors import CommandError, UsageError
from handloop.cli.reproduction import say
from handloop.cli.sim import zenoh_options
from handloop.sim.configurations import CONFIGURATIONS, TASKS

NAME = "teach"
HELP = "record a demonstration with the scripted teacher (in-process, or over zenoh)"
DESCRIPTION = (
    "The scripted teacher demonstrates the task once in the MuJoCo sim, teleoperating the robot as a "
    "person with a VR controller would, and the recorded demonstration is written to DEMO "
    "(.json or .json.gz; see docs/demonstration.md), ready for 'handloop learn DEMO'. A demonstration "
    "that did not succeed in the sim is not written. With --robot NAME the teach-in runs over zenoh: "
    "--publish is the teacher (it publishes its hand and buttons), --record the executive "
    "(it drives the robot from that stream, records, learns and stores); docs/teach-in.md."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", required=True, choices=TASKS, help="the task kind to demonstrate")
    parser.add_argument("--config", type=int, default=1, choices=sorted(CONFIGURATIONS),
                        help="where source and sink stand (default 1, the teaching configuration)")
    parser.add_argument("--out", metavar="DEMO", help="demonstration file to write (.json or .json.gz; needed in-process)")
    parser.add_argument("--seed", type=options.seed, default=0, help="seed of the teacher's human timing and tremor (default 0)")
    parser.add_argument("--style", default="scripted", choices=options.STYLE_NAMES,
                        help="the teacher's style (docs/teacher.md); 'random' draws every parameter with the seed "
                             "(default scripted)")
    parser.add_argument("--robot", metavar="NAME", help="teach robot NAME over zenoh (with --publish or --record)")
    side = parser.add_mutually_exclusive_group()
    side.add_argument("--publish", action="store_true", help="with --robot: be the teacher, publishing handloop/NAME/teleop/...")
    side.add_argument("--record", action="store_true", help="with --robot: be the executive, driving the robot from that stream")
    parser.add_argument("--rate", type=float, default=250.0, metavar="HZ", help="--publish: hand targets per second (100-1000, default 250)")
    options.library(parser)
    parser.add_argument("--timeout", type=float, default=600.0, metavar="S", help="--record/--publish: give up after this long (default 600)")
    parser.add_argument("--stale-after", type=float, default=0.1, metavar="S",
                        help="--record: the robot is lost when its newest state is older than this (default 0.1)")
    zenoh_options(parser, listen=False)
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="with --robot: zenoh endpoint to listen on as well (repeatable; e.g. for a teacher that connects to the executive)")


def _n(k: int, what: str) -> str:
    return f"{k} {what}{'' if k == 1 else 's'}"


def _summary(demo) -> str:
    grasps = sum(e.kind == "grasp" for e in demo.events)
    return (f"{demo.duration:.1f} s at {demo.rate_hz:.0f} Hz ({len(demo.t)} samples), {_n(len(demo.marks), 'mark')}, "
            f"{_n(grasps, 'grasp')}, {_n(len(demo.events) - grasps, 'release')}")


def run(args: argparse.Namespace) -> int:
    """Run the scripted teacher; 0 on a recorded, successful demonstration."""
    if args.robot is None:
        if args.publish or args.record:
            raise UsageError("--publish and --record need --robot NAME")
        return _in_process(args)
    if not (args.publish or args.record):
        raise UsageError("--robot NAME needs --publish (be the teacher) or --record (be the executive)")
    from handloop.executive.bridge.keys import check_name

    try:
        check_name(args.robot)
    except ValueError as e:
        raise UsageError(f"--robot: {e}") from None
    if args.out is not None:
        _check_out(args.out)
    if args.publish and args.out is not None:
        raise UsageError("--out goes with --record: the executive writes the demonstration, the teacher only teaches")
    if not 0.0 < args.stale_after <= 10.0:
        raise UsageError(f"--stale-after must be in (0, 10] s, got {args.stale_after:g}")

    def interrupt(*_):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
    from handloop.executive.bridge.link import DEFAULT_ENDPOINT, open_session

    connect = args.connect or ([] if args.zenoh_config else [DEFAULT_ENDPOINT])
    session = open_session(args.listen, connect, args.zenoh_config)
    try:
        return _publish(args, session) if args.publish else _record(args, session)
    finally:
        session.close()


def _check_out(out: str) -> None:
    if Path(out).is_dir():
        raise CommandError(f"--out {out} is a directory; give a file name such as {Path(out) / 'task.demo.json'}")
    options.check_writable(out=out)


def _in_process(args: argparse.Namespace) -> int:
    from handloop.sim.teacher import teach

    if args.out is None:
        raise UsageError("--out DEMO is needed (or --robot NAME --publish/--record for a teach-in over zenoh)")
    _check_out(args.out)
    out = Path(args.out)
    say(f"teach: a {args.style} teacher demonstrates {args.task} in configuration {args.config} (seed {args.seed})")
    wall0 = time.perf_counter()
    demo = teach(args.task, config=args.config, seed=args.seed, out=out, progress=lambda m: say(f"  mark: {m}"),
                 style=args.style)
    say(f"teach: wrote {out}: {_summary(demo)}; judged successful in the sim; {time.perf_counter() - wall0:.1f} s wall")
    return 0


def _publish(args: argparse.Namespace, session) -> int:
    from handloop.sim.remote_teacher import teach_remote

    say(f"teach: a {args.style} teacher teaches {args.task} (configuration {args.config}, seed {args.seed}) "
        f"to robot {args.robot} over zenoh at {args.rate:g} Hz")
    status = teach_remote(session, args.robot, args.task, args.config, args.seed, args.style,
                          progress=lambda m: say(f"  mark: {m}"), rate_hz=args.rate, outcome_timeout=args.timeout)
    say(f"teach: the executive says {status.phase}: {status.message}")
    print(json.dumps({"phase": status.phase, "message": status.message, "skill": status.skill, "samples": status.samples}))
    return 0 if status.phase == "stored" else 1


def _record(args: argparse.Namespace, session) -> int:
    from handloop.executive.bridge.client import ZenohRobot
    from handloop.executive.bridge.truth import ZenohTruth
    from handloop.sim.configurations import BLOCK, SINK, SOURCE, scene_for
    from handloop.skills.library import SkillLibrary
    from handloop.skills.teach_in import Roles, teach_in

    scene = scene_for(args.task, args.config)
    library = SkillLibrary(args.library)
    robot = ZenohRobot(session, args.robot, stale_after=args.stale_after)
    truth = ZenohTruth(session, args.robot)
    try:
        robot.wait_ready(20.0)
        say(f"teach: recording a teach-in of {args.task} on robot {args.robot}: waiting for the teacher's stream")
        result = teach_in(session, robot, Roles(args.task, SOURCE, SINK, BLOCK), scene, truth=truth, library=library,
                          timeout=args.timeout)
    finally:
        truth.close()
        robot.close()
    demo = result.demo
    if args.out is not None:
        demo.save(args.out)
    judged = "judged successful in the sim" if result.verdict is not None else "no sim judged it"
    say(f"teach: recorded {_summary(demo)} from {result.targets} hand targets; {judged}; "
        f"stored skills {', '.join(map(str, result.skill_ids))} in {library.path}" + (f"; wrote {args.out}" if args.out else ""))
    print(json.dumps({"skill_ids": result.skill_ids, "samples": len(demo.t), "marks": len(demo.marks),
                      "events": len(demo.events), "targets": result.targets, "judged": result.verdict is not None}))
    return 0
