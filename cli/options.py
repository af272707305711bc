"""Options several commands share, spelled and explained once."""

from __future__ import annotations

import argparse
from pathlib import Path

from handloop.cli.errors import CommandError, UsageError
from handloop.sim.styles import STYLES

STYLE_NAMES = (*STYLES, "random")
"""Every teacher style a ``--styles`` option takes (:mod:`sim.styles`)."""


def seed(text: str) -> int:
    """An argparse type for seeds: a whole number >= 0 (numpy's generators take no other)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {value}")
    return value


def objects(text: str) -> int:
    """An argparse type for ``--objects``: how many blocks a loop task's source holds, 1 to
    :data:`~handloop.sim.configurations.MAX_OBJECTS` (the one check of every command that takes it)."""
    from handloop.sim.configurations import MAX_OBJECTS

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number 1-{MAX_OBJECTS}, got {text!r}") from None
    if not 1 <= value <= MAX_OBJECTS:
        raise argparse.ArgumentTypeError(f"must be 1-{MAX_OBJECTS}, got {value}")
    return value


def check_styles(styles: list[str]) -> None:
    """Refuse a ``--styles`` list naming a teacher style there is not."""
    unknown = [s for s in styles if s not in STYLE_NAMES]
    if unknown:
        raise UsageError(f"--styles: no teacher style {unknown[0]!r} (styles: {', '.join(STYLE_NAMES)})")


def library(parser: argparse.ArgumentParser) -> None:
    """``--library DB``: which skill library file to use."""
    from handloop.skills.library import default_library_path

    parser.add_argument("--library", metavar="DB", help=f"skill library file (default: {default_library_path()}, or HANDLOOP_LIBRARY)")


def json_output(parser: argparse.ArgumentParser, what: str = "the result") -> None:
    """``--json``: machine-readable output on stdout."""
    parser.add_argument("--json", action="store_true", help=f"print {what} as JSON")


def check_writable(**outputs: str | None) -> None:
    """Refuse an output file (``--log``, ``--video``, ...) whose folder does not exist, before any work."""
    for option, path in outputs.items():
        folder = Path(path).parent if path else None
        if folder is not None and not folder.is_dir():
            why = "is not a folder" if folder.exists() else "does not exist"
            raise CommandError(f"--{option} {path}: folder {folder} {why}")


def open_library(args: argparse.Namespace):
    """The skill library ``--library`` names: a file, or ``zenoh:NAME``, the library another
    executive serves read-only (fetched and checked now, over ``--connect`` / ``--zenoh-config``)."""
    from handloop.skills.library import SkillLibrary
    from handloop.skills.remote import RemoteLibrary, remote_name

    try:
        name = remote_name(args.library)
    except ValueError as e:
        raise CommandError(f"--library {args.library}: {e}") from None
    if name is None:
        return SkillLibrary(args.library)
    from handloop.executive.bridge.link import DEFAULT_ENDPOINT, open_session

    zenoh_config = getattr(args, "zenoh_config", None)
    connect = getattr(args, "connect", None) or ([] if zenoh_config else [DEFAULT_ENDPOINT])
    session = open_session((), connect, zenoh_config)
    try:
        return RemoteLibrary.snapshot(session, name)
    finally:
        session.close()


def plan(parser: argparse.ArgumentParser) -> None:
    """``--plan inline|worker``: where steps plan (:mod:`handloop.executive.plan_worker`)."""
    parser.add_argument("--plan", choices=("inline", "worker"),
                        help="where each step plans its motion: 'worker', in a thread while the tree keeps ticking, with the next "
                             "rule planned ahead during the motion (default on the wall clock: a robot over zenoh); 'inline', "
                             "inside the step's first tick (default in the lock-step sim, where it costs no robot time and "
                             "keeps runs reproducible); docs/speed.md")


def speed(parser: argparse.ArgumentParser) -> None:
    """``--speed FACTOR|max``: how fast rules are reproduced (:mod:`handloop.executive.motion.pace`)."""

    def value(text: str) -> float:
        from handloop.executive.motion.pace import parse_speed  # the motion stack only when the option is given

        try:
            return parse_speed(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e).removeprefix("--speed ")) from None

    parser.add_argument("--speed", type=value, default=1.0, metavar="FACTOR|max",
                        help="pace of the reproduction: 1 as taught (default), 2 twice as fast, 'max' as fast as the "
                             "robot's limits allow, slower near contacts and container walls (docs/speed.md)")


def loop_scene(parser: argparse.ArgumentParser) -> None:
    """``--objects`` and ``--layout-seed``: the blocks of a loop task's scene. The sim serving it
    and the executive driving it must agree (``sim serve`` and ``serve`` take the same)."""
    parser.add_argument("--objects", type=objects, metavar="N", help="loop tasks (empty_crate, ...): blocks in the source (1-9, default 3)")
    parser.add_argument("--layout-seed", type=seed, metavar="S",
                        help="loop tasks: the seed of the blocks' poses (default 0; a single-object cell's one block stands where its task kind has it)")


def loop_scene_of(task: str, config: int | None, args: argparse.Namespace):
    """The scene of loop task ``task`` in ``config`` with ``--objects`` blocks laid out by
    ``--layout-seed``; None when ``task`` is no loop task, which refuses both options (its one
    block stands where the task kind has it: nothing to count or lay out)."""
    from handloop.sim.configurations import LOOP_TASKS, objects_scene

    if task not in LOOP_TASKS:
        given = next((o for o, v in (("--objects", args.objects), ("--layout-seed", args.layout_seed)) if v is not None), None)
        if given:
            raise UsageError(f"{given} goes with a loop task ({', '.join(LOOP_TASKS)}), not {task}")
        return None
    return objects_scene(config, 3 if args.objects is None else args.objects, args.layout_seed or 0, task)
