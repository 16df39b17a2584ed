"""The ``companion`` command: ``sim``, ``fly``, ``detect`` and ``bench``.

Each sub-command lives in its own module under :mod:`companion.commands` with ``add_arguments`` and
``run``; those modules import their heavy dependencies inside ``run``, so ``companion --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from typing import Sequence

from companion.errors import PassageError

#: Sub-command name -> module under companion.commands (imported only when the command runs).
COMMANDS = {
    "sim": "Fly the passage mission in the embedded SITL world (the main job).",
    "fly": "Fly the passage mission on a real or emulated vehicle given by URL (sim, tello://...).",
    "detect": "Run Part 1 (the entrance detector) on still images; one JSON line per image.",
    "bench": "Measure per-frame latency of Part 1 and Part 2 at 480x360 on one core.",
    "replay": "Run the vision and the controller (open loop) over a recorded flight, MCAP file or video.",
    "calibrate": "Calibrate the camera (K, distortion) from pictures of a checkerboard or ChArUco board.",
    "reference": "Make a Part 2 reference (exit image and corners) from a photo or a recorded frame, checked.",
    "config": "Show the effective config, or check a config file naming every bad key.",
    "plot": "Redraw a flight's plots (errors and depth against time) from its log.",
    "doctor": "Check this machine before flying: dependencies, camera (size, fps), vehicle link (rates).",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="companion",
        description="Vision-based flight through narrow passages (Kumar et al.), for the companion computer.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in COMMANDS.items():
        module = importlib.import_module(f"companion.commands.{name}")
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return int(args._run(args) or 0)
    except PassageError as exc:
        print(f"companion {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"companion {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
