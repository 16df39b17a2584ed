"""``companion reference SOURCE --out DIR``: a Part 2 reference (image of the exit + its corners).

    companion reference IMAGE [--corners x1,y1,x2,y2,x3,y3,x4,y4] --out DIR [--json] [--force]
    companion reference FLIGHT_DIR|FILE.mcap [--t-s T] --out DIR ...

SOURCE is a photo taken from inside, facing the exit (the flight camera, at about the Part 2 distance), or
a recorded flight: its frame nearest ``--t-s``, or by default the first frame of the exit alignment in
which the opening is found.  The corners (TL, TR, BR, BL, pixels of the image given) are found
automatically unless ``--corners`` gives them.  The reference is checked (features outside the opening,
their spread, a self-test; see :mod:`companion.reference`) and written only when usable (or with
``--force``); the exit status is 1 when it is not.  ``companion sim|fly|replay --reference DIR`` use it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", type=Path, metavar="SOURCE", help="an image, a flight folder or a flight.mcap")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="reference folder to write")
    p.add_argument("--corners", default=None, help="x1,y1,x2,y2,x3,y3,x4,y4: the opening's corners, TL TR BR BL")
    p.add_argument("--t-s", type=float, default=None, help="recorded flight: the frame nearest this flight time")
    p.add_argument("--config", type=Path, default=None, help="mission config TOML (camera, window)")
    p.add_argument("--force", action="store_true", help="write the reference even if the check finds problems")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _parse_corners(text: str | None):
    from companion.reference import ReferenceError

    if text is None:
        return None
    try:
        v = [float(x) for x in text.replace(";", ",").split(",")]
    except ValueError:
        v = []
    if len(v) != 8:
        raise ReferenceError(f"--corners needs 8 numbers x1,y1,...,x4,y4 (TL, TR, BR, BL), got {text!r}")
    return [v[0:2], v[2:4], v[4:6], v[6:8]]


def _frame_from_recording(path: Path, t_s: float | None, camera, window):
    from companion.reference import ReferenceError, find_opening
    from companion.replay import open_source

    source = open_source(path)
    best = None
    for tick in source:
        if tick.image is None:
            continue
        if t_s is not None:
            if best is None or abs(tick.t_s - t_s) < abs(best[0] - t_s):
                best = (tick.t_s, tick.image)
            continue
        if (tick.row or {}).get("vision") == "exit" or (tick.row or {}).get("phase") == "ALIGN_EXIT":
            try:
                find_opening(tick.image, camera, window)
            except ReferenceError:
                continue
            return tick.t_s, tick.image
    if best is None:
        raise ReferenceError(f"{path} has no exit frame in which the opening is seen whole: pick one with --t-s")
    return best


def run(args: argparse.Namespace) -> int:
    import cv2

    from companion.config import MissionConfig, load_config
    from companion.reference import ReferenceError, make_reference, save_reference

    config = load_config(args.config) if args.config else MissionConfig()
    src = args.source
    label = str(src)
    if src.is_dir() or src.suffix.lower() == ".mcap":
        t, image = _frame_from_recording(src, args.t_s, config.camera, config.window)
        label = f"{src} at t={t:.2f} s"
    else:
        image = cv2.imread(str(src), cv2.IMREAD_COLOR)
        if image is None:
            raise ReferenceError(f"cannot read {src} as an image: give a PNG or JPEG, a flight folder or an .mcap")
    ref, check = make_reference(image, config.camera, config.window, _parse_corners(args.corners))
    written = check.usable or args.force
    if written:
        save_reference(args.out, ref, check, source=label)
    report = {"out": str(args.out) if written else None, "source": label,
              "corners_px": [[round(float(x), 2), round(float(y), 2)] for x, y in ref.corners_px], **check.to_json()}
    if args.json:
        print(json.dumps(report))
    else:
        status = "usable" if check.usable else "NOT usable"
        print(f"reference from {label}: {status}; {check.features} features on {check.sides} sides of the opening, "
              f"{check.cells}/16 image cells")
        if check.self_error_px is not None:
            print(f"  self-test {check.self_error_px:.2f} px, after a change of viewpoint "
                  + ("lost" if check.moved_error_px is None else f"{check.moved_error_px:.2f} px"))
        for p in check.problems:
            print(f"  problem: {p}", file=sys.stderr)
        print(f"  written to {args.out}" if written else "  not written (use --force to write it anyway)")
    return 0 if check.usable else 1
