"""``handloop run``: look a learned skill up and reproduce it in the sim, judged by physics.

The skill is looked up by the task's description (task kind, source and sink kinds, object; paper
3.3). The object is the one given with ``--object``, else the one object the library knows for
this task (a demonstration may name its object anything); the sim's block plays it.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from handloop.cli import options, reproduction
from handloop.cli.errors import CommandError, UsageError
from handloop.cli.reproduction import HEADER, row
from handloop.cli.sim import zenoh_options
from handloop.sim.configurations import BLOCK, CONFIGURATIONS, TASK_KINDS, TASKS

NAME = "run"
HELP = "reproduce a learned task in the sim"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--config", type=int, choices=sorted(CONFIGURATIONS), help="one of the paper's configurations (default 1)")
    parser.add_argument("--source-pose", metavar="X,Y,YAW_DEG", help="place the source here instead (metres, degrees, world frame)")
    parser.add_argument("--sink-pose", metavar="X,Y,YAW_DEG", help="place the sink here instead")
    parser.add_argument("--object", metavar="ID", help="the taught object's id (default: the one object the library knows for the task)")
    parser.add_argument("--watch", action="store_true", help="show the live tree with statuses while it runs")
    parser.add_argument("--teach", action="store_true", help="if no skill is known, teach it in first (scripted teacher, config 1)")
    reproduction.add_arguments(parser)
    parser.add_argument("--robot", metavar="NAME", help="drive robot NAME over zenoh (e.g. one `handloop sim serve` serves) instead of an in-process sim")
    parser.add_argument("--stale-after", type=float, default=0.1, metavar="S",
                        help="with --robot: the robot is lost when its newest state is older than this (default 0.1)")
    options.plan(parser)
    zenoh_options(parser, listen=False)


def taught_object(library, task: str, variant: str) -> str:
    """The object the library holds a ``task`` skill for: the only one, else the sim's block."""
    src_kind, snk_kind = TASK_KINDS[task]
    objects = sorted({r.key.object for r in library.summaries()
                      if (r.key.task_kind, r.key.source_kind, r.key.sink_kind, r.variant) == (task, src_kind, snk_kind, variant)})
    if len(objects) > 1:
        raise CommandError(f"--object: the library holds {task} skills for objects {', '.join(objects)}; say which")
    return objects[0] if objects else BLOCK


def _skill(args: argparse.Namespace, library, variant: str) -> str:
    """The id of the skill to reproduce (taught in first with ``--teach`` when there is none)."""
    from handloop.sim.teacher import TeachError
    from handloop.skills.library import NoSkill

    src_kind, snk_kind = TASK_KINDS[args.task]
    obj = args.object or taught_object(library, args.task, variant)
    try:
        return str(library.lookup(args.task, src_kind, snk_kind, obj, variant).id)
    except NoSkill as e:
        if not args.teach:
            raise CommandError(f"{e} (run with --teach, or: handloop teach --task {args.task} --out D.json && handloop learn D.json)") from e
    try:
        with tempfile.TemporaryDirectory() as tmp:
            return reproduction.teach_and_learn(args.task, library, 0, Path(tmp))[variant]
    except TeachError as e:
        raise CommandError(f"teach-in of {args.task} failed: {e}") from e


def run(args: argparse.Namespace) -> int:
    from handloop.sim.configurations import parse_pose, scene_for
    from handloop.sim.session import reproduce

    if args.config is not None and (args.source_pose is not None or args.sink_pose is not None):
        raise UsageError("give either --config or --source-pose/--sink-pose, not both")
    options.check_writable(log=args.log, video=args.video)
    src = parse_pose(args.source_pose, "--source-pose") if args.source_pose is not None else None
    snk = parse_pose(args.sink_pose, "--sink-pose") if args.sink_pose is not None else None
    scene = scene_for(args.task, args.config, src, snk)
    library = options.open_library(args)
    variant = "unsegmented" if args.unsegmented else "segmented"
    skill = _skill(args, library, variant)
    if args.robot:
        return _run_remote(args, scene, reproduction.provider(library, args.unsegmented), skill)
    report = reproduce(args.task, scene, reproduction.provider(library, args.unsegmented), skill, config=args.config,
                       perception=args.perception, log_path=args.log, watch=args.watch, video=args.video,
                       planner=reproduction.planner(args.speed), plan=args.plan)
    if args.json:
        print(json.dumps(report.as_dict(), indent=1))
    else:
        for s in report.steps:
            print(f"  {s['name']:<12} {s['status']:<8} {s['duration_s']:6.2f} s  plan {s['plan_ms']:6.1f} ms  {s['reason']}")
        print(HEADER)
        print(row(report))
        print(reproduction.cycle_line(report))
        for r in report.reasons:
            print(f"  - {r}")
    return 0 if report.success else 1


def _run_remote(args: argparse.Namespace, scene, segments, skill: str) -> int:
    """``--robot NAME``: the run against a robot served over zenoh (:mod:`handloop.executive.bridge.run`)."""
    import signal

    from handloop.executive.bridge.keys import check_name
    from handloop.executive.bridge.link import DEFAULT_ENDPOINT, open_session
    from handloop.executive.bridge.run import run_remote
    from handloop.sim.configurations import SINK, SOURCE

    if args.video:
        raise UsageError("--video needs the in-process sim; run it with the sim server's camera instead")
    if not 0.0 < args.stale_after <= 10.0:
        raise UsageError(f"--stale-after must be in (0, 10] s, got {args.stale_after:g}")
    try:
        check_name(args.robot)
    except ValueError as e:
        raise UsageError(f"--robot: {e}") from None

    def interrupt(*_):
        raise KeyboardInterrupt  # SIGTERM halts the tree (stopping the robot) like Ctrl-C

    signal.signal(signal.SIGTERM, interrupt)
    obj = args.object or BLOCK
    connect = args.connect or ([] if args.zenoh_config else [DEFAULT_ENDPOINT])
    session = open_session((), connect, args.zenoh_config)
    try:
        report = run_remote(session, args.robot, args.task, scene, segments, skill,
                            {"source": SOURCE, "sink": SINK, "object": obj}, perception=args.perception, log_path=args.log,
                            watch=args.watch, stale_after=args.stale_after, speed=args.speed, plan=args.plan)
    finally:
        session.close()
    if args.json:
        print(json.dumps(report.as_dict(), indent=1))
    else:
        for s in report.run.steps:
            print(f"  {s['name']:<12} {s['status']:<8} {s['duration_s']:6.2f} s  plan {s['plan_ms']:6.1f} ms  {s['reason']}")
        verdict = report.verdict
        print(f"{args.task} on robot {args.robot}: {'success' if report.success else 'FAILED'}"
              f" ({'judged by the sim' if verdict else 'no judge answered'}, {report.run.duration_s:.1f} s)")
        for r in report.reasons:
            print(f"  - {r}")
    return 0 if report.success else 1
