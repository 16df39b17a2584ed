"""Quadrilateral helpers shared by Part 1 (contours) and Part 2 (homography).

Conventions: image u right, v down, pixels; corners are TL, TR, BR, BL, which is clockwise on screen.

* centre = intersection of the diagonals (the projection of the entrance centre; exact under perspective),
* yaw error (the paper's Eq. 8) = right-edge height minus left-edge height in pixels,
  ``(y_BR - y_TR) - (y_BL - y_TL)``.  The paper's Y1..Y4 are y_TL, y_BL, y_TR, y_BR.  Positive means the
  right edge looks taller, i.e. it is nearer: the vehicle must yaw right (clockwise seen from above) to
  face the entrance squarely;
* width depth (Eq. 7) from the mean of the top and bottom edge lengths,
* metric pose from the four corners with ``cv2.solvePnP(..., SOLVEPNP_IPPE)``,
* a perspective-aware rectangle test: the plane-to-image homography of the known W x H rectangle,
  normalised by K, must have orthogonal columns of equal length (it is ``[r1 r2 t]`` up to scale).

OpenCV is imported lazily inside the functions that need it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Iterable

import numpy as np

from companion.config import CameraModel, Window
from companion.geometry import depth_from_width
from companion.vision.observation import WindowObservation, WindowPose

#: Nearest and farthest distances (m) the entrance is expected at; sizes outside are implausible.
MIN_RANGE_M = 0.35
MAX_RANGE_M = 4.0


def _pts(corners: np.ndarray | list) -> list[tuple[float, float]]:
    """Corners as (x, y) pairs of plain floats; a list of pairs (e.g. from :func:`order_corner_list`) as it is."""
    if isinstance(corners, list):
        return corners
    c = corners.tolist() if isinstance(corners, np.ndarray) else corners
    return [(float(p[0]), float(p[1])) for p in c]


def order_corners(points: np.ndarray) -> np.ndarray:
    """Order four points as TL, TR, BR, BL (clockwise on screen, starting at the top-left one)."""
    return np.array(order_corner_list(np.asarray(points, dtype=np.float64).reshape(4, 2).tolist()),
                    dtype=np.float64)


def order_corner_list(p: list) -> list:
    """:func:`order_corners` on four ``(x, y)`` pairs, in plain floats (the coarse stage's many quads)."""
    cx, cy = sum([q[0] for q in p]) / 4.0, sum([q[1] for q in p]) / 4.0
    p = sorted(p, key=lambda q: math.atan2(q[1] - cy, q[0] - cx))  # increasing = clockwise on screen (v down)
    s = [q[0] + q[1] for q in p]
    start = s.index(min(s))
    return p[start:] + p[:start]


def line_intersection(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray, p4: np.ndarray) -> np.ndarray | None:
    """Intersection of the lines p1-p2 and p3-p4, or None when they are (nearly) parallel."""
    d1, d2 = p2 - p1, p4 - p3
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-9:
        return None
    t = ((p3[0] - p1[0]) * d2[1] - (p3[1] - p1[1]) * d2[0]) / den
    return p1 + t * d1


def diagonal_center(corners: np.ndarray) -> tuple[float, float]:
    """Intersection of the diagonals TL-BR and TR-BL: the image of the rectangle's centre."""
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    x = line_intersection(c[0], c[2], c[1], c[3])
    if x is None:
        x = c.mean(axis=0)
    return float(x[0]), float(x[1])


def moments_center(corners: np.ndarray) -> tuple[float, float]:
    """The paper's centre: centroid (image moments m10/m00, m01/m00) of the quad's area."""
    p = _pts(corners)
    a = cx = cy = 0.0
    for i in range(4):
        x0, y0 = p[i]
        x1, y1 = p[(i + 1) % 4]
        cr = x0 * y1 - x1 * y0
        a += cr
        cx += (x0 + x1) * cr
        cy += (y0 + y1) * cr
    if abs(a) < 1e-9:
        return sum(q[0] for q in p) / 4.0, sum(q[1] for q in p) / 4.0
    return cx / (3.0 * a), cy / (3.0 * a)


def edge_lengths(corners: np.ndarray) -> np.ndarray:
    """Lengths of the top, right, bottom and left edges (px)."""
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    return np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)


_NEXT = np.array([1, 2, 3, 0])
_FLIP = np.array([1.0, -1.0])


def side_frames(quad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A quad's corners (4 x 2, TL, TR, BR, BL), each side's unit direction (corner i to corner i + 1),
    length and outward normal ((d_y, -d_x): outward for clockwise order, v down)."""
    a = np.asarray(quad, np.float64).reshape(4, 2)
    d = a[_NEXT] - a
    length = np.hypot(d[:, 0], d[:, 1])
    d /= np.maximum(length, 1e-9)[:, None]
    return a, d, length, d[:, ::-1] * _FLIP


def yaw_error_px(corners: np.ndarray) -> float:
    """Eq. 8: right-edge height minus left-edge height (px); positive: yaw right (clockwise)."""
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    return float((c[2, 1] - c[1, 1]) - (c[3, 1] - c[0, 1]))


def width_px(corners: np.ndarray) -> float:
    """Apparent width W_i: the mean of the top and bottom edge lengths."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = _pts(corners)
    return 0.5 * (math.hypot(x1 - x0, y1 - y0) + math.hypot(x2 - x3, y2 - y3))


def width_depth_m(corners: np.ndarray, camera: CameraModel, window: Window) -> float:
    """Eq. 7, D = f_x W_r / W_i, with W_i the mean of the top and bottom edge lengths."""
    return depth_from_width(width_px(corners), window.width_m, camera.fx)


def interior_angles_deg(corners: np.ndarray) -> np.ndarray:
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    a = np.roll(c, 1, axis=0) - c
    b = np.roll(c, -1, axis=0) - c
    cos = (a * b).sum(axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) + 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def is_convex_clockwise(corners: np.ndarray) -> bool:
    """True for a strictly convex quad whose vertices run clockwise on screen (TL, TR, BR, BL)."""
    p = _pts(corners)
    for i in range(4):
        x0, y0 = p[i]
        x1, y1 = p[(i + 1) % 4]
        x2, y2 = p[(i + 2) % 4]
        if (x1 - x0) * (y2 - y1) - (y1 - y0) * (x2 - x1) <= 0:
            return False
    return True


def quad_shape_ok(corners: np.ndarray, min_angle_deg: float = 45.0, max_angle_deg: float = 135.0,
                  min_side_px: float = 6.0) -> bool:
    """Convex, clockwise, not degenerate: interior angles in range, no tiny side."""
    p = _pts(corners)
    lo, hi = math.cos(math.radians(max_angle_deg)), math.cos(math.radians(min_angle_deg))
    for i in range(4):
        x0, y0 = p[i - 1]
        x1, y1 = p[i]
        x2, y2 = p[(i + 1) % 4]
        ax, ay, bx, by = x0 - x1, y0 - y1, x2 - x1, y2 - y1
        la, lb = math.hypot(ax, ay), math.hypot(bx, by)
        if la < min_side_px or lb < min_side_px:
            return False
        if (x1 - x0) * by - (y1 - y0) * bx <= 0:  # turn direction: clockwise on screen (v down)
            return False
        cos = (ax * bx + ay * by) / (la * lb)
        if cos < lo or cos > hi:
            return False
    return True


def quad_area(corners: np.ndarray) -> float:
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    x, y = c[:, 0], c[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def plane_homography(corners: np.ndarray, window: Window) -> np.ndarray:
    """Homography from the window plane (metres, x right, y down, origin at the centre) to the pixels."""
    import cv2

    dst = np.asarray(corners, dtype=np.float32).reshape(4, 2)
    return cv2.getPerspectiveTransform(_corners_m32(window), dst).astype(np.float64)


@functools.lru_cache(maxsize=16)
def _corners_m32(window: Window) -> np.ndarray:
    """``window.corners_m()`` in float32, for ``cv2.getPerspectiveTransform`` (read-only: shared)."""
    m = window.corners_m().astype(np.float32)
    m.flags.writeable = False
    return m


def rectangle_error(corners: np.ndarray | list, camera: CameraModel, window: Window) -> float:
    """How far the quad is from the image of a W x H rectangle through this camera (0 = exact).

    ``K^-1 H = s [r1 r2 t]``: for the true rectangle the first two columns are orthogonal and of equal
    length.  The error is ``max(|log(|h1| / |h2|)|, |cos(h1, h2)|)``: a rectangle of another aspect
    ratio a' gives ``|log(a' / a)|`` whatever the viewpoint.

    ``corners``: TL, TR, BR, BL (4 x 2 array or four pairs).  ``H`` in closed form (the unit square to
    the quad, Heckbert's; the rectangle's own scaling divides its columns by W and H): the coarse stage
    asks this of a dozen quads a frame.
    """
    cx, cy, fx, fy = camera.cx, camera.cy, camera.fx, camera.fy
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = [((x - cx) / fx, (y - cy) / fy) for x, y in _pts(corners)]
    sx, sy = x0 - x1 + x2 - x3, y0 - y1 + y2 - y3
    dx1, dx2, dy1, dy2 = x1 - x2, x3 - x2, y1 - y2, y3 - y2
    den = dx1 * dy2 - dx2 * dy1
    if den == 0.0:
        return float("inf")
    g, h = (sx * dy2 - dx2 * sy) / den, (dx1 * sy - sx * dy1) / den
    h1 = ((x1 - x0 + g * x1) * window.height_m, (y1 - y0 + g * y1) * window.height_m, g * window.height_m)
    h2 = ((x3 - x0 + h * x3) * window.width_m, (y3 - y0 + h * y3) * window.width_m, h * window.width_m)
    n1, n2 = math.sqrt(sum(v * v for v in h1)), math.sqrt(sum(v * v for v in h2))
    if not (n1 > 0 and n2 > 0 and math.isfinite(n1) and math.isfinite(n2)):
        return float("inf")
    return max(abs(math.log(n1 / n2)), abs(sum(a * b for a, b in zip(h1, h2))) / (n1 * n2))


def plausible_size(corners: np.ndarray, camera: CameraModel, window: Window,
                   min_range_m: float = MIN_RANGE_M, max_range_m: float = MAX_RANGE_M) -> bool:
    """True when the apparent width fits an entrance between ``min_range_m`` and ``max_range_m`` away."""
    w = width_px(corners)
    return camera.fx * window.width_m / max_range_m <= w <= camera.fx * window.width_m / min_range_m


def plausible_size_or_height(corners: np.ndarray, camera: CameraModel, window: Window, min_range_m: float,
                             max_range_m: float) -> bool:
    """Width within ``min_range_m``..``max_range_m``; at the far end a yawed entrance looks narrower than a
    frontal one at the same distance, so there the mean height (which yaw does not shrink) may stand in
    for it, with a 10 % margin."""
    if plausible_size(corners, camera, window, min_range_m, max_range_m):
        return True
    if width_px(corners) > camera.fx * window.width_m / min_range_m:
        return False
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = np.asarray(corners, np.float64).tolist()
    h = 0.5 * (math.hypot(x2 - x1, y2 - y1) + math.hypot(x0 - x3, y0 - y3))
    return h >= camera.fy * window.height_m / (1.1 * max_range_m)


def solve_pose(corners: np.ndarray, camera: CameraModel, window: Window,
               yaw_hint_px: float | None = None) -> WindowPose | None:
    """Metric pose of the entrance from its four image corners (IPPE), or None if it fails.

    IPPE returns the two poses a planar target allows; the one with the smaller reprojection error is
    kept, and when both fit about equally well (small, far targets) the one whose yaw agrees with the sign
    of the trapezoid (``yaw_hint_px``, Eq. 8) is taken, or, with no trapezoid to go by, the more frontal.
    """
    import cv2

    obj = np.zeros((4, 3), dtype=np.float64)
    obj[:, :2] = window.corners_m()
    img = np.asarray(corners, dtype=np.float64).reshape(4, 1, 2)
    try:
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, camera.K, camera.dist_coeffs,
                                                    flags=cv2.SOLVEPNP_IPPE)
    except cv2.error:
        return None
    if not n:
        return None
    errs = np.asarray(errs, dtype=np.float64).reshape(-1) if errs is not None else np.zeros(n)
    cands = []
    for i in range(n):
        r, _ = cv2.Rodrigues(rvecs[i])
        t = np.asarray(tvecs[i], dtype=np.float64).reshape(3)
        if t[2] <= 0:
            continue
        normal = r[:, 2]  # window +z (x right, y down): points away from the camera, into the box
        cands.append((float(errs[i]), math.atan2(normal[0], normal[2]), rvecs[i], t))
    if not cands:
        return None
    cands.sort(key=lambda c: c[0])
    best = cands[0]
    if len(cands) > 1 and cands[1][0] < 1.5 * best[0] + 0.3:  # both fit: the planar ambiguity
        other = cands[1]
        if yaw_hint_px is not None and abs(yaw_hint_px) > 0.3:
            if np.sign(best[1]) != np.sign(yaw_hint_px) and np.sign(other[1]) == np.sign(yaw_hint_px):
                best = other
        elif abs(other[1]) < abs(best[1]):  # no trapezoid to go by: the more frontal pose
            best = other
    err, yaw, rvec, t = best
    return WindowPose(center_cam_m=(float(t[0]), float(t[1]), float(t[2])), normal_yaw_rad=float(yaw),
                      rvec=tuple(float(v) for v in np.asarray(rvec).reshape(3)), reprojection_px=float(err))


def corners_inside(corners: np.ndarray, camera: CameraModel, margin_px: float = 0.0) -> np.ndarray:
    """Boolean per corner: inside the image with ``margin_px`` to spare."""
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    return ((c[:, 0] >= margin_px) & (c[:, 0] <= camera.width - 1 - margin_px)
            & (c[:, 1] >= margin_px) & (c[:, 1] <= camera.height - 1 - margin_px))


def undistort_px(points: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Pixels measured in the (distorted) image -> the ideal pinhole image of the same K (N x 2).

    The identity when the camera has no distortion.  Only measured points are undistorted, never the
    frame: a few corners cost microseconds, a remap of the whole frame milliseconds.
    """
    import cv2

    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not any(camera.dist):
        return p
    return cv2.undistortPoints(p.reshape(-1, 1, 2), camera.K, camera.dist_coeffs, P=camera.K).reshape(-1, 2)


def make_observation(corners: np.ndarray, camera: CameraModel, window: Window, *, source: str,
                     confidence: float, partial: bool | None = None, inliers: int | None = None,
                     extra: dict[str, float] | None = None, max_pose_error_px: float = 3.0,
                     max_pose_error_frac: float = 0.015,
                     moments_center_px: tuple[float, float] | None = None) -> WindowObservation:
    """Build the observation from four ordered corners (TL, TR, BR, BL) in full-resolution pixels.

    ``depth_m`` is the PnP distance along the optical axis (z of the entrance centre) when the pose fits
    the corners within ``max_pose_error_px`` or ``max_pose_error_frac`` of the quad's diagonal, whichever
    is larger (RMS); otherwise the paper's Eq. 7 with the mean of the top and bottom edges.  Both are kept
    in ``extra`` (``depth_width_m``, ``depth_pnp_m``).  Eq. 7 assumes the entrance faces the camera: it
    over-estimates the distance by 1/cos(yaw) (+6 % at 20 deg), which PnP does not.  The bound grows with
    the quad: a Part 2 homography's corners, extrapolated beyond the frame from a close, partial view
    (diagonals of 330-530 px), fit a rectangle's pose within 3-5 px; of 1089 Part 2 answers on
    frames drawn from seeds below the held-out ones, the 10 so fitted had the pose's depth within 4.6 % of
    the truth, Eq. 7's up to 13 % off (2 wrong answers).

    With a distorted camera (``camera.dist``, e.g. from ``companion calibrate``) ``corners_px`` stay as
    measured in the image (they are drawn on it and a Part 2 reference is cut from it) while the centre,
    depth, yaw error and pose are computed from the corners undistorted into the ideal pinhole image
    (:func:`undistort_px`), which is what the pinhole equations of the controller assume.
    """
    raw = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    c = undistort_px(raw, camera)
    pinhole = camera if not any(camera.dist) else dataclasses.replace(camera, dist=())
    yaw_px = yaw_error_px(c)
    d_width = width_depth_m(c, pinhole, window)
    pose = solve_pose(c, pinhole, window, yaw_hint_px=yaw_px)
    ex: dict[str, float] = {"depth_width_m": d_width}
    depth = d_width
    if pose is not None:
        ex["depth_pnp_m"] = pose.center_cam_m[2]
        diag = float(np.hypot(*(c[2] - c[0])))
        if pose.reprojection_px <= max(max_pose_error_px, max_pose_error_frac * diag):
            depth = pose.center_cam_m[2]
    if extra:
        ex.update(extra)
    if partial is None:
        partial = not bool(corners_inside(raw, camera).all())
    return WindowObservation(
        center_px=diagonal_center(c), corners_px=raw, depth_m=float(depth), yaw_error_px=yaw_px,
        confidence=float(np.clip(confidence, 0.0, 1.0)), partial=bool(partial), source=source,
        moments_center_px=moments_center(c) if moments_center_px is None else moments_center_px,
        inliers=inliers, pose=pose, extra=ex)


def as_points(points: Iterable) -> np.ndarray:
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)
