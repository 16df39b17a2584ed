"""A floor on the exposure the edge searches see: a dark frame brightened as an auto-exposure would.

The edge searches (:func:`companion.vision.track.refine_on_edges`, the opening's contours in
:class:`companion.vision.exit.ExitFinder`) hold edges to thresholds in grey levels (a gradient of 2.5 per
pixel, steps of 5 levels), set for frames exposed about mid-grey.  From inside a box in a dark room, with
no auto-exposure (or one that is slow, or at its limit), the whole frame sits at 15-35 grey levels and the
opening's edges, real and straight, step by 3-8: below every threshold.

:func:`exposure_gain` is, for a frame whose median is below ``dark_below_dn`` (underexposed), the gain that
brings its median to ``target_dn``, at most ``max_gain``, no more than keeps its brightest percent under
``max_bright_dn`` (a frame with a lit region is not underexposed: saturating the region would flatten what
is seen in it), and no more than keeps the sensor noise it amplifies (:func:`noise_sigma`) under
``max_noise_dn``: a noisy dark frame brightened 4 x has noise of 20 levels, whose chance edges a search
would take.  The contour search (:class:`~companion.vision.exit.ExitFinder`) takes edges pixel by pixel,
and keeps the default floor (at most 4 x, noise under 5 levels).  The prediction's edge search takes a side
as the mean gradient of its 28 profiles, which averages the noise down: :data:`EDGE_FLOOR` lets it brighten
up to 8 x and to noise of 15 levels.  From inside SITL boxes in dark rooms with no auto-exposure (frames at
medians of 16-40, noise sigma 3-4.5, the opening's sides stepping by 2-4 grey levels) the default floor
brightened them 1.1-1.7 x, and the exit was never found there.  The homography's features do not use the
floor: SIFT sees contrast-normalised (CLAHE) frames already, and a saturating gain only clips their lit
regions.

Pure functions of the frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.errors import InvalidArgument

_LAPLACE_DIFF = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


@dataclass(frozen=True)
class ExposureFloor:
    """``dark_below_dn``: a frame whose median grey level is below this is dark (one above it is left as it
    is: brightened from a median of 60, the synthetic development flights' edges took more rival and wrong
    sides than they gained); ``target_dn``: the median it is brought to; ``max_gain``: the most it is
    brightened; ``max_bright_dn``: the level its 99th percentile may be brought to; ``max_noise_dn``: the
    noise (sigma, grey levels) the gain may bring it to; ``min_gain``: gains below this leave the frame as
    it is."""

    dark_below_dn: float = 50.0
    target_dn: float = 100.0
    max_gain: float = 4.0
    max_bright_dn: float = 240.0
    max_noise_dn: float = 5.0
    min_gain: float = 1.05

    def __post_init__(self) -> None:
        if not (0 < self.dark_below_dn <= self.target_dn <= self.max_bright_dn <= 255 and self.max_gain >= 1
                and self.max_noise_dn > 0 and self.min_gain >= 1):
            raise InvalidArgument(f"bad exposure floor {self}: need 0 < dark_below_dn <= target_dn <= max_bright_dn "
                                  "<= 255, max_gain >= 1, max_noise_dn > 0, min_gain >= 1")


#: The edge search's floor (:func:`companion.vision.track.refine_on_edges`): a side is the mean of its
#: profiles, so it stands more gain and more noise than a contour.  The dark room exposed at 0.1 with noise
#: sigma 6 per channel (``tests/test_vision_exposure.py``): the default floor brightens it 1.5 x and finds
#: none of 8 draws; this one 4.4 x, 7 of 8 within 1 px; with no noise bound (8 x) 5 of 8.
EDGE_FLOOR = ExposureFloor(max_gain=8.0, max_noise_dn=15.0)


def noise_sigma(gray: np.ndarray) -> float:
    """The sensor noise of ``gray`` (H x W), sigma in grey levels, by Immerkaer's estimator (the mean
    absolute response to the difference of two Laplacians, which cancels smooth image content) on the
    frame's central quarter."""
    h, w = gray.shape[:2]
    c = gray[h // 4:h - h // 4, w // 4:w - w // 4]
    if c.shape[0] < 3 or c.shape[1] < 3:
        return 0.0
    r = cv2.filter2D(c, cv2.CV_32F, _LAPLACE_DIFF)[1:-1, 1:-1]
    return math.sqrt(math.pi / 2.0) * float(np.abs(r).mean()) / 6.0


def exposure_gain(gray: np.ndarray, floor: ExposureFloor = ExposureFloor()) -> float:
    """The gain (>= 1) that brings ``gray``'s median to ``floor.target_dn`` within ``floor``'s limits;
    1.0 when the frame is not dark (its median at least ``floor.dark_below_dn``) or the gain would be below
    ``floor.min_gain``."""
    median, bright = (float(v) for v in np.percentile(gray[::4, ::4], (50.0, 99.0)))
    if median >= floor.dark_below_dn:
        return 1.0
    g = min(floor.max_gain, floor.target_dn / max(1.0, median), floor.max_bright_dn / max(1.0, bright))
    if g < floor.min_gain:
        return 1.0
    g = min(g, max(1.0, floor.max_noise_dn / max(1e-3, noise_sigma(gray))))
    return g if g >= floor.min_gain else 1.0


def brightened(image: np.ndarray, gain: float) -> np.ndarray:
    """``image`` (uint8, or float grey) times ``gain``, saturating at 255; the image itself at gain 1."""
    if gain == 1.0:
        return image
    if image.dtype == np.uint8:
        return cv2.convertScaleAbs(image, alpha=float(gain))
    return np.minimum(image.astype(np.float32) * np.float32(gain), np.float32(255.0))
