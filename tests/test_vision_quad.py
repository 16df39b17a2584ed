"""The quad geometry the detector's coarse stage asks of every outline: the rectangle test, corner order."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from companion.config import PAPER_CAMERA, Window
from companion.vision import quad as Q


def _project(window: Window, rvec, tvec) -> np.ndarray:
    obj = np.zeros((4, 3))
    obj[:, :2] = window.corners_m()
    img, _ = cv2.projectPoints(obj, np.asarray(rvec, float), np.asarray(tvec, float), PAPER_CAMERA.K, None)
    return img.reshape(4, 2)


def _by_definition(corners: np.ndarray, window: Window) -> float:
    """The rectangle error from its definition: H (metres -> normalised image) solved as the null vector of
    the direct linear transform's 8 x 9 system (float64 SVD), then max(|log(|h1| / |h2|)|, |cos(h1, h2)|)."""
    c = PAPER_CAMERA
    rows = []
    for (x, y), (u, v) in zip(window.corners_m(), corners):
        u, v = (u - c.cx) / c.fx, (v - c.cy) / c.fy
        rows.append([x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u])
        rows.append([0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v])
    h = np.linalg.svd(np.array(rows))[2][-1].reshape(3, 3)
    h1, h2 = h[:, 0], h[:, 1]
    n1, n2 = np.linalg.norm(h1), np.linalg.norm(h2)
    return max(abs(math.log(n1 / n2)), abs(float(h1 @ h2)) / (n1 * n2))


def test_rectangle_error_is_zero_for_the_window_and_the_aspect_ratio_for_another_rectangle():
    rng = np.random.default_rng(3)
    win = Window()
    other = Window(width_m=0.48, height_m=0.36)  # aspect 1.33 against the entrance's 1.71
    for _ in range(50):
        rvec = rng.uniform(-0.3, 0.3, 3)
        tvec = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(1.0, 3.0)])
        assert Q.rectangle_error(_project(win, rvec, tvec), PAPER_CAMERA, win) < 1e-9
        err = Q.rectangle_error(_project(other, rvec, tvec), PAPER_CAMERA, win)
        assert err == pytest.approx(math.log((0.48 / 0.28) / (0.48 / 0.36)), abs=1e-9)


def test_rectangle_error_in_closed_form_agrees_with_the_solved_homography():
    rng = np.random.default_rng(5)
    win = Window()
    base = np.array([[100.0, 80.0], [220.0, 80.0], [220.0, 150.0], [100.0, 150.0]])
    for _ in range(500):
        q = base + rng.normal(0.0, rng.choice([0.5, 5.0, 20.0]), (4, 2))
        if not Q.is_convex_clockwise(q):
            continue
        want = _by_definition(q, win)
        assert Q.rectangle_error(q, PAPER_CAMERA, win) == pytest.approx(want, rel=1e-7, abs=1e-12)
        # four (x, y) pairs, as the coarse stage passes them, give the same
        assert Q.rectangle_error([tuple(p) for p in q.tolist()], PAPER_CAMERA, win) == Q.rectangle_error(
            q, PAPER_CAMERA, win)


def test_rectangle_error_of_a_degenerate_quad_is_infinite():
    line = np.array([[100.0, 100.0], [150.0, 100.0], [200.0, 100.0], [250.0, 100.0]])
    assert Q.rectangle_error(line, PAPER_CAMERA, Window()) == float("inf")
    point = np.full((4, 2), 120.0)
    assert Q.rectangle_error(point, PAPER_CAMERA, Window()) == float("inf")


def test_corner_order_from_any_start_and_direction():
    tl, tr, br, bl = (100.0, 80.0), (220.0, 84.0), (218.0, 150.0), (102.0, 147.0)
    for pts in ([br, tl, bl, tr], [tr, br, bl, tl], [bl, br, tr, tl]):
        assert Q.order_corner_list(list(pts)) == [tl, tr, br, bl]
        assert Q.order_corners(np.array(pts)).tolist() == [list(p) for p in (tl, tr, br, bl)]


def _pushed(window: Window, yaw_deg: float, distance_m: float, push_px: float) -> np.ndarray:
    """The window's image, facing the camera ``distance_m`` away turned ``yaw_deg``, with its bottom-right
    corner ``push_px`` further right: a quad no rectangle's pose fits exactly (a homography's corners
    extrapolated beyond a close, partial view are off like this)."""
    c = _project(window, (0.0, math.radians(yaw_deg), 0.0), (0.0, 0.0, distance_m))
    c[2, 0] += push_px
    return c


def test_depth_is_the_pose_s_on_a_large_quad_it_fits_within_its_size_and_eq7_on_a_small_one():
    w = Window()
    # 0.6 m inside, 25 deg of yaw, 420 px across: the pose fits within 3.4 px, 0.8 % of the diagonal, and
    # is 2 mm off where Eq. 7 (which takes the opening as facing the camera) is 29 mm long
    big = _pushed(w, 25.0, 0.6, 12.0)
    obs = Q.make_observation(big, PAPER_CAMERA, w, source="homography", confidence=1.0)
    assert 3.0 < obs.pose.reprojection_px < 0.015 * float(np.hypot(*(big[2] - big[0])))
    assert obs.depth_m == pytest.approx(obs.extra["depth_pnp_m"])
    assert abs(obs.depth_m - 0.6) < 0.005 and obs.extra["depth_width_m"] - 0.6 > 0.02
    # a far quad (2.5 m, 100 px across) pushed 16 px: its pose fits within 3.4 px, 3 % of its size, and is
    # 7 % short: Eq. 7, as before
    small = _pushed(w, 25.0, 2.5, 16.0)
    far = Q.make_observation(small, PAPER_CAMERA, w, source="contour", confidence=1.0)
    assert far.pose.reprojection_px > max(3.0, 0.015 * float(np.hypot(*(small[2] - small[0]))))
    assert far.depth_m == pytest.approx(far.extra["depth_width_m"])
    assert far.extra["depth_pnp_m"] < 2.35
