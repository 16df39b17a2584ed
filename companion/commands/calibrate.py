"""``companion calibrate``: the camera's K and distortion from pictures of a checkerboard (or ChArUco).

    companion calibrate IMAGE... [--pattern 9x6] [--square-m 0.025] [--out FILE.toml] [--json]
    companion calibrate --camera SOURCE [--views 25] [--timeout-s 120] ...

``--pattern COLSxROWS`` counts a checkerboard's *inner* corners (a board of 10 x 7 squares is 9x6);
with ``--charuco`` it counts squares and ``--marker-m`` and ``--dictionary`` describe the markers.
Views where the board is not found, or whose reprojection error stands out (blurred, moved, another
camera), are rejected and named.  The result is for the images given; ``--out FILE.toml`` writes the
``[camera]`` section of a mission config scaled to the processing resolution (``--width``/``--height``,
default 480 wide at the images' aspect ratio; a file that exists keeps its other sections).  ``--json``
prints ``fx``, ``fy``, ``cx``, ``cy``, ``dist``, ``width``, ``height`` (of the images given), ``rms_px``,
``used``, ``rejected``, ``per_image_rms_px``, ``camera`` (the scaled section) and ``quality``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("images", nargs="*", metavar="IMAGE", help="pictures of the board (PNG, JPEG ...)")
    p.add_argument("--camera", default=None, metavar="SOURCE",
                   help="take the views from a camera instead: a V4L2 device (0, /dev/video0), a stream URL or a video file")
    p.add_argument("--views", type=int, default=25, help="with --camera: views to collect (default 25)")
    p.add_argument("--timeout-s", type=float, default=120.0, help="with --camera: give up after this long")
    p.add_argument("--pattern", default="9x6", help="inner corners COLSxROWS (ChArUco: squares), default 9x6")
    p.add_argument("--square-m", type=float, default=0.025, help="side of one square in metres (default 0.025)")
    p.add_argument("--charuco", action="store_true", help="the board is a ChArUco board")
    p.add_argument("--marker-m", type=float, default=None, help="ChArUco marker side in metres")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="ChArUco ArUco dictionary (default DICT_4X4_50)")
    p.add_argument("--model", default="k1k2p1p2k3", choices=("k1k2p1p2k3", "k1k2p1p2", "k1k2", "rational"),
                   help="distortion model (default k1k2p1p2k3, OpenCV's plumb bob)")
    p.add_argument("--width", type=int, default=None, help="processing width the [camera] section is for (default 480)")
    p.add_argument("--height", type=int, default=None, help="processing height (default: the images' aspect)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE.toml", help="write the [camera] section here")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _views_from_images(paths: list[str], board, show: bool):
    import cv2
    from tqdm import tqdm

    from companion.calibration import CalibrationError, find_board

    views, rejected, size = [], {}, None
    for path in tqdm(paths, desc="calibrate", unit="image", file=sys.stderr, disable=not show or None, leave=False):
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            rejected[path] = "cannot read the image"
            continue
        s = (img.shape[1], img.shape[0])
        if size is None:
            size = s
        elif s != size:
            rejected[path] = f"{s[0]} x {s[1]}, the other images are {size[0]} x {size[1]}"
            continue
        v = find_board(img, board, path)
        if isinstance(v, str):
            rejected[path] = v
        else:
            views.append(v)
    if size is None:
        raise CalibrationError("none of the images could be read")
    return views, rejected, size


def _views_from_camera(source: str, board, n: int, timeout_s: float, show: bool):
    import cv2
    import numpy as np
    from tqdm import tqdm

    from companion.calibration import CalibrationError, find_board

    cap = cv2.VideoCapture(int(source) if source.isdigit() else source)
    if not cap.isOpened():
        raise CalibrationError(f"cannot open the camera {source!r}: check the device or URL")
    views, size, last, seen = [], None, None, 0
    bar = tqdm(total=n, desc="views", unit="view", file=sys.stderr, disable=not show or None, leave=False)
    t0 = time.monotonic()
    try:
        while len(views) < n and time.monotonic() - t0 < timeout_s:
            ok, frame = cap.read()
            if not ok:
                break
            seen += 1
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            size = (gray.shape[1], gray.shape[0])
            v = find_board(gray, board, f"{source}#{seen}")
            if isinstance(v, str):
                continue
            # keep views that differ: the board moved by at least 5 % of the image diagonal
            if last is not None and len(last) == len(v.image_points) and \
                    np.mean(np.linalg.norm(last - v.image_points, axis=1)) < 0.05 * np.hypot(*size):
                continue
            views.append(v)
            last = v.image_points
            bar.update(1)
    finally:
        cap.release()
        bar.close()
    if size is None:
        raise CalibrationError(f"no frames from the camera {source!r}")
    return views, {}, size


def processing_size(width: int | None, height: int | None, size: tuple[int, int]) -> tuple[int, int]:
    w = width or 480
    h = height or int(round(w * size[1] / size[0]))
    return w, h


def write_camera_section(path: Path, camera) -> None:
    """Write ``camera`` as the ``[camera]`` table of ``path``, keeping the file's other tables."""
    from companion.config import MissionConfig, dumps_toml, from_dict, read_toml, to_dict

    data = read_toml(path) if path.exists() else {}
    data["camera"] = to_dict(camera)
    from_dict(MissionConfig, data)  # the whole file must still be a valid config
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("# [camera] written by `companion calibrate`\n" + dumps_toml(data), encoding="utf-8")


def run(args: argparse.Namespace) -> int:
    from companion.calibration import Board, CalibrationError, calibrate, quality
    from companion.config import to_dict

    if bool(args.images) == bool(args.camera):
        raise CalibrationError("give either pictures of the board (IMAGE...) or --camera SOURCE")
    board = Board.parse(args.pattern, args.square_m, charuco=args.charuco, marker_m=args.marker_m,
                        dictionary=args.dictionary)
    show = not args.json
    if args.images:
        views, rejected, size = _views_from_images(args.images, board, show)
    else:
        views, rejected, size = _views_from_camera(args.camera, board, args.views, args.timeout_s, show)
    cal = calibrate(views, size, rejected=rejected, model=args.model)
    camera = cal.camera(*processing_size(args.width, args.height, size))
    if args.out is not None:
        write_camera_section(args.out, camera)
    report = cal.to_json()
    report.update(camera=to_dict(camera), quality=quality(cal), out=str(args.out) if args.out else None)
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"{len(cal.used)} views used, {len(cal.rejected)} rejected ({size[0]} x {size[1]} images)")
    for name, why in cal.rejected.items():
        print(f"  rejected {name}: {why}")
    worst = sorted(cal.per_view_px.items(), key=lambda kv: -kv[1])[:3]
    print(f"  worst views: " + ", ".join(f"{Path(k).name} {v:.2f} px" for k, v in worst))
    print(f"K at {size[0]} x {size[1]}: fx {cal.fx:.2f}, fy {cal.fy:.2f}, cx {cal.cx:.2f}, cy {cal.cy:.2f} px; "
          f"dist {', '.join(f'{d:.5f}' for d in cal.dist)}")
    print(f"[camera] at {camera.width} x {camera.height}: fx {camera.fx:.2f}, fy {camera.fy:.2f}, "
          f"cx {camera.cx:.2f}, cy {camera.cy:.2f}" + (f"  -> {args.out}" if args.out else ""))
    print(f"calibration {quality(cal)}")
    return 0
