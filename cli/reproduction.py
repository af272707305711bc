"""What ``handloop run`` and ``handloop demo`` share: the sim run's options, the teach-in, the table."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from handloop.cli import options

HEADER = ("cfg  ok   source x      y    yaw    sink x      y    yaw  steps   plan ms  sim s  why not\n"
          "---  ---  ------------------------  ------------------------  -----  --------  ------  -------")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of a reproduction in the sim."""
    options.library(parser)
    options.json_output(parser)
    parser.add_argument("--perception", choices=("truth", "camera"), default="truth",
                        help="where source and sink poses come from: sim ground truth, or ArUco markers in the sim camera")
    parser.add_argument("--log", metavar="FILE", help="write the transition log (JSON lines) here; see handloop replay")
    parser.add_argument("--video", metavar="OUT.mp4", help="render the run offscreen into a movie")
    parser.add_argument("--unsegmented", action="store_true", help="reproduce with the paper's unsegmented baseline (one DMP over the task)")
    options.speed(parser)


def say(msg: str) -> None:
    """Progress on stderr (stdout stays clean for ``--json``)."""
    print(msg, file=sys.stderr, flush=True)


def provider(library, unsegmented: bool):
    """Where the tree's segments come from: the learned skill, or the unsegmented baseline."""
    from handloop.skills.reproduce import LibraryProvider
    from handloop.skills.unsegmented import UnsegmentedProvider

    return UnsegmentedProvider(library) if unsegmented else LibraryProvider(library)


def teach_and_learn(task: str, library, seed: int, workdir: Path, style: str = "scripted") -> dict[str, str]:
    """Demonstrate ``task`` once in configuration 1 in the teacher's ``style`` (:mod:`handloop.sim.styles`;
    ``random`` drawn with ``seed``), learn it, store it; skill ids by variant."""
    from handloop.sim.teacher import teach
    from handloop.skills.learn import learn_file

    demo_path = workdir / f"{task}.demo.json"
    t0 = time.perf_counter()
    who = "the scripted teacher" if style == "scripted" else f"the teacher in style {style}"
    say(f"teach: {who} demonstrates {task} in configuration 1 (seed {seed}) ...")
    teach(task, config=1, seed=seed, out=demo_path, style=style)
    say(f"teach: recorded {demo_path} in {time.perf_counter() - t0:.1f} s")
    learned = learn_file(demo_path)
    ids = library.add(learned.skill, learned.baseline)
    rules = ", ".join(f"{r.step} ({r.frame})" for r in learned.skill.rules)
    say(f"learn: {len(learned.skill.rules)} rules: {rules}")
    say(f"learn: stored skill {ids[0]} (and its unsegmented baseline {ids[1]}) in {library.path}")
    return {"segmented": str(ids[0]), "unsegmented": str(ids[1])}


def row(r) -> str:
    """One run as a line of the results table under :data:`HEADER`."""
    done = sum(s["status"] == "SUCCESS" for s in r.steps)
    why = "" if r.success else (r.reasons[0] if r.reasons else "")
    return (f"{r.config if r.config is not None else '-':>3}  {'yes' if r.success else 'NO ':<3}  "
            f"{r.source_pose[0]:6.3f} {r.source_pose[1]:6.3f} {r.source_pose[2]:6.1f}  "
            f"{r.sink_pose[0]:6.3f} {r.sink_pose[1]:6.3f} {r.sink_pose[2]:6.1f}  "
            f"{done:>2}/{len(r.steps):<2}  {r.plan_ms:8.1f}  {r.duration_s:6.2f}  {why}")


def planner(speed: float):
    """The step planner of a reproduction at ``speed`` (``--speed``)."""
    from handloop.executive.planning import WorldStepPlanner

    return WorldStepPlanner(speed=speed)


def cycle_line(r) -> str:
    """One run's cycle time against its time-optimal floor (:mod:`handloop.executive.motion.floor`)."""
    c = r.cycle or {}
    if "floor_s" not in c:
        return f"cycle {r.duration_s:.2f} s"
    return (f"cycle {c['cycle_s']:.2f} s, floor {c['floor_s']:.2f} s (arm {c['arm_s']:.2f} + gripper {c['gripper_s']:.2f}), "
            f"ratio {c['ratio']:.2f}, {c['picks_per_hour']:.0f} picks/h")


def cycle_summary(reports: list, speed: float) -> str:
    """The cycle figures over runs: median cycle, floor and ratio, picks per hour of robot time."""
    import numpy as np

    from handloop.executive.motion.pace import describe_speed

    cyc = [r.cycle for r in reports if r.cycle and "floor_s" in r.cycle]
    robot_s = sum(r.duration_s for r in reports)
    picks = sum(r.success for r in reports)
    pph = 3600.0 * picks / robot_s if robot_s > 0 else 0.0
    if not cyc:
        return f"speed {describe_speed(speed)}: {picks} picks in {robot_s:.1f} s of robot time, {pph:.0f} picks/h"
    ratio = [c["ratio"] for c in cyc]
    return (f"speed {describe_speed(speed)}: cycle median {np.median([c['cycle_s'] for c in cyc]):.2f} s, floor median "
            f"{np.median([c['floor_s'] for c in cyc]):.2f} s, ratio median {np.median(ratio):.2f} (max {max(ratio):.2f}); "
            f"{picks} picks in {robot_s:.1f} s of robot time: {pph:.0f} picks/h")
