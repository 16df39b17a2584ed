"""The box face's evidence (companion.vision.face): the face-first gate (face_ring_contrast: is the middle
of the opening a face outline predicts darker than the face around it?), the colour face-first, and
side_support / FaceEvidence (is a side of the predicted face an edge between two surfaces?)."""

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


def _colour_scene(inside_bgr: tuple[float, float, float] | None, noise: float = 5.0, seed: int = 3,
                  sag_px: float = 0.0):
    """A full-size BGR frame (the paper's camera) of a grey wall with a tan box face 3 m away, frontal,
    whose opening (truth corners returned) shows an inside of ``inside_bgr``: of the face's grey
    level but another colour (grey-green against tan), or None: a plain panel, no opening.  ``sag_px``:
    the opening's bottom right corner drawn that much lower (its outline then no rectangle's image)."""
    from companion.config import PAPER_CAMERA as K

    def proj(x_m, y_m):  # a point on the face plane at 3 m, metres right / down of the face centre
        return K.cx + K.fx * x_m / 3.0, K.cy + K.fy * y_m / 3.0

    def quad(hw, hh, dy=0.0):
        return np.array([proj(-hw, -hh + dy), proj(hw, -hh + dy), proj(hw, hh + dy), proj(-hw, hh + dy)])

    img = np.empty((K.height, K.width, 3), np.float32)
    img[:] = (112.0, 110.0, 108.0)                       # the wall, grey ~110
    face = quad(BOX.width_m / 2, BOX.height_m / 2)
    cv2.fillConvexPoly(img, np.round(face).astype(np.int32), (40.0, 60.0, 76.0))   # tan face, grey ~62
    opening = quad(WINDOW.width_m / 2, WINDOW.height_m / 2)
    if inside_bgr is not None:
        drawn = opening + np.array([[0.0, 0.0], [0.0, 0.0], [0.0, sag_px], [0.0, 0.0]])
        cv2.fillConvexPoly(img, np.round(drawn).astype(np.int32), inside_bgr)
    img = cv2.GaussianBlur(img, (3, 3), 0.8)
    img += np.random.default_rng(seed).normal(0.0, noise, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8), opening


def test_an_opening_of_the_faces_grey_level_but_another_colour_is_found_in_colour():
    """Lit about as the face and of another colour, the opening has no grey contrast (the grey pipeline
    and grey face-first see nothing); face-first refines it on the frame projected on the colour step."""
    from companion.vision.detector import WindowDetector

    inside = (41.0, 66.0, 62.0)  # grey-green: grey 0.114 B + 0.587 G + 0.299 R within 1 level of the face's
    grey = lambda c: 0.114 * c[0] + 0.587 * c[1] + 0.299 * c[2]  # noqa: E731
    assert abs(grey(inside) - grey((40.0, 60.0, 76.0))) < 1.0
    found = 0
    for seed in range(4):
        img, truth = _colour_scene(inside, seed=seed)
        assert WindowDetector(face_first_colour=None).detect(img) is None
        o = WindowDetector().detect(img)
        assert o is not None and o.extra.get("colour") == 1.0
        err = np.hypot(*(np.array(o.center_px) - truth.mean(axis=0)))
        assert err < 2.0, err
        assert abs(o.depth_m - 3.0) < 0.15, o.depth_m  # the acceptance tolerance, 5 %
        found += 1
    assert found == 4
    # a plain panel of the face's shape, nothing of another colour in it: nothing found
    for seed in range(4):
        img, _ = _colour_scene(None, seed=seed)
        assert WindowDetector().detect(img) is None


def test_a_face_side_whose_background_changes_along_it_is_supported_half_by_half():
    """side_support in colour, halves=True: the top of a tan face with a dark print above its left half and
    the light wall above its right half; one colour step for the whole side cancels the two (not
    supported), each half on its own step finds the edge.  A plain wall there: unsupported either way."""
    from companion.vision.face import side_support

    img = np.full((360, 480, 3), (100.0, 140.0, 170.0), np.float32)    # light wall
    quad = np.array([[140.0, 100.0], [340.0, 100.0], [340.0, 300.0], [140.0, 300.0]])
    cv2.rectangle(img, (100, 40), (239, 99), (20.0, 50.0, 70.0), -1)   # a dark print above the left half
    cv2.fillConvexPoly(img, quad.astype(np.int32), (60.0, 95.0, 120.0))  # the tan face: halfway between
    img += np.random.default_rng(2).normal(0.0, 3.0, img.shape).astype(np.float32)
    img = np.clip(img, 0, 255).astype(np.uint8)
    whole = side_support(img, quad, band=4.0, sides=(0,))[0]
    halves = side_support(img, quad, band=4.0, sides=(0,), halves=True)[0]
    assert whole is not None and not whole[1]
    assert halves is not None and halves[1] and halves[0] >= 0.8
    plain = np.clip(np.full((360, 480, 3), 150.0) + np.random.default_rng(3).normal(0, 3.0, (360, 480, 3)),
                    0, 255).astype(np.uint8)
    assert not side_support(plain, quad, band=4.0, sides=(0,), halves=True)[0][1]


def test_a_hint_is_refined_under_the_same_checks_and_a_bad_one_is_refused():
    """detect's ``hint_px``: on a plain face-shaped panel (no opening of any colour in it) a hint at the
    opening's place finds nothing; a hint off the frame or no quad is ignored; a malformed one is an
    error that says what it needs."""
    from companion.errors import InvalidArgument
    from companion.vision.detector import WindowDetector

    det = WindowDetector()
    for seed in range(3):
        img, truth = _colour_scene(None, seed=seed)
        assert det.detect(img, hint_px=truth + 1.0) is None
    img, truth = _colour_scene((41.0, 66.0, 62.0))
    assert det.detect(img, hint_px=truth + np.array([400.0, 0.0])) is not None  # ignored: the search finds it
    assert det.detect(img, hint_px=truth[::-1]) is not None                    # not clockwise: ignored
    with pytest.raises(InvalidArgument, match="4 x 2"):
        det.detect(img, hint_px=np.zeros(6))
    with pytest.raises(InvalidArgument, match="finite"):
        det.detect(img, hint_px=np.full((4, 2), np.nan))


def test_an_edge_with_the_same_surface_on_both_sides_is_an_edge_but_no_face_side():
    """side_support's ``min_step``: a thin dark line along the top of a predicted face (a stripe of the
    wall's grain, a clutter's outline) has a strong gradient at the line and every profile agrees on it,
    yet the wall is the same on both sides: an edge, not a side of the face.  A face 15 grey levels lighter
    than the wall is both; in grey as in colour."""
    from companion.vision.face import side_support

    quad = np.array([[140.0, 100.0], [340.0, 100.0], [340.0, 300.0], [140.0, 300.0]])
    noise = np.random.default_rng(4).normal(0.0, 3.0, (360, 480, 3)).astype(np.float32)
    line = np.full((360, 480, 3), (100.0, 120.0, 140.0), np.float32)
    cv2.line(line, (120, 100), (360, 100), (60.0, 75.0, 90.0), 2)
    face = np.full((360, 480, 3), (100.0, 120.0, 140.0), np.float32)
    cv2.fillConvexPoly(face, quad.astype(np.int32), (115.0, 135.0, 155.0))
    for img in (line, face):
        img += noise
    line, face = (np.clip(x, 0, 255).astype(np.uint8) for x in (line, face))
    for as_grey in (False, True):
        def top(img, step):
            src = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32) if as_grey else img
            return side_support(src, quad, band=4.0, sides=(0,), min_step=step)[0]
        on_line, on_face = top(line, 5.0), top(face, 5.0)
        assert on_line.edge and on_line.agree >= 0.9 and not on_line.supported, on_line
        assert on_face.edge and on_face.supported, on_face
        assert top(line, 0.0).supported  # without the region test the line passes, as it used to


def test_a_face_is_confirmed_by_its_found_sides_or_by_its_whole_outlines_edges():
    """FaceEvidence.ok: all sides in view but one, at least two; or every side's edge found (a face about
    the wall's shade steps by less than the region test asks on a side or two)."""
    from companion.vision.face import FaceEvidence

    assert FaceEvidence(4, 3, edges=3).ok()
    assert not FaceEvidence(4, 2, edges=3).ok()
    assert FaceEvidence(4, 2, edges=4).ok()
    assert FaceEvidence(3, 2, edges=2).ok() and not FaceEvidence(3, 1, edges=2).ok()
    assert FaceEvidence(2, 2, edges=2).ok() and not FaceEvidence(2, 1, edges=1).ok()
    assert FaceEvidence(0, 0).ok()  # nothing in view: nothing decided


def _shaded_face_scene(seed: int = 0):
    """A frontal view from 2 m of a box face 2 grey levels off the wall's shade, three of its sides drawn
    as dark folds (edges with the same surface both sides), the bottom none; the opening dark.  Returns the
    frame and the opening's true corners."""
    from companion.config import PAPER_CAMERA as K

    def quad(hw, hh, z=2.0):
        return np.array([[K.cx + K.fx * x / z, K.cy + K.fy * y / z] for x, y in
                         ((-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh))])

    img = np.full((K.height, K.width, 3), (110.0, 120.0, 130.0), np.float32)
    face = quad(BOX.width_m / 2, BOX.height_m / 2)
    cv2.fillConvexPoly(img, np.round(face).astype(np.int32), (112.0, 122.0, 132.0))
    for a, b in ((0, 1), (1, 2), (3, 0)):  # top, right, left: a fold's shadow line; the bottom: none
        cv2.line(img, tuple(np.round(face[a]).astype(int)), tuple(np.round(face[b]).astype(int)),
                 (95.0, 105.0, 115.0), 1)
    opening = quad(WINDOW.width_m / 2, WINDOW.height_m / 2)
    cv2.fillConvexPoly(img, np.round(opening).astype(np.int32), (35.0, 40.0, 45.0))
    img = cv2.GaussianBlur(img, (3, 3), 0.7)
    img += np.random.default_rng(seed).normal(0.0, 2.0, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8), opening


def test_a_face_held_by_its_edges_where_the_hint_puts_the_entrance_and_not_at_first_sight():
    """Three sides of a face about the wall's shade show edges but no step to the wall: at first sight
    (no hint) that is no face (a decoy's chance edges look the same), where the caller's hint (the entrance
    seen in the frames before) puts the entrance it is; a hint elsewhere changes nothing."""
    from companion.vision.detector import WindowDetector

    for seed in range(3):
        img, truth = _shaded_face_scene(seed)
        d = WindowDetector()
        assert d.detect(img) is None
        off = truth + np.array([0.06 * (truth[1, 0] - truth[0, 0]), 0.0])  # the hint 6 % of the width aside
        o = d.detect(img, hint_px=off)
        assert o is not None and np.hypot(*(np.array(o.center_px) - truth.mean(axis=0))) < 1.5
        assert abs(o.depth_m - 2.0) < 0.1
        far = truth + np.array([-150.0, 0.0])
        assert d.detect(img, hint_px=far) is None
        assert WindowDetector(face_min_step=0.0).detect(img) is not None  # as before the region test


def test_the_colour_projection_is_the_whole_frames_around_the_face_and_nothing_beyond():
    """colour_projection projects and blurs only the face's bounding box and a margin: there it is the
    whole frame's projection (to float32 rounding), and zero farther out; a face cut by the image border
    is projected up to the border."""
    from companion.vision.face import _PROJECTED_MARGIN_PX, colour_projection, face_ring_step

    rng = np.random.default_rng(4)
    img = np.clip(rng.normal(128.0, 40.0, (360, 480, 3)), 0, 255).astype(np.uint8)
    img = cv2.GaussianBlur(img, (5, 5), 0)
    small = cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    for face in (np.array([[150.0, 90.0], [330.0, 96.0], [326.0, 270.0], [146.0, 262.0]]),
                 np.array([[-40.0, -30.0], [120.0, -28.0], [118.0, 130.0], [-42.0, 128.0]])):
        out = colour_projection(img, small, face, Window(), Box(), scale=0.5, min_step=0.0, step_to=32.0)
        step = face_ring_step(small, face, Window(), Box(), scale=0.5)
        size = float(np.linalg.norm(step))
        u = (max(1.0, 32.0 / size) * step / size).astype(np.float32).reshape(1, 3)
        whole = cv2.GaussianBlur(cv2.transform(img.astype(np.float32), u), (7, 7), 0)
        x0, y0 = np.maximum(np.floor(face.min(axis=0)).astype(int) - _PROJECTED_MARGIN_PX, 0)
        x1, y1 = np.minimum(np.ceil(face.max(axis=0)).astype(int) + _PROJECTED_MARGIN_PX + 1, (480, 360))
        np.testing.assert_allclose(out[y0:y1, x0:x1], whole[y0:y1, x0:x1], atol=1e-3)
        assert out.shape == (360, 480) and np.abs(whole[y0:y1, x0:x1]).max() > 10.0
        beyond = np.ones(out.shape, bool)
        beyond[y0:y1, x0:x1] = False
        assert beyond.any() and not out[beyond].any()
