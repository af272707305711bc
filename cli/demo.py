"""``handloop demo``: the closed loop of the paper's Figure 6, in the sim.

The scripted teacher demonstrates the task once in configuration 1, the demonstration is
segmented and learned into the skill library, and the skill is reproduced in the paper's
configurations, each judged by physics.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from handloop.cli import objects_demo, options, reproduction
from handloop.cli.errors import UsageError
from handloop.cli.reproduction import HEADER, row, say
from handloop.sim.configurations import CONFIGURATIONS, LOOP_TASKS, MAX_OBJECTS, TASKS

NAME = "demo"
HELP = "teach, learn and reproduce a task in the sim (the main job)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default="crate_to_crate", choices=(*TASKS, "all", *LOOP_TASKS),
                        help="task kind to teach and reproduce, or 'all' three (default crate_to_crate); "
                             "empty_crate, empty_box, empty_shelf: teach one transfer and empty the source of --objects blocks")
    parser.add_argument("--objects", type=options.objects, default=None, metavar="N",
                        help=f"loop tasks: blocks in the source, 1-{MAX_OBJECTS} (default 6, or as many as the source "
                             "holds when fewer: a box 3, the shelf 3), placed by --layout-seed")
    parser.add_argument("--config", default="all", help="configuration 1-8 or 'all' (default)")
    parser.add_argument("--seed", type=options.seed, default=0,
                        help="seed of the teacher's human timing and tremor (and of a 'random' --style; default 0)")
    parser.add_argument("--style", default="scripted", choices=options.STYLE_NAMES,
                        help="the teacher's style (docs/teacher.md); 'random' draws every parameter with --seed "
                             "(default scripted)")
    reproduction.add_arguments(parser)
    objects_demo.add_arguments(parser)


def _configs(text: str) -> tuple[int, ...]:
    configs = tuple(sorted(CONFIGURATIONS))
    if text == "all":
        return configs
    if not text.isdigit() or int(text) not in configs:
        raise UsageError(f"--config must be 1-8 or 'all', got {text!r}")
    return (int(text),)


def _demo_task(task: str, configs: tuple[int, ...], library, args: argparse.Namespace) -> list:
    """Teach ``task`` once, then reproduce it in each configuration; the run reports."""
    from handloop.sim.configurations import scene_for
    from handloop.sim.session import reproduce
    from handloop.sim.teacher import TeachError

    with tempfile.TemporaryDirectory() as tmp:
        try:
            skills = reproduction.teach_and_learn(task, library, args.seed, Path(tmp), args.style)
        except TeachError as e:
            say(f"handloop demo: teach-in of {task} failed: {e}")  # the other task kinds still run
            return []
    skill = skills["unsegmented" if args.unsegmented else "segmented"]
    reports = []
    for i, k in enumerate(configs, 1):
        stem = f"_{task}_config{k}"
        video = str(Path(args.video).with_suffix("")) + f"{stem}.mp4" if args.video else None
        log = str(Path(args.log).with_suffix("")) + f"{stem}.jsonl" if args.log else None
        r = reproduce(task, scene_for(task, k), reproduction.provider(library, args.unsegmented), skill, config=k,
                      perception=args.perception, log_path=log, video=video, planner=reproduction.planner(args.speed))
        reports.append(r)
        say(f"run {i}/{len(configs)}: {task} configuration {k}: {'success' if r.success else 'FAILED'}"
            f" ({r.wall_s:.1f} s wall, {r.duration_s:.1f} s sim; {reproduction.cycle_line(r)})")
    return reports


def run(args: argparse.Namespace) -> int:
    from handloop.skills.library import SkillLibrary

    configs = _configs(args.config)
    options.check_writable(log=args.log, video=args.video)
    if args.task in LOOP_TASKS:
        if args.video or args.unsegmented:
            raise UsageError(f"--task {args.task} runs without video, with segmented skills only")
        return objects_demo.run(args, configs, SkillLibrary(args.library))
    loop_only = [name for name, given in (("--objects", args.objects is not None), ("--layout-seed", args.layout_seed is not None),
                                          ("--stack", args.stack != "never"), ("--small-sink", args.small_sink)) if given]
    if loop_only:
        raise UsageError(f"{', '.join(loop_only)}: only for a loop task ({', '.join(LOOP_TASKS)}), not for {args.task}")
    tasks = TASKS if args.task == "all" else (args.task,)
    library = SkillLibrary(args.library)
    results = {task: _demo_task(task, configs, library, args) for task in tasks}
    if args.json:
        print(json.dumps([r.as_dict() for rs in results.values() for r in rs], indent=1))
    else:
        for task, reports in results.items():
            if not reports:
                print(f"\n{task}: not taught (see the message above)")
                continue
            print(f"\n{task}: taught in configuration 1, reproduced in {len(reports)} configuration(s)")
            print(HEADER)
            for r in reports:
                print(row(r))
            ok = sum(r.success for r in reports)
            print(f"{ok}/{len(reports)} succeeded ({100.0 * ok / len(reports):.0f} %)")
            print(reproduction.cycle_summary(reports, args.speed))
    return 0 if all(rs and all(r.success for r in rs) for rs in results.values()) else 1
