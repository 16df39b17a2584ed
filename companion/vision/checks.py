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
