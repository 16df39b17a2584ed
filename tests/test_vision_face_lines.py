"""The box face from its sides' lines (companion.vision.face_lines) when its edge loop is broken or merged,
and the entrance found through it by face-first (WindowDetector(face_lines=True))."""

from __future__ import annotations

import cv2
import numpy as np

from companion.config import Box, Window
from companion.vision.detector import WindowDetector
from companion.vision.face_lines import face_quads_from_lines

WINDOW, BOX = Window(), Box()
FACE = np.array([[180.0, 100.0], [300.0, 100.0], [300.0, 220.0], [180.0, 220.0]])  # 120 px: ~2.9 m


def _frame(inside_level: float = 138.0, seed: int = 3) -> np.ndarray:
    """480 x 360 BGR: a wall (110), a box face (150) on a stand of the same shade (its bottom edge shows
    none), a dark print (50) on the wall touching the face's top-right corner (the face's edge loop runs
    into the print's), the entrance centred on the face, its inside lit almost as the face
    (``inside_level``)."""
    img = np.full((360, 480), 110.0, np.float32)
    cv2.fillConvexPoly(img, FACE.astype(np.int32), 150.0)
    cv2.rectangle(img, (190, 220), (290, 359), 150.0, -1)  # the stand
    cv2.rectangle(img, (260, 50), (340, 101), 50.0, -1)    # the print
    sx = 60.0 / (BOX.width_m / 2)
    ww, wh = WINDOW.width_m / 2 * sx, WINDOW.height_m / 2 * sx
    cv2.rectangle(img, (round(240 - ww), round(160 - wh)), (round(240 + ww) - 1, round(160 + wh) - 1),
                  inside_level, -1)
    img += np.random.default_rng(seed).normal(0.0, 3.0, img.shape).astype(np.float32)
    grey = np.clip(img, 0, 255).astype(np.uint8)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


def _outlines(small: np.ndarray) -> list[np.ndarray]:
    """The detector's Canny outlines of a downscaled grey frame."""
    edges = cv2.Canny(cv2.GaussianBlur(small, (3, 3), 0), 25, 70, L2gradient=True)
    edges = cv2.dilate(edges, np.ones((3, 3), np.uint8))
    return list(cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)[0])


def _small(bgr: np.ndarray) -> np.ndarray:
    return cv2.resize(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)


def test_a_face_with_a_merged_top_corner_and_no_bottom_edge_is_found_from_three_sides():
    quads = face_quads_from_lines(_outlines(_small(_frame())), scale=0.5, side_px=(38.0, 180.0), aspect=1.0)
    assert len(quads), "no face quad"
    err = min(float(np.abs(q - FACE).max()) for q in quads)
    assert err <= 3.0  # the bottom side put by the face's square shape, from the top's length


def test_three_sides_make_a_face_two_do_not():
    img = np.full((180, 240), 110, np.uint8)
    cv2.rectangle(img, (80, 50), (139, 109), 160, -1)  # a face 60 px (downscaled) square whose lowest
    cv2.rectangle(img, (80, 100), (139, 109), 110, -1)  # 10 px a ledge of the wall's shade hides: its
    # bottom edge is a false one; the top's length and the square shape put the face's
    three = np.array([[79.5, 49.5], [139.5, 49.5], [139.5, 109.5], [79.5, 109.5]]) * 2.0 + 0.5
    quads = face_quads_from_lines(_outlines(img), scale=0.5, side_px=(38.0, 180.0), aspect=1.0)
    assert min(float(np.abs(q - three).max()) for q in quads) <= 3.0
    img[:] = 110                                         # two posts a face apart, nothing across them
    img[:, 80:84] = 160
    img[:, 136:140] = 160
    assert len(face_quads_from_lines(_outlines(img), scale=0.5, side_px=(38.0, 180.0), aspect=1.0)) == 0


def test_face_first_finds_the_faint_entrance_in_a_face_whose_loop_is_broken():
    bgr = _frame()
    sx = 60.0 / (BOX.width_m / 2)
    ww, wh = WINDOW.width_m / 2 * sx, WINDOW.height_m / 2 * sx
    assert WindowDetector(face_lines=False).detect(bgr) is None  # no face loop: nothing to predict from
    obs = WindowDetector().detect(bgr)
    assert obs is not None and obs.extra.get("face_first") == 1.0
    assert abs(obs.center_px[0] - 239.5) <= 1.0 and abs(obs.center_px[1] - 159.5) <= 1.0
    assert abs(float(np.ptp(obs.corners_px[:, 0])) - 2 * ww) <= 1.5
    assert abs(float(np.ptp(obs.corners_px[:, 1])) - 2 * wh) <= 1.5


def test_colour_step_ranks_a_face_whose_middle_differs_only_in_colour():
    """box_ring_colour_step: a tan face (grey ~62) whose middle is grey-green of the same grey level has no
    darker middle (box_ring_contrast ~0) but a colour step of ~15 levels; a face whose ring is of two
    colours (a panel half tan, half blue) has none."""
    from companion.vision.face_lines import box_ring_colour_step, box_ring_contrast

    def frame(middle, right_half=None):
        img = np.full((180, 240, 3), (112.0, 110.0, 108.0), np.float32)  # downscaled, the wall
        small_face = np.round((FACE + 0.5) * 0.5 - 0.5).astype(np.int32)
        cv2.fillConvexPoly(img, small_face, (40.0, 60.0, 76.0))
        if right_half is not None:
            cv2.rectangle(img, (120, 50), (150, 110), right_half, -1)
        sx = 30.0 / (BOX.width_m / 2)
        ww, wh = WINDOW.width_m / 2 * sx, WINDOW.height_m / 2 * sx
        cv2.rectangle(img, (round(120 - ww), round(80 - wh)), (round(120 + ww), round(80 + wh)), middle, -1)
        img += np.random.default_rng(1).normal(0.0, 3.0, img.shape).astype(np.float32)
        return np.clip(img, 0, 255).astype(np.uint8)

    frac = (WINDOW.width_m / BOX.width_m, WINDOW.height_m / BOX.height_m)
    quads = FACE[None]
    img = frame((41.0, 66.0, 62.0))
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    assert abs(box_ring_contrast(cv2.integral(grey), quads, scale=0.5, opening_frac=frac)[0]) < 2.0
    step = box_ring_colour_step(cv2.integral(img), quads, scale=0.5, opening_frac=frac)[0]
    assert 12.0 < step < 18.0  # |(40, 60, 76) - (41, 66, 62)| = 15.2
    two_tone = frame((41.0, 66.0, 62.0), right_half=(120.0, 70.0, 30.0))
    assert box_ring_colour_step(cv2.integral(two_tone), quads, scale=0.5, opening_frac=frac)[0] == 0.0


def test_a_face_whose_top_and_bottom_runs_are_cut_short_is_put_square_on():
    """The face's right side of the wall's shade beyond it (no edge), a print above and a mat below it of
    the face's own shade (the top and bottom edges run only 0.6 of the face's width): the two runs alone
    would put the right side at 0.75 of the height (the narrowest yawed face); the face seen square on puts
    it at the height, where it is, and face-first finds the faint entrance in it."""
    img = np.full((360, 480), 110.0, np.float32)
    cv2.fillConvexPoly(img, FACE.astype(np.int32), 150.0)
    cv2.rectangle(img, (255, 50), (345, 99), 150.0, -1)    # the print above, the face's shade
    cv2.rectangle(img, (255, 220), (345, 269), 150.0, -1)  # the mat below
    cv2.rectangle(img, (300, 100), (345, 219), 150.0, -1)  # beyond the right side: no edge
    sx = 60.0 / (BOX.width_m / 2)
    ww, wh = WINDOW.width_m / 2 * sx, WINDOW.height_m / 2 * sx
    cv2.rectangle(img, (round(240 - ww), round(160 - wh)), (round(240 + ww) - 1, round(160 + wh) - 1), 138.0, -1)
    img += np.random.default_rng(5).normal(0.0, 3.0, img.shape).astype(np.float32)
    bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    quads = face_quads_from_lines(_outlines(_small(bgr)), scale=0.5, side_px=(38.0, 180.0), aspect=1.0)
    assert min(float(np.abs(q - FACE).max()) for q in quads) <= 4.0  # 2 px of the downscaled outlines
    obs = WindowDetector().detect(bgr)
    assert obs is not None and obs.extra.get("face_first") == 1.0
    assert abs(obs.center_px[0] - 239.5) <= 1.0 and abs(obs.center_px[1] - 159.5) <= 1.0
    assert abs(float(np.ptp(obs.corners_px[:, 0])) - 2 * ww) <= 1.5
