"""The exposure floor of the edge searches, and the face beyond an opening's sides."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from companion.errors import InvalidArgument
from companion.vision import quad as Q
from companion.vision import track as T
from companion.vision.edge_sides import beyond_face_ratio
from companion.vision.exit import ExitFinder
from companion.vision.exposure import EDGE_FLOOR, ExposureFloor, brightened, exposure_gain, noise_sigma
from tests.test_vision_track import CAM, WIN, _centre_error, _dark_room


def _frame(level: float, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ramp = np.linspace(-8.0, 8.0, CAM.width)[None, :] + np.zeros((CAM.height, 1))  # smooth content
    return np.clip(np.round(level + ramp + rng.normal(0.0, noise, ramp.shape)), 0, 255).astype(np.uint8)


def test_noise_sigma_measures_white_noise_and_not_smooth_content():
    assert noise_sigma(_frame(60.0)) < 0.3
    for sigma in (2.0, 4.0, 8.0):
        assert noise_sigma(_frame(80.0, sigma)) == pytest.approx(sigma, rel=0.1)


def test_a_dark_frame_is_brightened_to_the_target_within_its_limits():
    assert exposure_gain(_frame(120.0, 1.0)) == 1.0                     # exposed about mid-grey: as it is
    assert exposure_gain(_frame(60.0, 1.0)) == 1.0                      # not dark (a median of 50 or more)
    assert exposure_gain(_frame(40.0, 1.0)) == pytest.approx(2.5, rel=0.03)
    assert exposure_gain(_frame(40.0, 1.0), ExposureFloor(dark_below_dn=41.0, target_dn=41.0)) == 1.0  # under 1.05
    assert exposure_gain(_frame(15.0, 1.0)) == 4.0                      # at most 4 x
    # the noise it amplifies kept under 5 levels: sigma 2 -> 2.5 x, sigma 8 -> not brightened
    assert exposure_gain(_frame(25.0, 2.0)) == pytest.approx(2.5, rel=0.1)
    assert exposure_gain(_frame(25.0, 8.0)) == 1.0
    # a lit region (the brightest percent at 200) is not saturated: at most 240 / 200
    lit = _frame(40.0, 1.0)
    lit[:, :60] = 200
    assert exposure_gain(lit) == pytest.approx(1.2, rel=0.02)
    img = np.dstack([_frame(30.0)] * 3)
    assert brightened(img, 1.0) is img
    assert int(brightened(img, 3.0)[0, 240, 0]) == 3 * int(img[0, 240, 0])
    assert brightened(np.full((4, 4), 200.0, np.float32), 2.0).max() == 255.0
    with pytest.raises(InvalidArgument):
        ExposureFloor(target_dn=0.0)
    with pytest.raises(InvalidArgument):
        ExposureFloor(max_gain=0.5)
    with pytest.raises(InvalidArgument):
        ExposureFloor(target_dn=250.0, max_bright_dn=240.0)
    with pytest.raises(InvalidArgument):
        ExposureFloor(dark_below_dn=120.0)


def test_a_dark_frame_of_the_dark_room_is_refined_brightened_and_not_as_it_is():
    """The dark-room opening exposed at 0.15 (median 17 grey levels, noise sigma 1 per channel): its edges
    step by 3-12 levels, below the searches' thresholds; brightened (4 x by the contours' floor, 5.9 x by
    the edge search's own) all four sides are found, within 0.5 px, where the frame as it is gives no
    answer."""
    img, corners = _dark_room()
    rng = np.random.default_rng(1)
    dark = np.clip(np.round(img * 0.15 + rng.normal(0.0, 1.0, img.shape)), 0, 255).astype(np.uint8)
    truth = Q.solve_pose(corners, CAM, WIN)
    prior = T.OpeningPrior(tuple(truth.rvec), tuple(np.asarray(truth.center_cam_m) + [0.01, 0.015, 0.02]))
    gray = cv2.cvtColor(dark, cv2.COLOR_BGR2GRAY)
    assert exposure_gain(gray) == 4.0
    assert exposure_gain(gray, EDGE_FLOOR) == pytest.approx(100.0 / np.median(gray[::4, ::4]))
    fit, why = T.refine_on_edges(gray, prior, CAM, WIN, color=dark)
    assert fit is not None, why
    assert fit.sides == (True, True, True, True) and _centre_error(fit, corners) < 0.5
    fit, why = T.refine_on_edges(gray, prior, CAM, WIN, color=dark, exposure=None)
    assert fit is None and "need a horizontal and a vertical side" in why


def test_a_side_at_a_print_above_the_opening_has_the_face_within_it():
    """The dark-room opening, and a light print on the wall 17-42 px above it.  The opening's own sides have
    the wall beyond them (ratio under 1); a quad 17 px higher, its top on the print's lower edge and its
    bottom on the horizon inside the opening, has the wall within its top and the print beyond: a ratio
    over 10, which neither an answer (8) nor a reference (2) may have."""
    img, corners = _dark_room()
    top = int(round(corners[0, 1]))
    cv2.rectangle(img, (int(corners[0, 0]) - 30, top - 42), (int(corners[1, 0]) + 30, top - 17), (215, 225, 230), -1)
    assert beyond_face_ratio(img, corners) < 1.0
    wrong = corners - [0.0, 17.0]
    assert beyond_face_ratio(img, wrong) > 10.0
    finder = ExitFinder(CAM, WIN)
    obs = Q.make_observation(corners, CAM, WIN, source="edges", confidence=1.0,
                             extra={"edge_sides": 4.0, "edge_second_looks": 0.0, "edge_face_ratio": 1.5})
    assert finder._capturable(obs)
    assert not finder._capturable(Q.make_observation(corners, CAM, WIN, source="edges", confidence=1.0,
                                                     extra={**obs.extra, "edge_face_ratio": 3.0}))


def test_a_dark_noisy_frame_is_brightened_more_for_the_edge_search_than_for_contours():
    """The dark-room opening exposed at 0.1 (median 10) with noise sigma 6 per channel (3.4 in grey): the
    contours' floor, noise kept under 5 levels, brightens it 1.5 x, and its sides step by under the edge
    threshold; the edge search's own floor (``EDGE_FLOOR``: noise under 15 levels, which the mean over a
    side's profiles averages down) brightens it 4.4 x and finds the opening within 1 px in 7 of 8 draws."""
    img, corners = _dark_room()
    truth = Q.solve_pose(corners, CAM, WIN)
    prior = T.OpeningPrior(tuple(truth.rvec), tuple(np.asarray(truth.center_cam_m) + [0.01, 0.015, 0.02]))
    found = []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        dark = np.clip(np.round(img * 0.1 + rng.normal(0.0, 6.0, img.shape)), 0, 255).astype(np.uint8)
        gray = cv2.cvtColor(dark, cv2.COLOR_BGR2GRAY)
        assert exposure_gain(gray) == pytest.approx(1.5, abs=0.05)
        assert exposure_gain(gray, EDGE_FLOOR) == pytest.approx(4.45, abs=0.1)
        fit, why = T.refine_on_edges(gray, prior, CAM, WIN, color=dark, exposure=ExposureFloor())
        assert fit is None and "need a horizontal and a vertical side" in why
        fit, why = T.refine_on_edges(gray, prior, CAM, WIN, color=dark)  # EDGE_FLOOR, the default
        if fit is not None:
            found.append(_centre_error(fit, corners))
    assert len(found) >= 7 and max(found) < 1.0
