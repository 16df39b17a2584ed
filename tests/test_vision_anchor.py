"""Part 2's motion prior re-anchored on the exit's own confident fixes (:mod:`companion.vision.anchor`)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from companion.config import PAPER_CAMERA, Window
from companion.errors import InvalidArgument
from companion.vision.anchor import AnchorSettings, PriorAnchor
from companion.vision.exit import ExitFinder
from companion.vision.track import OpeningPrior, project, corners3, simulated_prior
from tests import vision_eval as E
from tests import vision_sets as V

W = Window()


def _pose(yaw_deg: float, x_m: float, y_m: float, z_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The opening's rotation and centre in the camera frame: ahead, turned ``yaw_deg`` about the camera's y."""
    r, _ = cv2.Rodrigues(np.array([0.0, math.radians(yaw_deg), 0.0]))
    return r, np.array([x_m, y_m, z_m])


def _as_prior(r: np.ndarray, t: np.ndarray, sigma_t_m: float = 0.04) -> OpeningPrior:
    rv, _ = cv2.Rodrigues(r)
    return OpeningPrior(tuple(rv.ravel()), tuple(t), sigma_t_m, math.radians(3.0))


def _with_error(r: np.ndarray, t: np.ndarray, err_r: np.ndarray, err_t: np.ndarray) -> OpeningPrior:
    """What the odometry predicts: the truth off by a fixed rigid error in the camera frame."""
    return _as_prior(err_r @ r, err_r @ t + err_t)


def _corners(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    return project(np.array([*cv2.Rodrigues(r)[0].ravel(), *t]), corners3(W), PAPER_CAMERA)


def test_the_error_measured_at_a_fix_is_taken_off_later_predictions():
    err_r, _ = cv2.Rodrigues(np.radians([1.0, -1.5, 0.5]))
    err_t = np.array([0.05, -0.03, 0.04])             # 5 cm sideways: ~30 px at 0.6 m
    anchor = PriorAnchor()
    r0, t0 = _pose(3.0, 0.02, -0.01, 0.60)
    anchor.update(_corners(r0, t0), _with_error(r0, t0, err_r, err_t), 10.0, PAPER_CAMERA, W)
    assert anchor.active and anchor.time_s == 10.0
    r1, t1 = _pose(-2.0, -0.04, 0.02, 0.75)            # the camera moved on
    raw = _with_error(r1, t1, err_r, err_t)
    fixed = anchor.apply(raw, 10.5)
    assert np.linalg.norm(np.asarray(raw.tvec_m) - t1) > 0.05
    assert np.linalg.norm(np.asarray(fixed.tvec_m) - t1) < 1e-3
    dr = cv2.Rodrigues(cv2.Rodrigues(np.asarray(fixed.rvec))[0] @ r1.T)[0]
    assert math.degrees(np.linalg.norm(dr)) < 0.05
    # declared tight at the fix, looser with the time since
    assert fixed.sigma_t_m == pytest.approx(0.01 + 0.02 * 0.5)
    assert fixed.sigma_r_rad == pytest.approx(math.radians(1.0 + 2.0 * 0.5))
    assert abs(np.array(fixed.corners_px(PAPER_CAMERA, W)) - _corners(r1, t1)).max() < 0.5


def test_the_anchor_is_dropped_once_no_tighter_than_the_prediction_or_when_time_runs_back():
    anchor = PriorAnchor(AnchorSettings(sigma_t_m=0.01, sigma_r_rad=math.radians(1.0), growth_m_s=0.02,
                                        growth_rad_s=math.radians(2.0)))
    r, t = _pose(0.0, 0.0, 0.0, 0.7)
    raw = _as_prior(r, t + [0.03, 0.0, 0.0])
    anchor.update(_corners(r, t), raw, 1.0, PAPER_CAMERA, W)
    assert anchor.apply(raw, 2.4) is not raw               # 1 cm + 2.8 cm < 4 cm
    assert anchor.apply(raw, 2.6) is raw and not anchor.active  # 4.2 cm and 4.2 deg: as loose as the prediction
    anchor.update(_corners(r, t), raw, 5.0, PAPER_CAMERA, W)
    assert anchor.apply(raw, 4.0) is raw and not anchor.active  # a new flight on the same finder


def test_a_fix_with_no_pose_leaves_the_anchor_and_bad_settings_are_refused():
    anchor = PriorAnchor()
    r, t = _pose(0.0, 0.0, 0.0, 0.7)
    anchor.update(np.full((4, 2), 100.0), _as_prior(r, t), 1.0, PAPER_CAMERA, W)  # all corners in one point
    assert not anchor.active
    for bad in ({"sigma_t_m": 0.0}, {"growth_m_s": -1.0}, {"sigma_r_rad": math.nan}):
        with pytest.raises(InvalidArgument):
            AnchorSettings(**bad)


def _judged(finder: ExitFinder, frames) -> list[str]:
    out = []
    for k, f in enumerate(frames):
        pr = simulated_prior(f.corners_px, PAPER_CAMERA, W, np.random.default_rng([0, f.group]))
        obs = finder.observe(f.image, k / 10.0, prior=pr)
        out.append(E._judge("part2", f, None if obs is None else obs.center_px, None if obs is None else obs.depth_m))
    return out


@pytest.fixture(scope="module")
def flight_300001():
    return V.flight_part2_set(1, 30, 300_001, "darker")


def test_a_wrong_fix_costs_no_frame_the_raw_prediction_finds(flight_300001):
    """A fix 40 px off (as a wrong answer would be) makes the corrected prediction miss the opening's
    edges; the raw prediction behind it is tried next, and finds the opening as it does alone."""
    f = flight_300001[3]
    raw = simulated_prior(f.corners_px, PAPER_CAMERA, W, np.random.default_rng([0, f.group]))
    alone = ExitFinder(PAPER_CAMERA, W, anchor=None).observe(f.image, 0.0, prior=raw)
    assert alone is not None and E._judge("part2", f, alone.center_px, alone.depth_m) == "found"
    finder = ExitFinder(PAPER_CAMERA, W)
    finder.anchor.update(np.asarray(f.corners_px) + [40.0, 0.0], raw, 0.0, PAPER_CAMERA, W)
    misled = finder.anchor.apply(raw, 0.1)
    assert ExitFinder(PAPER_CAMERA, W, anchor=None).observe(f.image, 0.1, prior=misled) is None
    obs = finder.observe(f.image, 0.1, prior=raw)
    assert obs is not None and obs.extra["prior_anchored"] == 1.0
    assert E._judge("part2", f, obs.center_px, obs.depth_m) == "found"
    assert np.abs(obs.corners_px - alone.corners_px).max() < 1e-6


def test_a_dark_room_flight_is_followed_from_its_first_four_sided_fix(flight_300001):
    """Tuning flight 300001, the room beyond darker: the odometry's prediction 63-75 px off all flight, and
    a rival edge 36-59 px beside a side, which the prediction's wide search holds.  Without the anchor the
    edges found the opening on 6 of 30 frames when the anchor was written; since the fourth side found on
    the second look decides against such a rival, on 21; since matches none of which lie near the
    prediction count as none, on 27 (frames 15-21 as well).  Anchored on the first fix, the prediction is
    within a few pixels and the search narrow: 27 of 30, none wrong either way."""
    frames = flight_300001
    plain, anchored = _judged(ExitFinder(PAPER_CAMERA, W, anchor=None), frames), _judged(ExitFinder(PAPER_CAMERA, W), frames)
    assert plain.count("found") >= 25 and "wrong" not in plain, plain
    assert anchored.count("found") >= 27 and "wrong" not in anchored, anchored
    assert anchored.count("found") >= plain.count("found")
