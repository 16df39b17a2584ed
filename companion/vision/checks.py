"""Input validation shared by the Part 1 detector and the Part 2 homography locator.

Every public vision entry point calls :func:`check_bgr` first, so a bad frame is rejected here with a
:class:`~companion.errors.VisionInputError` (a ``ValueError``) whose message says what was expected,
instead of crashing deep inside OpenCV with a ``cv2.error``.
"""

from __future__ import annotations

import numpy as np

from companion.config import CameraModel
from companion.errors import VisionInputError


def _expected(camera: CameraModel | None) -> str:
    size = f"{camera.height} x {camera.width} x 3 " if camera is not None else "H x W x 3 "
    return f"a {size}uint8 BGR image (numpy array)"


def check_bgr(image: object, camera: CameraModel | None = None, *, what: str = "image") -> np.ndarray:
    """Return ``image`` as a C-contiguous H x W x 3 uint8 array or raise :class:`VisionInputError`.

    Checks, in order: not None, a numpy array, not empty, dtype uint8, three dimensions (a 2-D grey image
    is refused: convert it with ``cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)``), three channels, and, when a
    ``camera`` is given, the camera's size (use ``camera.scaled(width, height)`` for another resolution).
    """
    exp = _expected(camera)
    if image is None:
        raise VisionInputError(f"{what} is None; expected {exp} (was the frame read successfully?)")
    if not isinstance(image, np.ndarray):
        raise VisionInputError(f"{what} is a {type(image).__name__}; expected {exp}")
    if image.size == 0:
        raise VisionInputError(f"{what} is empty (shape {image.shape}); expected {exp}")
    if image.dtype != np.uint8:
        raise VisionInputError(
            f"{what} has dtype {image.dtype}; expected {exp} (scale and convert, e.g. "
            "np.clip(img, 0, 255).astype(np.uint8) or (img16 >> 8).astype(np.uint8))")
    if image.ndim == 2:
        raise VisionInputError(
            f"{what} is a 2-D (grey) array of shape {image.shape}; expected {exp} "
            "(convert with cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))")
    if image.ndim != 3:
        raise VisionInputError(f"{what} has {image.ndim} dimensions (shape {image.shape}); expected {exp}")
    if image.shape[2] != 3:
        hint = " (drop alpha with cv2.cvtColor(img, cv2.COLOR_BGRA2BGR))" if image.shape[2] == 4 else ""
        raise VisionInputError(f"{what} has {image.shape[2]} channels; expected {exp}{hint}")
    h, w = image.shape[:2]
    if h < 8 or w < 8:
        raise VisionInputError(f"{what} is only {w} x {h} pixels; expected {exp}")
    if camera is not None and (w, h) != (camera.width, camera.height):
        raise VisionInputError(
            f"{what} is {w} x {h} pixels but the camera model is {camera.width} x {camera.height}; "
            f"expected {exp} (use camera.scaled({w}, {h}) for frames of another size)")
    if not image.flags.c_contiguous:
        image = np.ascontiguousarray(image)
    return image


#: The smallest opening a reference can describe: sides of at least this many pixels.
MIN_QUAD_SIDE_PX = 4.0
#: ... and at least this area (square pixels).
MIN_QUAD_AREA_PX2 = 64.0


def check_quad(corners: np.ndarray, width: int, height: int, *, what: str = "corners") -> None:
    """Refuse ordered corners (TL, TR, BR, BL) that cannot be an opening seen in a ``width`` x ``height``
    image: not a convex quad, sides under :data:`MIN_QUAD_SIDE_PX`, area under :data:`MIN_QUAD_AREA_PX2`,
    or a corner farther outside the image than the image's own size."""
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    sides = np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)
    x, y = c[:, 0], c[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    d = np.roll(c, -1, axis=0) - c  # edge vectors
    cross = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    convex = all(z > 0 for z in cross) or all(z < 0 for z in cross)
    if sides.min() < MIN_QUAD_SIDE_PX or area < MIN_QUAD_AREA_PX2:
        raise VisionInputError(
            f"{what} {np.round(c, 1).tolist()} describe a quad with sides down to {sides.min():.1f} px and an "
            f"area of {area:.0f} px^2; the opening needs sides >= {MIN_QUAD_SIDE_PX:.0f} px and an area >= "
            f"{MIN_QUAD_AREA_PX2:.0f} px^2 (are the corners all equal, collinear or in another image size?)")
    if not convex:
        raise VisionInputError(f"{what} {np.round(c, 1).tolist()} are not a convex quad: give the opening's "
                               "four corners, TL, TR, BR, BL")
    if x.min() < -width or x.max() > 2 * width or y.min() < -height or y.max() > 2 * height:
        raise VisionInputError(f"{what} {np.round(c, 1).tolist()} lie far outside the {width} x {height} "
                               "reference image: give the corners in that image's pixels")


def check_corners(corners: object, *, what: str = "corners") -> np.ndarray:
    """Return ``corners`` as a finite 4 x 2 float64 array (TL, TR, BR, BL) or raise VisionInputError."""
    try:
        c = np.asarray(corners, dtype=np.float64)
    except (TypeError, ValueError):
        raise VisionInputError(f"{what} must be a 4 x 2 array of pixel coordinates (TL, TR, BR, BL)") from None
    if c.size != 8:
        raise VisionInputError(f"{what} must be a 4 x 2 array (TL, TR, BR, BL), got shape {c.shape}")
    c = c.reshape(4, 2)
    if not np.all(np.isfinite(c)):
        raise VisionInputError(f"{what} must be finite numbers, got {c.tolist()}")
    return c
