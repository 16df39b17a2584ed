"""Camera calibration (Zhang's method, as the paper did): K and distortion from views of a flat board.

* :class:`Board`: a checkerboard (``cols x rows`` *inner* corners, ``square_m``) or a ChArUco board
  (``cols x rows`` *squares*, ``square_m``, ``marker_m``, an ArUco dictionary) where the installed
  OpenCV has ``cv2.aruco``;
* :func:`find_board`: the board's corners in one image (sub-pixel), or why not;
* :func:`calibrate`: ``cv2.calibrateCamera`` on the views found, then bad views rejected one at a time
  (the view with the largest RMS reprojection error, while it is above ``max(reject_factor x median,
  reject_floor_px)``) and the calibration redone without them, down to ``min_views``;
* :func:`quality`: a plain-words verdict on the result.

The result's intrinsics are for the images given; :meth:`Calibration.camera` scales them to the
processing resolution (distortion coefficients act on normalised coordinates and do not change).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from companion.config import CameraModel
from companion.errors import PassageError


class CalibrationError(PassageError):
    """Not enough usable views, or a board specification that cannot work."""


@dataclass(frozen=True)
class Board:
    """A calibration board.  Checkerboard: ``cols x rows`` inner corners.  ChArUco: squares."""

    cols: int
    rows: int
    square_m: float
    kind: str = "checkerboard"
    marker_m: float | None = None
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.kind not in ("checkerboard", "charuco"):
            raise CalibrationError(f"board kind must be checkerboard or charuco, got {self.kind!r}")
        if self.cols < 2 or self.rows < 2:
            raise CalibrationError(f"the board needs at least 2 x 2 corners, got {self.cols} x {self.rows}")
        if not (math.isfinite(self.square_m) and self.square_m > 0):
            raise CalibrationError(f"square size must be > 0 m, got {self.square_m!r}")
        if self.kind == "charuco":
            if not has_charuco():
                raise CalibrationError("this OpenCV has no cv2.aruco: use a checkerboard, or install "
                                       "opencv-contrib-python-headless")
            if self.marker_m is None or not 0 < self.marker_m < self.square_m:
                raise CalibrationError(f"ChArUco markers must be smaller than the squares, got {self.marker_m!r}")

    @staticmethod
    def parse(pattern: str, square_m: float, *, charuco: bool = False, marker_m: float | None = None,
              dictionary: str = "DICT_4X4_50") -> "Board":
        """``"9x6"`` (inner corners; squares for ChArUco) and the square size in metres."""
        try:
            cols, rows = (int(v) for v in pattern.lower().split("x"))
        except ValueError:
            raise CalibrationError(f"pattern must look like 9x6 (columns x rows), got {pattern!r}") from None
        return Board(cols, rows, float(square_m), "charuco" if charuco else "checkerboard", marker_m, dictionary)

    def object_points(self) -> np.ndarray:
        """The checkerboard's inner corners on the board plane (z = 0), row by row, metres."""
        g = np.mgrid[0:self.cols, 0:self.rows].T.reshape(-1, 2).astype(np.float64) * self.square_m
        return np.hstack([g, np.zeros((len(g), 1))])

    def charuco(self):
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, d)


def has_charuco() -> bool:
    """Whether the installed OpenCV can detect ChArUco boards."""
    import cv2

    return hasattr(cv2, "aruco") and hasattr(cv2.aruco, "CharucoDetector")


@dataclass(frozen=True, eq=False)
class View:
    """The board found in one image: image points (N x 2 px) and their board points (N x 3 m)."""

    name: str
    image_points: np.ndarray
    object_points: np.ndarray


def find_board(gray: np.ndarray, board: Board, name: str = "") -> View | str:
    """The board in a grey image, or a string saying why it was not found."""
    import cv2

    if board.kind == "charuco":
        det = cv2.aruco.CharucoDetector(board.charuco())
        ch_corners, ch_ids, _, _ = det.detectBoard(gray)
        if ch_ids is None or len(ch_ids) < 6:
            return "fewer than 6 ChArUco corners found"
        obj = board.charuco().getChessboardCorners()[np.asarray(ch_ids).reshape(-1)]
        return View(name, np.asarray(ch_corners, np.float64).reshape(-1, 2), np.asarray(obj, np.float64).reshape(-1, 3))
    size = (board.cols, board.rows)
    found, corners = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_ACCURACY)
    if not found:  # harder views: the exhaustive search (several times slower)
        found, corners = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    if not found:
        found, corners = cv2.findChessboardCorners(gray, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                                   | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            return f"no {board.cols} x {board.rows} checkerboard found"
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 40, 0.001))
    return View(name, np.asarray(corners, np.float64).reshape(-1, 2), board.object_points())


@dataclass(frozen=True, eq=False)
class Calibration:
    """The result: intrinsics for images of ``width x height``, distortion, errors, views used/rejected."""

    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...]
    width: int
    height: int
    rms_px: float
    per_view_px: dict[str, float]
    used: list[str]
    rejected: dict[str, str] = field(default_factory=dict)

    def camera(self, width: int | None = None, height: int | None = None) -> CameraModel:
        """The camera at the processing resolution (default: the images' own)."""
        cam = CameraModel(self.fx, self.fy, self.cx, self.cy, self.width, self.height, self.dist)
        if width is None or (width, height) == (self.width, self.height):
            return cam
        if abs(width / self.width - height / self.height) > 1e-3:
            raise CalibrationError(f"the processing size {width} x {height} has another aspect ratio than the "
                                   f"calibration images ({self.width} x {self.height}): scale, do not crop")
        return cam.scaled(width, height)

    def to_json(self) -> dict:
        return {
            "fx": round(self.fx, 4), "fy": round(self.fy, 4), "cx": round(self.cx, 4), "cy": round(self.cy, 4),
            "dist": [round(d, 6) for d in self.dist], "width": self.width, "height": self.height,
            "rms_px": round(self.rms_px, 4), "used": self.used,
            "rejected": [{"image": k, "reason": v} for k, v in self.rejected.items()],
            "per_image_rms_px": {k: round(v, 4) for k, v in self.per_view_px.items()},
        }


def _view_errors(views: Sequence[View], K, dist, rvecs, tvecs) -> list[float]:
    import cv2

    errs = []
    for v, r, t in zip(views, rvecs, tvecs):
        p, _ = cv2.projectPoints(v.object_points, r, t, K, dist)
        errs.append(float(np.sqrt(np.mean(np.sum((p.reshape(-1, 2) - v.image_points) ** 2, axis=1)))))
    return errs


def calibrate(views: Sequence[View], size: tuple[int, int], *, rejected: dict[str, str] | None = None,
              model: str = "k1k2p1p2k3", min_views: int = 4, reject_factor: float = 3.0,
              reject_floor_px: float = 0.5) -> Calibration:
    """Zhang's calibration on ``views`` of images of ``size`` (w, h), rejecting bad views (see module)."""
    import cv2

    flags = {"k1k2p1p2k3": 0, "k1k2p1p2": cv2.CALIB_FIX_K3, "k1k2": cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
             "rational": cv2.CALIB_RATIONAL_MODEL}.get(model)
    if flags is None:
        raise CalibrationError(f"distortion model must be k1k2p1p2k3, k1k2p1p2, k1k2 or rational, got {model!r}")
    rejected = dict(rejected or {})
    views = list(views)
    while True:
        if len(views) < min_views:
            raise CalibrationError(f"only {len(views)} usable views (at least {min_views} needed): take more "
                                   "pictures of the board, sharp, filling much of the frame, tilted various ways")
        obj = [v.object_points.astype(np.float32) for v in views]
        img = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in views]
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
        errs = _view_errors(views, K, dist, rvecs, tvecs)
        worst = int(np.argmax(errs))
        limit = max(reject_factor * float(np.median(errs)), reject_floor_px)
        if errs[worst] <= limit or len(views) <= min_views:
            break
        rejected[views[worst].name] = (f"reprojection error {errs[worst]:.2f} px, more than {limit:.2f} px "
                                       "(blurred, moved, or not this camera)")
        del views[worst]
    d = tuple(float(x) for x in np.asarray(dist).reshape(-1))
    if model != "rational":
        d = d[:5]
    return Calibration(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), d, size[0], size[1],
                       float(rms), {v.name: e for v, e in zip(views, errs)}, [v.name for v in views], rejected)


def quality(cal: Calibration) -> str:
    """A verdict a person can act on."""
    n = len(cal.used)
    if cal.rms_px < 0.5 and n >= 10:
        verdict = "good"
    elif cal.rms_px < 1.0 and n >= 6:
        verdict = "usable"
    else:
        verdict = "poor"
    advice = ""
    if verdict != "good":
        advice = " (more sharp views, the board filling the frame and tilted up to ~45 deg, would improve it)"
    return f"{verdict}: RMS reprojection error {cal.rms_px:.3f} px over {n} views{advice}"
