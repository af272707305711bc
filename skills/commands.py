"""The ``learn``, ``skills`` and ``plot demo`` commands of the handloop CLI.

``add_arguments(subparsers)`` registers them on the CLI's subparsers; ``run(args)`` executes the
parsed command and returns the exit code. Every failure prints one line to stderr and returns 1.
Standalone: ``python -m skills.commands learn DEMO.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable, Sequence, TextIO

from .demonstration import Demonstration, DemonstrationError, GripperEvent
from .dmp import DMPError
from .learn import LearnResult, learn_file
from .library import LibraryError, NoSkill, SkillLibrary, default_library_path
from .rules import MotionPrimitive, LearnedSegment, Skill, SkillError
from .segmentation import Segmentation, SegmentationError, segment

COMMAND_ATTR = "_skills_command"
"""The attribute ``run`` dispatches on (set by the parsers registered here)."""

_ERRORS = (DemonstrationError, SegmentationError, LibraryError, NoSkill, SkillError, DMPError, OSError, ValueError)


def add_arguments(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``learn``, ``skills`` and ``plot`` on a CLI's subparsers."""
    learn = subparsers.add_parser("learn", help="segment demonstrations, fit DMPs, store the skills",
                                  description="Segment each demonstration into its rules, fit DMPs per rule in "
                                  "its frame, and store the skill (and the unsegmented baseline) in the library.")
    learn.add_argument("demos", nargs="+", metavar="DEMO", help="demonstration file (.json or .json.gz)")
    _library_option(learn)
    learn.add_argument("--json", action="store_true", help="print one JSON list instead of text")
    learn.add_argument("--auto-segment", action="store_true",
                       help="cut at automatic boundaries even where the teacher marked rules")
    learn.set_defaults(**{COMMAND_ATTR: "learn"})

    skills = subparsers.add_parser("skills", help="list, show, export or remove learned skills")
    actions = skills.add_subparsers(dest="skills_action", metavar="ACTION", required=True)
    ls = actions.add_parser("list", help="list the skills in the library")
    _library_option(ls)
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(**{COMMAND_ATTR: "skills list"})
    show = actions.add_parser("show", help="show one skill's rules, frames and errors")
    show.add_argument("id", type=int)
    _library_option(show)
    show.add_argument("--json", action="store_true")
    show.set_defaults(**{COMMAND_ATTR: "skills show"})
    export = actions.add_parser("export", help="write one skill with its DMP parameters as JSON")
    export.add_argument("id", type=int)
    export.add_argument("--out", metavar="FILE", help="output file (default: stdout)")
    _library_option(export)
    export.set_defaults(**{COMMAND_ATTR: "skills export"})
    remove = actions.add_parser("remove", help="remove one skill")
    remove.add_argument("id", type=int)
    _library_option(remove)
    remove.set_defaults(**{COMMAND_ATTR: "skills remove"})

    plot = subparsers.add_parser("plot", help="plot demonstrations")
    what = plot.add_subparsers(dest="plot_what", metavar="WHAT", required=True)
    demo = what.add_parser("demo", help="Figure 2 view (aligned at the grasp) and the demonstration coloured by rule")
    demo.add_argument("demos", nargs="+", metavar="DEMO")
    demo.add_argument("--out", required=True, metavar="FILE.png")
    demo.add_argument("--auto-segment", action="store_true", help="colour by automatic boundaries")
    demo.set_defaults(**{COMMAND_ATTR: "plot demo"})


def _library_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--library", metavar="DB", help=f"skill library file (default: {default_library_path()})")


def run(args: argparse.Namespace, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Execute a command parsed by the parsers of :func:`add_arguments`; returns the exit code."""
    out = out or sys.stdout
    err = err or sys.stderr
    command = getattr(args, COMMAND_ATTR, None)
    handler = _HANDLERS.get(command or "")
    if handler is None:
        print(f"handloop: unknown command {command!r}", file=err)
        return 2
    try:
        return handler(args, out, err)
    except _ERRORS as e:
        print(f"handloop {command}: {e}", file=err)
        return 1


def _open(args: argparse.Namespace) -> SkillLibrary:
    return SkillLibrary(args.library)


# ---------------------------------------------------------------- learn


def _part_label(p: MotionPrimitive | GripperEvent) -> str:
    return "motion" if isinstance(p, MotionPrimitive) else p.kind


def _rule_dict(r: Rule) -> dict[str, Any]:
    return {
        "step": r.step, "frame": r.frame, "parts": [_part_label(p) for p in r.parts],
        "part_names": r.part_names(), "samples": r.samples, "duration_s": round(r.duration, 4),
        "error_mm": round(r.error_mm, 4), "error_deg": round(r.error_deg, 4),
    }


def _learn_dict(path: str, res: LearnResult, library: Path) -> dict[str, Any]:
    whole = res.baseline.rules[0]
    return {
        "demo": path, "library": str(library), "skill_id": res.skill.id, "baseline_id": res.baseline.id,
        "key": str(res.skill.key), "segmentation": res.segmentation.method,
        "rules": [_rule_dict(r) for r in res.skill.rules],
        "groups": res.skill.groups(),
        "boundaries": [b.to_dict() for b in res.segmentation.boundaries],
        "baseline": {"samples": whole.samples, "duration_s": round(whole.duration, 4),
                     "error_mm": round(whole.error_mm, 4), "error_deg": round(whole.error_deg, 4)},
        "notes": res.segmentation.notes,
    }


def _print_learn(d: dict[str, Any], res: LearnResult, out: TextIO) -> None:
    print(f"{d['demo']}: learned {res.skill.describe()}, {d['segmentation']} segmentation", file=out)
    print(f"  {'rule':<12} {'frame':<6} {'parts':<38} {'samples':>7} {'duration':>9} {'err mm':>7} {'err deg':>7}", file=out)
    for r in d["rules"]:
        print(f"  {r['step']:<12} {r['frame']:<6} {', '.join(r['parts']):<38} {r['samples']:>7} "
              f"{r['duration_s']:>7.2f} s {r['error_mm']:>7.2f} {r['error_deg']:>7.2f}", file=out)
    print("  boundaries (automatic vs marked):", file=out)
    for b in res.segmentation.boundaries:
        if b.offset_samples is not None:
            detail = f"{b.offset_samples:+d} samples ({b.offset_s:+.2f} s), {b.offset_mm:.1f} mm"
        elif b.auto is None:
            detail = "no automatic estimate"
        else:
            detail = "no mark"
        print(f"    {b.step:<12} used {b.source:<5} {detail}", file=out)
    base = d["baseline"]
    print(f"  baseline: skill {d['baseline_id']} (unsegmented, one DMP pair), {base['samples']} samples, "
          f"{base['duration_s']:.2f} s, err {base['error_mm']:.2f} mm {base['error_deg']:.2f} deg", file=out)
    for note in d["notes"]:
        print(f"  note: {note}", file=out)


def _cmd_learn(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    failed = 0
    results: list[dict[str, Any]] = []
    with _open(args) as lib:
        for path in args.demos:
            try:
                res = learn_file(path, auto_segment=args.auto_segment)
                lib.add(res.skill, res.baseline)
            except _ERRORS as e:
                failed += 1
                print(f"handloop learn: {e}" if str(path) in str(e) else f"handloop learn: {path}: {e}", file=err)
                continue
            d = _learn_dict(path, res, lib.path)
            results.append(d)
            if not args.json:
                _print_learn(d, res, out)
    if args.json:
        json.dump(results, out, indent=2)
        out.write("\n")
    return 1 if failed else 0


# ---------------------------------------------------------------- skills


def _cmd_list(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    with _open(args) as lib:
        rows = lib.summaries()
        if args.json:
            json.dump([r.to_dict() for r in rows], out, indent=2)
            out.write("\n")
            return 0
        if not rows:
            print(f"no skills in {lib.path}", file=out)
            return 0
        print(f"{'id':>4} {'variant':<11} {'task':<15} {'source -> sink':<16} {'object':<10} {'rules':>5}  {'learned':<25} demo", file=out)
        for r in rows:
            route = f"{r.key.source_kind} -> {r.key.sink_kind}"
            print(f"{r.id:>4} {r.variant:<11} {r.key.task_kind:<15} {route:<16} {r.key.object:<10} {len(r.steps):>5}  "
                  f"{r.learned_at:<25} {Path(r.demo_path).name}", file=out)
    return 0


def _show_dict(sk: Skill) -> dict[str, Any]:
    d = sk.to_dict()
    d["rules"] = [_rule_dict(r) for r in sk.rules]
    return d


def _cmd_show(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    with _open(args) as lib:
        sk = lib.get(args.id)
    if args.json:
        json.dump(_show_dict(sk), out, indent=2)
        out.write("\n")
        return 0
    p = sk.provenance
    print(sk.describe(), file=out)
    print(f"  objects: {sk.task.object_id} {tuple(sk.task.object_size)} from {sk.task.source_id} to {sk.task.sink_id}", file=out)
    print(f"  learned {p.learned_at} from {p.demo_path} (sha256 {p.demo_sha256[:12]}), {p.segmentation} segmentation", file=out)
    if sk.variant == "segmented":
        print("  groups: " + "; ".join(f"Pi_{g} = {' + '.join(s) if s else '-'}" for g, s in sk.groups().items()), file=out)
    print(f"  {'rule':<12} {'frame':<6} {'t_start':>8} {'t_end':>8}  parts", file=out)
    for r in sk.rules:
        parts = ", ".join(
            f"{n} ({p.samples} samples, {p.duration:.2f} s, {p.error_mm:.2f} mm, {p.error_deg:.2f} deg)"
            if isinstance(p, MotionPrimitive) else f"{n} {p.kind} {p.width * 1000:.0f} mm" for n, p in zip(r.part_names(), r.parts)
        )
        print(f"  {r.step:<12} {r.frame:<6} {r.t_start:>7.2f}s {r.t_end:>7.2f}s  {parts}", file=out)
    return 0


def _cmd_export(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    with _open(args) as lib:
        sk = lib.get(args.id)
    text = json.dumps(sk.to_dict(), indent=1) + "\n"
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}", file=err)
    else:
        out.write(text)
    return 0


def _cmd_remove(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    with _open(args) as lib:
        lib.remove(args.id)
        print(f"removed skill {args.id} from {lib.path}", file=out)
    return 0


# ---------------------------------------------------------------- plot


def _cmd_plot(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    from .plot import plot_demos

    demos: list[Demonstration] = []
    segs: list[Segmentation] = []
    for path in args.demos:
        demo = Demonstration.load(path)
        try:
            segs.append(segment(demo, auto=args.auto_segment))
        except SegmentationError as e:
            raise SegmentationError(f"{path}: {e}") from None
        demos.append(demo)
    written = plot_demos(demos, segs, args.out, labels=[Path(p).name for p in args.demos])
    print(f"wrote {written}", file=out)
    return 0


_HANDLERS: dict[str, Callable[[argparse.Namespace, TextIO, TextIO], int]] = {
    "learn": _cmd_learn,
    "skills list": _cmd_list,
    "skills show": _cmd_show,
    "skills export": _cmd_export,
    "skills remove": _cmd_remove,
    "plot demo": _cmd_plot,
}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="handloop")
    add_arguments(parser.add_subparsers(dest="command", metavar="COMMAND", required=True))
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
