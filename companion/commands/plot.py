"""``companion plot FLIGHT_DIR [--out FILE.png]``: redraw a flight's plots (the paper's Fig. 11-14).

Reads the flight's ``log.jsonl`` (or, without one, the ``/tick`` channel of its ``flight.mcap``) and
draws Y error, Z error, yaw error and depth against time with the phases shaded, to ``plots.png`` in the
folder unless ``--out`` says otherwise.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("flight", type=Path, metavar="FLIGHT_DIR", help="a flight folder (or its log.jsonl / flight.mcap)")
    p.add_argument("--out", type=Path, default=None, help="image to write (default FLIGHT_DIR/plots.png)")
    p.add_argument("--json", action="store_true", help="print {\"plot\": path, \"rows\": n} as JSON")


def rows_of(path: Path) -> list[dict]:
    """The tick rows of a flight folder, a log.jsonl or a flight.mcap."""
    from companion.errors import PassageError
    from companion.flightlog import read_log

    if path.is_dir():
        if (path / "log.jsonl").is_file():
            return read_log(path / "log.jsonl")
        path = path / "flight.mcap"
    if path.suffix == ".jsonl" and path.is_file():
        return read_log(path)
    if path.suffix == ".mcap" and path.is_file():
        from companion.replay import open_source

        return [t.row for t in open_source(path) if t.row is not None]
    raise PassageError(f"{path} is not a flight: give a folder with log.jsonl or flight.mcap")


def run(args: argparse.Namespace) -> int:
    from companion.errors import PassageError
    from companion.flightlog import plot_flight

    rows = rows_of(args.flight)
    if not rows:
        raise PassageError(f"{args.flight} has no ticks to plot")
    folder = args.flight if args.flight.is_dir() else args.flight.parent
    out = args.out or folder / "plots.png"
    plot_flight(rows, out)
    if args.json:
        print(json.dumps({"plot": str(out), "rows": len(rows)}))
    else:
        print(f"{len(rows)} ticks plotted to {out}")
    return 0
