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

from companion import signals
from companion.errors import Interrupted, PassageError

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


#: Exit codes: 0 success, 1 a flight or an item failed, 2 bad input (usage, config, arguments),
#: 70 an unexpected internal error (a bug; ``-vv`` shows its traceback), 128 + N stopped by signal N.
EXIT_FAILED, EXIT_USAGE, EXIT_INTERNAL = 1, 2, 70


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def main(argv: Sequence[str] | None = None) -> int:
    with signals.early_stop():  # from the first line: a signal before the flight starts stops it cleanly
        try:
            return _main(argv)
        except KeyboardInterrupt:  # Ctrl-C while the command line was still being read
            print("companion: interrupted", file=sys.stderr)
            return 130


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    name = f"companion {args.command}"
    try:
        return int(args._run(args) or 0)
    except Interrupted as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return exc.exit_code
    except PassageError as exc:
        print(f"{name}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a file or device the command was pointed at
        where = f" {exc.filename}" if exc.filename else ""
        print(f"{name}: error:{where} {_one_line(exc.strerror or exc)}", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:  # a bug: one line here, the traceback with -vv
        logging.getLogger("companion").debug("unexpected error", exc_info=True)
        print(f"{name}: internal error: {type(exc).__name__}: {_one_line(exc)} (a bug: run with -vv for "
              f"the traceback and report it)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
