"""Part 2 references made before a flight: an image of the exit and the opening's corners in it.

The paper shot its reference image of the exit by hand.  :func:`make_reference` takes a photo or a
recorded frame, scales it to the processing resolution, finds the opening's corners (the bright opening
seen from inside, or either polarity) unless they are given, and checks that the reference is usable
(:func:`check_reference`):

* enough SIFT features on the wall *outside* the opening (what is seen through it is not on the wall's
  plane), at least ``min_features``;
* spread: features on at least three of the four sides of the opening, and in at least
  ``min_cells`` of the 16 cells of a 4 x 4 grid over the image (a homography from one clump is fragile);
* self-test: the locator built from the reference finds the opening in the reference itself and in a
  synthetic change of viewpoint of it (scaled, rotated and shifted), within ``max_error_px``.

A reference folder holds ``reference.png`` and ``reference.toml`` (corners TL, TR, BR, BL in pixels,
the image size and the check's figures); :func:`load_reference` reads it back as an
:class:`companion.mission.ExitReference` for ``companion sim|fly|replay --reference DIR``.
"""

from __future__ import annotations

import logging
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import CameraModel, Window, dumps_toml
from companion.errors import PassageError, VisionInputError

log = logging.getLogger(__name__)


class ReferenceError(PassageError):
    """The reference cannot be made or is not usable; the message says why and what to do."""


@dataclass(frozen=True)
class ReferenceCheck:
    """Figures of :func:`check_reference`; ``problems`` is empty when the reference is usable."""

    features: int
    sides: int
    cells: int
    self_error_px: float | None
    moved_error_px: float | None
    problems: tuple[str, ...]

    @property
    def usable(self) -> bool:
        return not self.problems

    def to_json(self) -> dict[str, Any]:
        return {"usable": self.usable, "features": self.features, "sides_with_features": self.sides,
                "grid_cells_with_features": self.cells,
                "self_error_px": None if self.self_error_px is None else round(self.self_error_px, 3),
                "moved_error_px": None if self.moved_error_px is None else round(self.moved_error_px, 3),
                "problems": list(self.problems)}


def _fit_to_camera(image: np.ndarray, corners: np.ndarray | None, camera: CameraModel):
    import cv2

    h, w = image.shape[:2]
    if (w, h) == camera.size:
        return image, corners
    if abs(w / h - camera.width / camera.height) > 0.01:
        raise ReferenceError(f"the image is {w} x {h}, the camera {camera.width} x {camera.height}: another aspect "
                             "ratio; take the reference with the flight camera (or crop it to the same aspect)")
    small = cv2.resize(image, camera.size, interpolation=cv2.INTER_AREA)
    if corners is not None:
        corners = (corners + 0.5) * np.array([camera.width / w, camera.height / h]) - 0.5
    return small, corners


def find_opening(image: np.ndarray, camera: CameraModel, window: Window) -> np.ndarray:
    """The opening's corners (TL, TR, BR, BL) in the image: bright from inside, else either polarity."""
    from companion.vision.detector import WindowDetector

    for polarity in ("bright", "either"):
        obs = WindowDetector(camera, window, polarity=polarity).detect(image)
        if obs is not None and not obs.partial:
            return np.asarray(obs.corners_px, dtype=np.float64)
    raise ReferenceError("the opening was not found in the image: give its corners with --corners "
                         "x1,y1,x2,y2,x3,y3,x4,y4 (TL, TR, BR, BL, pixels of the image given)")


def _moved_view(image: np.ndarray, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference seen from a little closer, rolled and shifted: 8 % larger, 4 deg, 10 px."""
    import cv2

    h, w = image.shape[:2]
    m = cv2.getRotationMatrix2D((w / 2, h / 2), 4.0, 1.08)
    m[:, 2] += (10.0, -6.0)
    moved = cv2.warpAffine(image, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    c = np.hstack([corners, np.ones((4, 1))]) @ m.T
    return moved, c


def check_reference(image: np.ndarray, corners: np.ndarray, camera: CameraModel, window: Window, *,
                    min_features: int = 40, min_cells: int = 6, max_error_px: float = 2.0) -> ReferenceCheck:
    """Whether a reference will work in flight (see the module); never raises for a poor reference."""
    from companion.vision import quad as Q
    from companion.vision.homography import HomographyLocator

    problems: list[str] = []
    try:
        loc = HomographyLocator(image, corners, camera, window, track=False)
    except VisionInputError as exc:
        return ReferenceCheck(0, 0, 0, None, None, (str(exc),))
    pts = loc.ref_points
    n = len(pts)
    if n < min_features:
        problems.append(f"only {n} features on the wall around the opening (at least {min_features}): more "
                        "light, a textured wall (posters, tape, print), or a sharper picture")
    c = loc.reference_corners
    x0, y0 = c.min(axis=0)
    x1, y1 = c.max(axis=0)
    sides = sum(bool(np.any(m)) for m in (pts[:, 0] < x0, pts[:, 0] > x1, pts[:, 1] < y0, pts[:, 1] > y1))
    if sides < 3:
        problems.append(f"features on only {sides} side(s) of the opening: frame the opening with wall all "
                        "around it")
    gx = np.clip((pts[:, 0] / camera.width * 4).astype(int), 0, 3)
    gy = np.clip((pts[:, 1] / camera.height * 4).astype(int), 0, 3)
    cells = len(set(zip(gx.tolist(), gy.tolist())))
    if cells < min_cells:
        problems.append(f"features in only {cells} of 16 image cells (at least {min_cells}): they are clumped; "
                        "step back or add texture")
    true_centre = Q.diagonal_center(c)
    self_err = moved_err = None
    obs = loc.locate(image)
    if obs is None:
        problems.append(f"the reference does not find itself ({loc.last_check.reason if loc.last_check else ''})")
    else:
        self_err = float(math.dist(Q.diagonal_center(np.asarray(obs.corners_px)), true_centre))
        if self_err > max_error_px:
            problems.append(f"the reference finds itself {self_err:.1f} px off")
    moved, moved_c = _moved_view(image, c)
    loc.reset()
    obs = loc.locate(moved)
    if obs is None:
        problems.append("the opening is lost after a small change of viewpoint (8 % closer, 4 deg): "
                        "more texture around the opening")
    else:
        moved_err = float(math.dist(Q.diagonal_center(np.asarray(obs.corners_px)), Q.diagonal_center(moved_c)))
        if moved_err > max_error_px:
            problems.append(f"after a small change of viewpoint the opening is found {moved_err:.1f} px off")
    return ReferenceCheck(n, sides, cells, self_err, moved_err, tuple(problems))


def make_reference(image: np.ndarray, camera: CameraModel, window: Window, corners: Any = None):
    """(ExitReference, ReferenceCheck) from a BGR image (any size of the camera's aspect ratio)."""
    from companion.mission import ExitReference
    from companion.vision import quad as Q
    from companion.vision.checks import check_bgr, check_corners

    img = check_bgr(image, what="reference image")
    given = None if corners is None else check_corners(corners, what="--corners")
    img, given = _fit_to_camera(img, given, camera)
    c = find_opening(img, camera, window) if given is None else Q.order_corners(given)
    if not Q.corners_inside(c, camera, 2.0).all():
        raise ReferenceError(f"the whole opening must be in the picture (corners {np.round(c, 1).tolist()} in "
                             f"{camera.width} x {camera.height})")
    return ExitReference(img, c), check_reference(img, c, camera, window)


def save_reference(folder: str | Path, ref, check: ReferenceCheck, source: str = "") -> Path:
    """Write ``reference.png`` and ``reference.toml`` into ``folder``."""
    import cv2

    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(d / "reference.png"), ref.image):
        raise ReferenceError(f"cannot write {d / 'reference.png'}")
    h, w = ref.image.shape[:2]
    data = {"image": "reference.png", "width": int(w), "height": int(h), "source": source,
            "corners_px": [[round(float(x), 3), round(float(y), 3)] for x, y in ref.corners_px],
            "check": {k: v for k, v in check.to_json().items() if v is not None}}
    (d / "reference.toml").write_text("# Part 2 reference made by `companion reference`; corners TL, TR, BR, BL\n"
                                      + dumps_toml(data), encoding="utf-8")
    return d


def load_reference(folder: str | Path, camera: CameraModel | None = None):
    """The :class:`~companion.mission.ExitReference` of a reference folder (scaled to ``camera``)."""
    from companion.mission import ExitReference

    d = Path(folder)
    meta = d / "reference.toml"
    if not meta.is_file():
        raise ReferenceError(f"{d} is not a reference folder (no reference.toml): make one with "
                             "`companion reference IMAGE --out DIR`")
    try:
        data = tomllib.loads(meta.read_text(encoding="utf-8"))
        corners = np.asarray(data["corners_px"], dtype=np.float64).reshape(4, 2)
        image_name = str(data.get("image", "reference.png"))
    except (tomllib.TOMLDecodeError, KeyError, ValueError, TypeError) as exc:
        raise ReferenceError(f"{meta} is damaged ({exc}): make the reference again") from None
    ref = ExitReference.load(d / image_name, corners)
    if camera is not None:
        img, c = _fit_to_camera(ref.image, ref.corners_px, camera)
        ref = ExitReference(img, c)
    return ref
