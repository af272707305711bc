"""``handloop run``, ``handloop demo`` and ``handloop teach``: the sim's commands.

``demo`` is the closed loop of the paper's Figure 6: the scripted teacher demonstrates the task
once in configuration 1, the demonstration is segmented and learned into the skill library, and
the skill is reproduced in the paper's configurations, each judged by physics.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from handloop.executive.scene import SceneError
from handloop.sim.configurations import BLOCK, TASK_KINDS, TASKS, parse_pose, scene_for

CONFIGS = tuple(range(1, 9))


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--library", metavar="DB", help="skill library file (default: the user data dir's handloop/skills.db)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--perception", choices=("truth", "camera"), default="truth",
                   help="where source and sink poses come from: sim ground truth, or ArUco markers in the sim camera")
    p.add_argument("--log", metavar="FILE", help="write the transition log (JSON lines) here; see handloop replay")
    p.add_argument("--video", metavar="OUT.mp4", help="render the run offscreen into a movie")
    p.add_argument("--unsegmented", action="store_true", help="reproduce with the paper's unsegmented baseline (one DMP over the task)")


def add_run_arguments(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="reproduce a learned task in the sim")
    p.add_argument("--task", required=True, choices=TASKS)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--config", type=int, choices=CONFIGS, help="one of the paper's configurations (default 1)")
    p.add_argument("--source-pose", metavar="X,Y,YAW_DEG", help="place the source here instead (metres, degrees, world frame)")
    p.add_argument("--sink-pose", metavar="X,Y,YAW_DEG", help="place the sink here instead")
    p.add_argument("--watch", action="store_true", help="show the live tree with statuses while it runs")
    p.add_argument("--teach", action="store_true", help="if no skill is known, teach it in first (scripted teacher, config 1)")
    _common(p)


def add_demo_arguments(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="teach, learn and reproduce a task in the sim (the main job)")
    p.add_argument("--task", default="crate_to_crate", choices=(*TASKS, "all"),
                   help="task kind to teach and reproduce, or 'all' three (default crate_to_crate)")
    p.add_argument("--config", default="all", help="configuration 1-8 or 'all' (default)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scripted teacher's human timing and tremor")
    _common(p)


def add_teach_arguments(sub: argparse._SubParsersAction) -> None:
    from handloop.sim.teach_command import add_teach_arguments as add

    add(sub)


def run_teach(args: argparse.Namespace) -> int:
    from handloop.sim.teach_command import run_teach as run

    return run(args)


def _library(path: str | None):
    from handloop.skills.library import SkillLibrary

    return SkillLibrary(path)


def _provider(library, unsegmented: bool):
    from handloop.skills.reproduce import LibraryProvider
    from handloop.skills.unsegmented import UnsegmentedProvider

    return UnsegmentedProvider(library) if unsegmented else LibraryProvider(library)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _check_outputs(args: argparse.Namespace) -> str | None:
    """Why an output file (--log, --video) cannot be written, before any work is done."""
    for option in ("log", "video"):
        path = getattr(args, option, None)
        if path and not Path(path).parent.exists():
            return f"--{option} {path}: folder {Path(path).parent} does not exist"
    return None


def _teach_and_learn(task: str, library, seed: int, workdir: Path) -> dict[str, str]:
    """Demonstrate ``task`` once in configuration 1, learn it, store it; skill ids by variant."""
    from handloop.sim.teacher import teach
    from handloop.skills.learn import learn_file

    demo_path = workdir / f"{task}.demo.json"
    t0 = time.perf_counter()
    _say(f"teach: the scripted teacher demonstrates {task} in configuration 1 ...")
    teach(task, config=1, seed=seed, out=demo_path)
    _say(f"teach: recorded {demo_path} in {time.perf_counter() - t0:.1f} s")
    learned = learn_file(demo_path)
    ids = library.add(learned.skill, learned.baseline)
    rules = ", ".join(f"{r.step} ({r.frame})" for r in learned.skill.rules)
    _say(f"learn: {len(learned.skill.rules)} rules: {rules}")
    _say(f"learn: stored skill {ids[0]} (and its unsegmented baseline {ids[1]}) in {library.path}")
    return {"segmented": str(ids[0]), "unsegmented": str(ids[1])}


def _row(r) -> str:
    done = sum(s["status"] == "SUCCESS" for s in r.steps)
    why = "" if r.success else (r.reasons[0] if r.reasons else "")
    return (f"{r.config if r.config is not None else '-':>3}  {'yes' if r.success else 'NO ':<3}  "
            f"{r.source_pose[0]:6.3f} {r.source_pose[1]:6.3f} {r.source_pose[2]:6.1f}  "
            f"{r.sink_pose[0]:6.3f} {r.sink_pose[1]:6.3f} {r.sink_pose[2]:6.1f}  "
            f"{done:>2}/{len(r.steps):<2}  {r.plan_ms:8.1f}  {r.duration_s:6.2f}  {why}")


HEADER = ("cfg  ok   source x      y    yaw    sink x      y    yaw  steps   plan ms  sim s  why not\n"
          "---  ---  ------------------------  ------------------------  -----  --------  ------  -------")


def run_run(args: argparse.Namespace) -> int:
    from handloop.sim.session import reproduce
    from handloop.sim.teacher import TeachError
    from handloop.skills.library import LibraryError, NoSkill

    if args.config is not None and (args.source_pose or args.sink_pose):
        _say("handloop run: give either --config or --source-pose/--sink-pose, not both")
        return 2
    problem = _check_outputs(args)
    if problem:
        _say(f"handloop run: {problem}")
        return 1
    try:
        src = parse_pose(args.source_pose, "--source-pose") if args.source_pose else None
        snk = parse_pose(args.sink_pose, "--sink-pose") if args.sink_pose else None
        scene = scene_for(args.task, args.config, src, snk)
        library = _library(args.library)
    except (SceneError, LibraryError) as e:
        _say(f"handloop run: {e}")
        return 1
    src_kind, snk_kind = TASK_KINDS[args.task]
    variant = "unsegmented" if args.unsegmented else "segmented"
    try:
        skill = str(library.lookup(args.task, src_kind, snk_kind, BLOCK, variant).id)
    except NoSkill as e:
        if not args.teach:
            _say(f"handloop run: {e} (run with --teach, or: handloop teach --task {args.task} --out D.json && handloop learn D.json)")
            return 1
        try:
            with tempfile.TemporaryDirectory() as tmp:
                skill = _teach_and_learn(args.task, library, 0, Path(tmp))[variant]
        except TeachError as e:
            _say(f"handloop run: teach-in of {args.task} failed: {e}")
            return 1
    report = reproduce(args.task, scene, _provider(library, args.unsegmented), skill, config=args.config,
                       perception=args.perception, log_path=args.log, watch=args.watch, video=args.video)
    if args.json:
        print(json.dumps(report.as_dict(), indent=1))
    else:
        for s in report.steps:
            print(f"  {s['name']:<12} {s['status']:<8} {s['duration_s']:6.2f} s  plan {s['plan_ms']:6.1f} ms  {s['reason']}")
        print(HEADER)
        print(_row(report))
        for r in report.reasons:
            print(f"  - {r}")
    return 0 if report.success else 1


def _demo_task(task: str, configs: tuple[int, ...], library, args: argparse.Namespace) -> list:
    """Teach ``task`` once, then reproduce it in each configuration; the run reports."""
    from handloop.sim.session import reproduce
    from handloop.sim.teacher import TeachError

    with tempfile.TemporaryDirectory() as tmp:
        try:
            skills = _teach_and_learn(task, library, args.seed, Path(tmp))
        except TeachError as e:
            _say(f"handloop demo: teach-in of {task} failed: {e}")
            return []
    skill = skills["unsegmented" if args.unsegmented else "segmented"]
    reports = []
    for i, k in enumerate(configs, 1):
        stem = f"_{task}_config{k}"
        video = str(Path(args.video).with_suffix("")) + f"{stem}.mp4" if args.video else None
        log = str(Path(args.log).with_suffix("")) + f"{stem}.jsonl" if args.log else None
        r = reproduce(task, scene_for(task, k), _provider(library, args.unsegmented), skill, config=k,
                      perception=args.perception, log_path=log, video=video)
        reports.append(r)
        _say(f"run {i}/{len(configs)}: {task} configuration {k}: {'success' if r.success else 'FAILED'}"
             f" ({r.wall_s:.1f} s wall, {r.duration_s:.1f} s sim)")
    return reports


def run_demo(args: argparse.Namespace) -> int:
    configs = CONFIGS if args.config == "all" else (int(args.config),) if args.config.isdigit() else ()
    if not configs or any(k not in CONFIGS for k in configs):
        _say(f"handloop demo: --config must be 1-8 or 'all', got {args.config!r}")
        return 2
    from handloop.skills.library import LibraryError

    problem = _check_outputs(args)
    if problem:
        _say(f"handloop demo: {problem}")
        return 1
    tasks = TASKS if args.task == "all" else (args.task,)
    try:
        library = _library(args.library)
    except LibraryError as e:
        _say(f"handloop demo: {e}")
        return 1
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
                print(_row(r))
            ok = sum(r.success for r in reports)
            print(f"{ok}/{len(reports)} succeeded ({100.0 * ok / len(reports):.0f} %)")
    return 0 if all(rs and all(r.success for r in rs) for rs in results.values()) else 1
