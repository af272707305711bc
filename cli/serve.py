"""``handloop serve``: the executive as a service for one robot, taking tasks from supervisors over zenoh.

It drives the robot that ``handloop sim serve`` (or a real driver) serves, through the bridge
(docs/protocol.md), and answers the task protocol on ``handloop/NAME/task/...`` (the same page,
"The supervisor's task protocol"); ``handloop task`` is a client for it. Ctrl-C or SIGTERM stop
it: a running task is halted (the arm stops) and recorded failed "executive stopped"; queued
tasks wait in the task log for the next start.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from handloop.cli import options
from handloop.cli.errors import UsageError

NAME = "serve"
HELP = "run the executive as a service for robot NAME: tasks from supervisors over zenoh"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from handloop.executive.bridge.link import DEFAULT_ENDPOINT
    from handloop.service.server import DEFAULT_ENDPOINT as SUPERVISORS

    parser.add_argument("--robot", required=True, metavar="NAME", help="the robot to drive: its keys are handloop/NAME/...")
    options.library(parser)
    parser.add_argument("--scene", default="crate_to_crate", metavar="FILE|TASK",
                        help="the cell: a scene file (handloop.scene JSON), or a task kind whose sim scene the robot serves"
                             " (default crate_to_crate; a loop task, e.g. empty_crate, with --objects); where things stand comes from perception")
    parser.add_argument("--config", type=int, metavar="N", help="with a task kind as --scene: its configuration (layout only)")
    options.loop_scene(parser)
    parser.add_argument("--perception", choices=("truth", "camera"), default="truth",
                        help="where source and sink poses come from: the sim's ground truth, or the robot's camera")
    parser.add_argument("--trees", action="append", default=[], metavar="DIR",
                        help="a folder of further task trees (*.xml) requests may name (repeatable)")
    parser.add_argument("--queue-size", type=int, default=16, metavar="N", help="tasks that may wait (default 16)")
    parser.add_argument("--task-timeout", type=float, default=600.0, metavar="S", help="a task's time limit, pauses not counted (default 600)")
    parser.add_argument("--task-log", metavar="FILE", help="the SQLite task log (default: tasks-NAME.db next to the skill library)")
    parser.add_argument("--log-dir", metavar="DIR", help="write each task's transition log to DIR/TASK_ID.jsonl")
    parser.add_argument("--stale-after", type=float, default=0.1, metavar="S",
                        help="the robot is lost when its newest state is older than this (default 0.1)")
    parser.add_argument("--zenoh-config", metavar="FILE", help="a zenoh configuration file (json5); replaces the defaults below")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help=f"zenoh endpoint to connect to, the robot's (repeatable; default {DEFAULT_ENDPOINT})")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help=f"zenoh endpoint supervisors connect to (repeatable; default {SUPERVISORS})")
    options.speed(parser)
    options.plan(parser)
    parser.add_argument("--duration", type=float, metavar="S", help="stop serving after this many seconds (default: until Ctrl-C or SIGTERM)")
    parser.add_argument("--no-teach-in", action="store_true",
                        help="reject a request whose skill is missing, instead of letting it wait for a teach-in over zenoh (docs/teach-in.md)")
    parser.add_argument("--share-library", action="store_true",
                        help="serve the skill library read-only on handloop/NAME/library/... (others use it with --library zenoh:NAME)")


def scene_of(args: argparse.Namespace):
    """The cell's scene (``--scene``): a scene file, or the sim's scene of a task kind in ``--config``
    (of a loop task: with ``--objects`` blocks laid out by ``--layout-seed``, as ``sim serve`` has them)."""
    from handloop.executive.scene import Scene
    from handloop.sim.configurations import TASKS, scene_for

    spec, config = args.scene, args.config
    loop = options.loop_scene_of(spec, config, args)
    if loop is not None:
        return loop
    if spec in TASKS:
        return scene_for(spec, config)
    if config is not None:
        raise UsageError("--config goes with a task kind as --scene, not a scene file")
    return Scene.load(spec)


def loop_kinds() -> dict:
    """The loop tasks this executive runs (empty_crate, empty_box, empty_shelf), each with the
    transfer it repeats and the id of the object the sim's cells teach it with (where that object
    stood, and its size, the skill records)."""
    from handloop.service.admission import LoopKind
    from handloop.sim.configurations import BLOCK, LOOP_TASKS

    return {name: LoopKind(transfer, BLOCK) for name, transfer in LOOP_TASKS.items()}


def library_opener(spec: str | None, session=None):
    """How each of the service's threads opens the skill library ``--library`` names (a file,
    or ``zenoh:NAME``: another executive's, read-only, fetched and checked on every open)."""
    from handloop.skills.library import SkillLibrary
    from handloop.skills.remote import RemoteLibrary, remote_name

    try:
        remote = remote_name(spec)
    except ValueError as e:
        raise UsageError(f"--library {spec}: {e}") from None
    if remote is not None:
        return lambda: RemoteLibrary(session, remote)
    SkillLibrary(spec).close()  # refused here, before serving, if it cannot be used
    return lambda: SkillLibrary(spec)


def task_log_path(args: argparse.Namespace) -> Path:
    """``--task-log``, else ``tasks-<robot>.db`` in the skill library's folder."""
    from handloop.skills.library import default_library_path

    if args.task_log:
        return Path(args.task_log)
    library = Path(args.library) if args.library else default_library_path()
    return library.parent / f"tasks-{args.robot}.db"


def run(args: argparse.Namespace) -> int:
    from handloop.executive.bridge.keys import check_name
    from handloop.executive.bridge.link import DEFAULT_ENDPOINT, open_session
    from handloop.executive.bridge.run import RemoteCell
    from handloop.service.admission import TreeCatalog
    from handloop.service.runner import TaskService
    from handloop.service.server import DEFAULT_ENDPOINT as SUPERVISORS
    from handloop.service.server import ServiceServer
    from handloop.service.tasklog import TaskLog
    from handloop.skills.remote import remote_name

    try:
        check_name(args.robot)
    except ValueError as e:
        raise UsageError(f"--robot: {e}") from None
    if args.queue_size < 1:
        raise UsageError(f"--queue-size must be at least 1, got {args.queue_size}")
    if not 0.0 < args.stale_after <= 10.0:
        raise UsageError(f"--stale-after must be in (0, 10] s, got {args.stale_after:g}")
    if not args.task_timeout > 0:
        raise UsageError(f"--task-timeout must be positive, got {args.task_timeout:g}")
    if args.log_dir and not Path(args.log_dir).is_dir():
        raise UsageError(f"--log-dir {args.log_dir}: not a folder")
    scene = scene_of(args)
    catalog = TreeCatalog([Path(d) for d in args.trees])
    if args.share_library and remote_name(args.library) is not None:
        raise UsageError("--share-library serves a library file, not another executive's (--library zenoh:...)")
    if remote_name(args.library) is None:
        library_opener(args.library)  # refused here, before serving, if it cannot be used
    log = TaskLog(task_log_path(args))
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    connect = args.connect or ([] if args.zenoh_config else [DEFAULT_ENDPOINT])
    listen = args.listen or ([] if args.zenoh_config else [SUPERVISORS])
    session = open_session(listen, connect, args.zenoh_config)
    shared = None
    try:
        from handloop.service.teach import Taught, TeachInError
        from handloop.skills.library import default_library_path
        from handloop.skills.remote import LibraryServer
        from handloop.skills.teach_in import StreamTeachIn

        library = library_opener(args.library, session)
        if args.share_library:
            shared = LibraryServer(session, args.robot, args.library or default_library_path())
        teach_in = None if args.no_teach_in else StreamTeachIn(library, error=TeachInError, taught=Taught)
        server = ServiceServer(session, args.robot)
        service = TaskService(args.robot, scene, lambda: RemoteCell(session, args.robot, scene, perception=args.perception,
                                                                      stale_after=args.stale_after, speed=args.speed, plan=args.plan),
                              library, log, server, catalog=catalog, queue_size=args.queue_size,
                              task_timeout=args.task_timeout, log_dir=Path(args.log_dir) if args.log_dir else None,
                              teach_in=teach_in, loops=loop_kinds() if args.perception == "truth" else None)
        server.serve(service)
        service.start()
        print(f"handloop serve: executive {service.executive_id} for robot {args.robot!r}, task log {log.path};"
              f" supervisors on {', '.join(listen) or args.zenoh_config}", file=sys.stderr, flush=True)
        t_end = time.monotonic() + args.duration if args.duration is not None else None
        while not stop.wait(0.2) and (t_end is None or time.monotonic() < t_end):
            pass
        service.stop()
        server.close()
        if shared is not None:
            shared.close()
    finally:
        log.close()
        session.close()
    return 0
