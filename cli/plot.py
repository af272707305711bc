"""``handloop plot demo DEMO... --out F.png``: the paper's Figure 2 view of demonstrations."""

from __future__ import annotations

import argparse
from pathlib import Path

from handloop.cli import options
from handloop.cli.errors import CommandError

NAME = "plot"
HELP = "plot demonstrations (paper Figure 2)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    what = parser.add_subparsers(dest="plot_what", metavar="WHAT", required=True)
    demo = what.add_parser("demo", help="Figure 2 view (aligned at the grasp) and the demonstration coloured by rule")
    demo.add_argument("demos", nargs="+", metavar="DEMO")
    demo.add_argument("--out", required=True, metavar="FILE.png")
    demo.add_argument("--auto-segment", action="store_true", help="colour by automatic boundaries")


def run(args: argparse.Namespace) -> int:
    from handloop.skills.demonstration import Demonstration
    from handloop.skills.plot import plot_demos
    from handloop.skills.segmentation import SegmentationError, segment

    options.check_writable(out=args.out)
    demos, segs = [], []
    for path in args.demos:
        demo = Demonstration.load(path)
        try:
            segs.append(segment(demo, auto=args.auto_segment))
        except SegmentationError as e:
            raise CommandError(f"{path}: {e}") from e
        demos.append(demo)
    written = plot_demos(demos, segs, args.out, labels=[Path(p).name for p in args.demos])
    print(f"wrote {written}")
    return 0
