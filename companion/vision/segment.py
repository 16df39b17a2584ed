"""Part 1's segmentations beside Canny, and the quads an outline may be (used by the entrance detector).

:func:`threshold_contours`: regions darker (or brighter) than their neighbourhood, adaptive mean threshold,
which survives texture that breaks the opening's edge loop.  :func:`global_contours`: one global (Otsu)
threshold and the Otsu level of the wall's side of the histogram, for an opening seen from inside whose
inside is two-toned (the room's wall above and its floor below the horizon).  :func:`hull_quads`: the
quads for one outline, best guess first.
"""

from __future__ import annotations

import cv2
import numpy as np

_MODES = {"dark": (cv2.THRESH_BINARY_INV,), "bright": (cv2.THRESH_BINARY,),
          "either": (cv2.THRESH_BINARY_INV, cv2.THRESH_BINARY)}


def threshold_contours(small: np.ndarray, polarity: str, blocks: list[int], min_contrast: float,
                       kernel: np.ndarray) -> list[np.ndarray]:
    """External outlines of the regions ``min_contrast / 2`` darker (``polarity`` "dark"; "bright":
    brighter; "either": both) than their ``block`` x ``block`` neighbourhood mean, for each block size,
    opened by ``kernel``; ``small`` is the downscaled, blurred grey frame."""
    contours: list[np.ndarray] = []
    for block in blocks:
        for mode in _MODES[polarity]:
            c = -min_contrast / 2 if mode == cv2.THRESH_BINARY else min_contrast / 2
            mask = cv2.adaptiveThreshold(small, 255, cv2.ADAPTIVE_THRESH_MEAN_C, mode, block, c)
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
            contours += list(cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0])
    return contours


def global_contours(small: np.ndarray, polarity: str, kernel: np.ndarray) -> list[np.ndarray]:
    """One global (Otsu) threshold: an opening whose inside is two-toned (from inside the box, the room's
    wall above and its floor below the horizon) splits into two regions under edges and local thresholds,
    but is one region brighter (or darker) than the whole wall around it."""
    contours: list[np.ndarray] = []
    for mode in _MODES[polarity]:
        t1, _ = cv2.threshold(small, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        # and the Otsu level of the wall's side of the histogram: the opening's two tones together against
        # the wall (a three-level split of the frame)
        side = small[small < t1] if mode == cv2.THRESH_BINARY else small[small > t1]
        levels = [t1]
        if side.size > 16:
            t2, _ = cv2.threshold(side.reshape(1, -1), 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
            levels.append(t2)
        for t in levels:
            _, mask = cv2.threshold(small, t, 255, mode)
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
            contours += list(cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0])
    return contours


def hull_quads(hull: np.ndarray, area: float):
    """Quads for one outline, best guess first (a generator: the caller stops at a good one).

    The Douglas-Peucker quad of the hull (the paper's); the best circumscribed quad of the hull
    (``approxPolyN``: sides extended over the corners that Canny, dilation and downscaling round off,
    which approxPolyDP cuts, badly on a small entrance); last, the minimum-area rectangle (on a small
    entrance a one-pixel bump in a side tilts the others by more than the coarse gate allows; the
    refinement restores the perspective).  A shape that is not a quad needs much extra area for any.
    """
    peri = cv2.arcLength(hull, True)
    for eps in (0.03, 0.05, 0.08):
        b = cv2.approxPolyDP(hull, eps * peri, True)
        if len(b) == 4:
            yield b.reshape(4, 2).astype(np.float32)
            break
        if len(b) < 4:
            break
    a = cv2.approxPolyN(hull.astype(np.float32), 4, epsilon_percentage=-1.0,
                        ensure_convex=True).reshape(-1, 2)
    if len(a) == 4 and cv2.contourArea(a) <= 1.2 * area:
        yield a
        box = cv2.boxPoints(cv2.minAreaRect(hull))
        if cv2.contourArea(box) <= 1.2 * area:
            yield box.astype(np.float32)
