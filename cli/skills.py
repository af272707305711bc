"""``handloop skills list|show ID|export ID|remove ID``: the skill library."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from handloop.cli import options
from handloop.executive.geometry import planar_of
from handloop.cli.learn import rule_dict
from handloop.skills.library import SkillLibrary
from handloop.skills.rules import MotionPrimitive, Skill

NAME = "skills"
HELP = "list, show, export or remove learned skills"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="skills_action", metavar="ACTION", required=True)
    ls = actions.add_parser("list", help="list the skills in the library")
    options.library(ls)
    options.json_output(ls, "the list")
    show = actions.add_parser("show", help="show one skill's rules, frames and errors")
    show.add_argument("id", type=int)
    options.library(show)
    options.json_output(show, "the skill")
    export = actions.add_parser("export", help="write one skill with its DMP parameters as JSON")
    export.add_argument("id", type=int)
    export.add_argument("--out", metavar="FILE", help="output file (default: stdout)")
    options.library(export)
    remove = actions.add_parser("remove", help="remove one skill")
    remove.add_argument("id", type=int)
    options.library(remove)


def run(args: argparse.Namespace) -> int:
    return {"list": _list, "show": _show, "export": _export, "remove": _remove}[args.skills_action](args)


def _list(args: argparse.Namespace) -> int:
    with SkillLibrary(args.library) as lib:
        rows = lib.summaries()
        if args.json:
            print(json.dumps([r.to_dict() for r in rows], indent=2))
            return 0
        if not rows:
            print(f"no skills in {lib.path}")
            return 0
        print(f"{'id':>4} {'variant':<11} {'task':<15} {'source -> sink':<16} {'object':<10} {'rules':>5}  {'learned':<25} demo")
        for r in rows:
            route = f"{r.key.source_kind} -> {r.key.sink_kind}"
            print(f"{r.id:>4} {r.variant:<11} {r.key.task_kind:<15} {route:<16} {r.key.object:<10} {len(r.steps):>5}  "
                  f"{r.learned_at:<25} {Path(r.demo_path).name}")
    return 0


def _show_dict(sk: Skill) -> dict[str, Any]:
    d = sk.to_dict()
    d["rules"] = [rule_dict(r) for r in sk.rules]
    return d


def _show(args: argparse.Namespace) -> int:
    with SkillLibrary(args.library) as lib:
        sk = lib.get(args.id)
    if args.json:
        print(json.dumps(_show_dict(sk), indent=2))
        return 0
    p = sk.provenance
    print(sk.describe())
    print(f"  objects: {sk.task.object_id} {tuple(sk.task.object_size)} from {sk.task.source_id} to {sk.task.sink_id}")
    print(f"  learned {p.learned_at} from {p.demo_path} (sha256 {p.demo_sha256[:12]}), {p.segmentation} segmentation")
    print(f"  taught object: {_taught_pose(sk)}")
    if sk.variant == "segmented":
        print("  groups: " + "; ".join(f"Pi_{g} = {' + '.join(s) if s else '-'}" for g, s in sk.groups().items()))
    print(f"  {'rule':<12} {'frame':<6} {'t_start':>8} {'t_end':>8}  parts")
    for r in sk.rules:
        parts = ", ".join(
            f"{n} ({p.samples} samples, {p.duration:.2f} s, {p.error_mm:.2f} mm, {p.error_deg:.2f} deg)"
            if isinstance(p, MotionPrimitive) else f"{n} {p.kind} {p.width * 1000:.0f} mm" for n, p in zip(r.part_names(), r.parts)
        )
        print(f"  {r.step:<12} {r.frame:<6} {r.t_start:>7.2f}s {r.t_end:>7.2f}s  {parts}")
    return 0


def _taught_pose(sk: Skill) -> str:
    """Where the skill's demonstration grasped its object, for a line of ``skills show``."""
    tp = sk.taught_pose
    if tp is None:
        return "not recorded (an object loop cannot repeat this skill; teach it again)"
    x, y, yaw = planar_of(tp.T_source_object)
    return (f"grasped at x {x * 1000:.1f} y {y * 1000:.1f} z {tp.T_source_object[2, 3] * 1000:.1f} mm, yaw {np.degrees(yaw):.1f} deg"
            f" in the source ({tp.seen_by or 'seen by ?'})")


def _export(args: argparse.Namespace) -> int:
    options.check_writable(out=args.out)
    with SkillLibrary(args.library) as lib:
        sk = lib.get(args.id)
    text = json.dumps(sk.to_dict(), indent=1) + "\n"
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def _remove(args: argparse.Namespace) -> int:
    with SkillLibrary(args.library) as lib:
        lib.remove(args.id)
        print(f"removed skill {args.id} from {lib.path}")
    return 0
