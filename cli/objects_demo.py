"""``handloop demo --task empty_crate|empty_box|empty_shelf``: one taught transfer, then the source
emptied block by block.

The scripted teacher (in ``--style``, with ``--seed``) demonstrates the loop task's transfer
(crate_to_crate, box_to_box, shelf_to_crate) once in configuration 1; it is learned into the skill
library, and the loop task's tree (``trees/<task>.xml``) replays it for every block of a scene
drawn from ``--layout-seed`` (default ``--seed``) in each configuration, judged block by block by
physics. ``--stack`` lets it set blocks on top of those in the sink.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from handloop.cli import options, reproduction
from handloop.cli.reproduction import say

STANDARD_SINK = (0.20, 0.16, 0.06)  # the standard crate: 3 places side by side


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The loop tasks' options of ``handloop demo``."""
    parser.add_argument("--stack", default="never", choices=("never", "when_full", "always"),
                        help="loop tasks: set blocks on top of those in the sink (two high): never (default), "
                             "when_full (once no floor place is free), always (on top first)")
    parser.add_argument("--layout-seed", type=options.seed, default=None, metavar="S",
                        help="loop tasks: seed of the blocks' layout in the source, apart from the teacher's "
                             "(default: --seed)")
    parser.add_argument("--small-sink", action="store_true",
                        help="loop tasks: the sink is the standard 20 x 16 cm crate (3 places side by side) "
                             "instead of the loop's 26 x 24 cm one")


def default_objects(task: str) -> int:
    """Blocks in the source when ``--objects`` is not given: 6, or fewer where the source has fewer slots."""
    from handloop.executive.grasp_footprint import GraspFootprint
    from handloop.executive.robot_model import PANDA
    from handloop.sim.configurations import LOOPS, SOURCE, objects_scene, slots

    scene = objects_scene(1, 1, 0, task)
    fp = GraspFootprint(scene.blocks[0].size[:2], PANDA.max_opening)
    return min(6, len(slots(scene.container(SOURCE), fp))) if task in LOOPS else 6


HEADER = ("cfg  moved  judged  sim s  s/object  picks/h  ended / failures\n"
          "---  -----  ------  -----  --------  -------  ----------------")


def fate(o: dict) -> str | None:
    """What became of an object that did not go straight into the sink (None: it did), for the table."""
    moved = o["status"] == "moved" and o["placed"]
    if moved and not o["failures"]:
        return None
    if moved:  # at a later attempt: what failed first, and what the recovery did
        first = o["failures"][0].split(": ", 1)[1]
        return f"{o['object']}: moved at attempt {o['attempts']} ({first}; {o['recovery'][0] if o['recovery'] else 'retried'})"
    return f"{o['object']}: {o['status']}, {o['reason'] or o['judged']}"


def row(r) -> str:
    """One run of the loop as a line under :data:`HEADER`."""
    n = len(r.objects)
    moved = sum(o["status"] == "moved" for o in r.objects)
    per = r.duration_s / r.moved if r.moved else float("nan")
    failures = [f for f in map(fate, r.objects) if f]
    # An object still waiting was never tried: the loop ended first, and why is what explains it.
    ended = [f"loop ended: {r.ended}"] if r.ended and any(o["status"] == "waiting" for o in r.objects) else []
    why = "; ".join(failures + r.reasons[:1] + ended) or (r.ended or "")
    return (f"{r.config:>3}  {moved:>2}/{n:<2}  {r.moved:>2}/{n:<2}  {r.duration_s:5.1f}  {per:8.1f}  "
            f"{3600.0 / per if r.moved else 0.0:7.0f}  {why}")


def camera_line(camera: dict | None) -> str:
    """The camera's object pose errors of a run (empty without the camera)."""
    if not camera or not camera["position_mm"]:
        return ""
    (pm, px), (ym, yx) = camera["position_mm"], camera["yaw_deg"]
    return (f"; camera: {camera['observations']} observations, {camera['estimates']} block poses, "
            f"error median/max {pm:.2f}/{px:.2f} mm, {ym:.2f}/{yx:.2f} deg")


def run(args: argparse.Namespace, configs: tuple[int, ...], library) -> int:
    from handloop.sim.configurations import LOOP_TASKS, objects_scene
    from handloop.sim.object_session import empty_source
    from handloop.sim.teacher import TeachError
    from handloop.skills.taught_object import taught_object

    transfer = LOOP_TASKS[args.task]
    n = args.objects if args.objects is not None else default_objects(args.task)
    layout = args.seed if args.layout_seed is None else args.layout_seed
    sink_inner = STANDARD_SINK if args.small_sink else None
    objects_scene(configs[0], n, layout, args.task, args.stack != "never", sink_inner)  # refused before teaching
    with tempfile.TemporaryDirectory() as tmp:
        try:
            skills = reproduction.teach_and_learn(transfer, library, args.seed, Path(tmp), args.style)
        except TeachError as e:
            say(f"handloop demo: teach-in of {transfer} failed: {e}")
            return 1
    skill = skills["segmented"]
    taught = taught_object(library.get(int(skill)))  # the object as the skill records it was taught
    reports = []
    for i, k in enumerate(configs, 1):
        log = str(Path(args.log).with_suffix("")) + f"_{args.task}_config{k}.jsonl" if args.log else None
        scene = objects_scene(k, n, layout, args.task, stack=args.stack != "never", sink_inner=sink_inner)
        r = empty_source(scene, reproduction.provider(library, False), skill, taught, task=args.task, stack=args.stack,
                         config=k, log_path=log, perception=args.perception)
        reports.append(r)
        say(f"run {i}/{len(configs)}: {args.task} configuration {k}: {r.moved}/{len(r.objects)} blocks in the sink"
            f" ({r.wall_s:.1f} s wall, {r.duration_s:.1f} s sim){camera_line(r.camera)}")
    if args.json:
        print(json.dumps([r.as_dict() for r in reports], indent=1))
    else:
        stacking = "" if args.stack == "never" else f", stacking {args.stack}"
        teacher = f"teacher {args.style} seed {args.seed}"
        print(f"\n{args.task}: {n} blocks (layout seed {layout}{stacking}), one {transfer} transfer taught in configuration 1 "
              f"({teacher})"
              f"{', blocks and containers located by the camera' if args.perception == 'camera' else ''}")
        print(HEADER)
        for r in reports:
            print(row(r))
        moved, total = sum(r.moved for r in reports), sum(len(r.objects) for r in reports)
        sim_s = sum(r.duration_s for r in reports)
        print(f"{moved}/{total} blocks moved ({100.0 * moved / max(total, 1):.0f} %), "
              f"{sim_s / max(moved, 1):.1f} s per block, {3600.0 * moved / max(sim_s, 1e-9):.0f} picks/h (sim time)")
    return 0 if all(r.success for r in reports) else 1
