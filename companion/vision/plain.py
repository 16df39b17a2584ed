"""The paper's plain Part 1 pipeline, kept as the baseline the figures are reported beside.

Grey image, Canny, border following (``cv2.findContours``), the contour whose dimensions match the
entrance's (a 4-corner Douglas-Peucker polygon whose aspect is within ``aspect_tol`` of W / H, of a size
that puts it within ``min_range_m``..``max_range_m``), the biggest such; its moments centre, its corners
and the depth of Eq. 7 (``f_x W / w_px``).  No refinement, no validation beyond the shape.
"""

from __future__ import annotations

import cv2
import numpy as np

from companion.config import PAPER_CAMERA, CameraModel, Window
from companion.vision import quad as Q


def plain_detect(gray: np.ndarray, camera: CameraModel = PAPER_CAMERA, window: Window = Window(), *,
                 aspect_tol: float = 0.25, min_range_m: float = 0.5,
                 max_range_m: float = 4.5) -> tuple[np.ndarray, tuple[float, float], float] | None:
    """(corners TL, TR, BR, BL; moments centre; Eq. 7 depth) of the entrance in a grey frame, or None."""
    edges = cv2.Canny(gray, 50, 150)
    contours = cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)[0]
    best, best_area = None, 0.0
    for c in contours:
        approx = cv2.approxPolyDP(c, 0.04 * cv2.arcLength(c, True), True)
        if len(approx) != 4 or not cv2.isContourConvex(approx):
            continue
        x, y, w, h = cv2.boundingRect(approx)
        if h < 3 or abs(w / h / window.aspect - 1.0) > aspect_tol:
            continue
        depth = camera.fx * window.width_m / w
        if not min_range_m <= depth <= max_range_m:
            continue
        area = cv2.contourArea(approx)
        if area > best_area:
            best, best_area = approx, area
    if best is None:
        return None
    corners = Q.order_corners(best.reshape(4, 2).astype(np.float64))
    m = cv2.moments(best)
    centre = (m["m10"] / m["m00"], m["m01"] / m["m00"]) if m["m00"] > 0 else Q.diagonal_center(corners)
    return corners, centre, Q.width_depth_m(corners, camera, window)
