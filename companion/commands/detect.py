"""``companion detect IMAGE... [--json]``: Part 1 (the entrance detector) on still images.

One line per image: with ``--json`` a JSON object ``{"image": path, "found": bool, ...observation}``
(the fields of :meth:`WindowObservation.to_json` when found), otherwise a short human line.  The camera is
the paper's by default, or ``--config FILE.toml`` (its ``camera``, ``window`` and ``box``: the face around
the opening is checked where that box puts it), with ``--fx/--fy/--cx/
--cy`` overriding single intrinsics.  An image of another size than the camera is handled with the camera
scaled to it.  An unreadable image gives a line with ``"error"`` and the exit status is 1 at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, JPEG, ...)")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument("--config", metavar="FILE.toml", help="mission config: its camera, window and box are used")
    for name in ("fx", "fy", "cx", "cy"):
        parser.add_argument(f"--{name}", type=float, help=f"camera {name} in pixels (overrides the config)")
    parser.add_argument("--width", type=int, default=None,
                        help="image width the intrinsics are given for (default: the camera's, 480)")
    parser.add_argument("--height", type=int, default=None, help="image height for the intrinsics (default 360)")
    parser.add_argument("--polarity", choices=("dark", "bright", "either"), default="dark",
                        help="inside of the opening darker (seen from outside, default) or brighter than its frame")


def _camera_window_box(args):
    from companion.config import PAPER_CAMERA, Box, Window, load_config

    camera, window, box = PAPER_CAMERA, Window(), Box()
    if args.config:
        cfg = load_config(args.config)
        camera, window, box = cfg.camera, cfg.window, cfg.box
    changes = {k: getattr(args, k) for k in ("fx", "fy", "cx", "cy", "width", "height")
               if getattr(args, k) is not None}
    if changes:
        camera = dataclasses.replace(camera, **changes)
    return camera, window, box


#: Image sides the detector takes, in pixels (the camera model's range).
MIN_SIDE_PX, MAX_SIDE_PX = 8, 10000


def read_image(path: str):
    """``(image, None)`` or ``(None, why)``: the BGR image at ``path`` or, in one line, why it is unusable."""
    import cv2

    if os.path.isdir(path):
        return None, "is a folder, not an image file"
    if not os.path.exists(path):
        return None, "no such file"
    try:
        img = cv2.imread(path, cv2.IMREAD_COLOR)
    except cv2.error as exc:
        if "CV_IO_MAX_IMAGE_PIXELS" in str(exc):
            return None, "its header claims more pixels than OpenCV will decode (over 2**30): oversized or corrupt"
        return None, f"cannot decode the image ({' '.join(str(exc).split())[-160:]})"
    if img is None:
        return None, "cannot read the image file (not an image, unreadable, or a format OpenCV cannot decode)"
    h, w = img.shape[:2]
    if not (MIN_SIDE_PX <= w <= MAX_SIDE_PX and MIN_SIDE_PX <= h <= MAX_SIDE_PX):
        return None, (f"the image is {w} x {h} pixels; the detector takes {MIN_SIDE_PX} .. {MAX_SIDE_PX} "
                      "pixels per side")
    return img, None


def run(args) -> int:
    import cv2

    from companion.vision.detector import WindowDetector

    from companion.errors import PassageError

    camera, window, box = _camera_window_box(args)
    detectors: dict[tuple[int, int], WindowDetector] = {}
    failed = 0
    for path in args.images:
        img, why = read_image(path)
        obs = None
        if img is not None:
            h, w = img.shape[:2]
            try:
                det = detectors.get((w, h))
                if det is None:
                    cam = camera if (w, h) == camera.size else camera.scaled(w, h)
                    det = detectors[(w, h)] = WindowDetector(cam, window, polarity=args.polarity, box=box)
                obs = det.detect(img)
            except (PassageError, cv2.error) as exc:
                why = f"cannot run the detector on this {w} x {h} image: {' '.join(str(exc).split())}"
        if why is not None:
            failed += 1
            if args.json:
                print(json.dumps({"image": path, "found": False, "error": why}))
            else:
                print(f"{path}: error: {why}", file=sys.stderr)
            continue
        if args.json:
            out: dict[str, object] = {"image": path, "found": obs is not None}
            if obs is not None:
                out.update(obs.to_json())
            print(json.dumps(out))
        elif obs is None:
            print(f"{path}: no entrance")
        else:
            print(f"{path}: entrance at ({obs.center_px[0]:.1f}, {obs.center_px[1]:.1f}) px, "
                  f"depth {obs.depth_m:.3f} m, yaw error {obs.yaw_error_px:+.1f} px, "
                  f"confidence {obs.confidence:.2f}")
    return 1 if failed else 0
