"""The face-first gate (companion.vision.face.face_ring_contrast): is the middle of the opening a face
outline predicts darker than the face around it?"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from companion.config import Box, Window
from companion.vision.face import face_ring_contrast

WINDOW, BOX = Window(), Box()


def _panel(inside_level: float | None, noise: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """A 240 x 180 grey frame (the detector's half scale) of a wall (120) with a box face (150) whose
    outline, in full-resolution px, is returned; with ``inside_level`` the opening (centred, the entrance's
    size on the face) is filled at that level."""
    face = np.array([[180.0, 100.0], [300.0, 100.0], [300.0, 220.0], [180.0, 220.0]])  # full-res px
    small = np.full((180, 240), 120.0, np.float32)
    cv2.fillConvexPoly(small, np.round((face + 0.5) * 0.5 - 0.5).astype(np.int32), 150.0)
    if inside_level is not None:
        fw, fh = BOX.width_m / 2, BOX.height_m / 2
        sx, sy = 60.0 / fw, 60.0 / fh  # px per metre on this frontal face
        ww, wh = WINDOW.width_m / 2 * sx, WINDOW.height_m / 2 * sy
        opening = np.array([[240 - ww, 160 - wh], [240 + ww, 160 - wh], [240 + ww, 160 + wh], [240 - ww, 160 + wh]])
        cv2.fillConvexPoly(small, np.round((opening + 0.5) * 0.5 - 0.5).astype(np.int32), inside_level)
    small += np.random.default_rng(5).normal(0.0, noise, small.shape).astype(np.float32)
    return np.clip(small, 0, 255).astype(np.uint8), face


@pytest.mark.parametrize("inside, lo, hi", [(None, -1.5, 1.5), (156.0, -7.5, -4.5), (140.0, 8.5, 11.5),
                                            (60.0, 88.0, 92.0)])
def test_ring_contrast_measures_how_much_darker_the_opening_is(inside, lo, hi):
    small, face = _panel(inside)
    assert lo <= face_ring_contrast(small, face, WINDOW, BOX, scale=0.5) <= hi


def test_plain_panel_fails_the_gate_and_a_faint_opening_passes():
    """The detector's gate is ``face_first_contrast`` (4 grey levels): a plain face-shaped panel is
    refused, an opening 6 levels darker than its face (an interior lit like the room) passes."""
    plain, face = _panel(None)
    faint, _ = _panel(144.0)
    assert face_ring_contrast(plain, face, WINDOW, BOX, scale=0.5) < 4.0
    assert face_ring_contrast(faint, face, WINDOW, BOX, scale=0.5) >= 4.0
