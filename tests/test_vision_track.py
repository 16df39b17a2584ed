"""Part 2 from the vehicle's motion: the opening predicted from odometry and refined on its edges."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from companion.config import PAPER_CAMERA, Window
from companion.errors import InvalidArgument
from companion.vision import edge_sides
from companion.vision import quad as Q
from companion.vision import track as T
from companion.vision.homography import HomographyLocator
from sitl.broad import HELDOUT_BASE
from tests import vision_sets as V

CAM, WIN = PAPER_CAMERA, Window()


def _judge(f, corners) -> str:
    if corners is None:
        return "none"
    obs = Q.make_observation(corners, CAM, WIN, source="edges", confidence=1.0)
    err = math.hypot(obs.center_px[0] - f.center_px[0], obs.center_px[1] - f.center_px[1])
    return "found" if err <= 8 and abs(obs.depth_m - f.depth_m) <= 0.1 * f.depth_m else "wrong"


def test_prior_from_odometry_puts_the_opening_where_the_pinhole_model_does():
    # the exit at x = 2 m north, looked through heading north; the vehicle 0.7 m before it, level
    centre = np.array([2.0, 0.3, -1.0])
    level = T.prior_from_odometry(centre, 0.0, centre - [0.7, 0.0, 0.0], 0.0, 0.0, 0.0)
    c = level.corners_px(CAM, WIN)
    assert Q.diagonal_center(c) == pytest.approx((CAM.cx, CAM.cy), abs=1e-6)
    assert Q.width_px(c) == pytest.approx(CAM.fx * WIN.width_m / 0.7, rel=1e-6)
    assert c[0, 0] < c[1, 0] and c[0, 1] < c[3, 1]  # TL left of TR, above BL
    # yawed 10 deg right (clockwise from above): the opening moves left by fx tan(10 deg)
    yawed = T.prior_from_odometry(centre, 0.0, centre - [0.7, 0.0, 0.0], 0.0, 0.0, math.radians(10))
    u, v = Q.diagonal_center(yawed.corners_px(CAM, WIN))
    assert u == pytest.approx(CAM.cx - CAM.fx * math.tan(math.radians(10)), abs=1e-6)
    # 5 cm to the right of the axis (east): the opening 5 cm left of the optical axis; 10 cm up: below it
    moved = T.prior_from_odometry(centre, 0.0, centre - [0.7, -0.05, 0.10], 0.0, 0.0, 0.0)
    u, v = Q.diagonal_center(moved.corners_px(CAM, WIN))
    assert u == pytest.approx(CAM.cx - CAM.fx * 0.05 / 0.7, abs=1e-6)
    assert v == pytest.approx(CAM.cy + CAM.fy * 0.10 / 0.7, abs=1e-6)
    # facing west through an opening looked through heading west: the same view
    west = T.prior_from_odometry(centre, math.pi, centre + [0.7, 0.0, 0.0], 0.0, 0.0, math.pi)
    assert np.allclose(west.corners_px(CAM, WIN), c, atol=1e-6)


def test_prior_rejects_bad_values():
    with pytest.raises(InvalidArgument):
        T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, -0.5))
    with pytest.raises(InvalidArgument):
        T.OpeningPrior((0.0, float("nan"), 0.0), (0.0, 0.0, 0.5))
    with pytest.raises(InvalidArgument):
        T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, 0.5), sigma_t_m=0.0)


@pytest.fixture(scope="module")
def inside_frames():
    """Held-out broadened synthetic views from inside (dim, plain interiors, half of them partial)."""
    return V.synthetic_set("part2", 40, HELDOUT_BASE + 600_000)


def test_edges_alone_locate_the_opening_and_never_give_a_wrong_answer(inside_frames):
    rng = np.random.default_rng(3)
    verdicts = []
    for f in inside_frames:
        prior = T.simulated_prior(f.corners_px, CAM, WIN, rng)
        fit, why = T.refine_on_edges(cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY), prior, CAM, WIN)
        assert (fit is None) == bool(why)
        verdicts.append(_judge(f, None if fit is None else fit.corners_px))
    # the prediction alone is off by tens of pixels (3 cm, 1.5 deg per axis): the edges make it right
    assert verdicts.count("wrong") == 0
    assert verdicts.count("found") >= 0.4 * len(verdicts)


def test_a_prior_that_points_at_plain_wall_gives_no_answer(inside_frames):
    """The prediction 30 cm to the side of the opening: whatever edges lie there, no answer or a right one."""
    for f in inside_frames[:12]:
        pose = Q.solve_pose(f.corners_px, CAM, WIN)
        t = np.asarray(pose.center_cam_m) + [0.30, 0.0, 0.0]
        prior = T.OpeningPrior(pose.rvec, tuple(t))
        fit, why = T.refine_on_edges(cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY), prior, CAM, WIN)
        assert fit is None and why.startswith("edges:")


def test_locator_with_a_prior_finds_more_and_stays_right(inside_frames):
    rng = np.random.default_rng(5)
    plain, helped, sources = [], [], []
    loc = group = None
    for f in inside_frames:
        if f.group != group:
            group = f.group
            try:
                loc = HomographyLocator(f.ref[0], f.ref[1], CAM, WIN, track=False)
            except Exception:  # noqa: BLE001 - a wall too plain for a reference
                loc = None
        if loc is None:
            continue
        o1 = loc.locate(f.image)
        o2 = loc.locate(f.image, prior=T.simulated_prior(f.corners_px, CAM, WIN, rng))
        plain.append(_judge(f, None if o1 is None else o1.corners_px))
        helped.append(_judge(f, None if o2 is None else o2.corners_px))
        if o2 is not None:
            sources.append(o2.source)
    assert helped.count("wrong") == 0 and plain.count("wrong") == 0
    assert helped.count("found") >= plain.count("found") + 3
    assert "edges" in sources and "homography" in sources


def test_a_homography_of_few_inliers_is_checked_on_the_edges(inside_frames):
    """The opening's edges confirm the true corners and refuse them moved by 12 px."""
    f = next(f for f in inside_frames if not f.partial)
    loc = HomographyLocator(f.ref[0], f.ref[1], CAM, WIN, track=False)
    gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
    loc._gray = gray.astype(np.float32)
    assert loc._edges_confirm(gray, f.corners_px)
    assert not loc._edges_confirm(gray, f.corners_px + [12.0, 0.0])
    assert "edges put it" in loc.last_check.reason


def test_a_side_near_the_frame_border_is_found():
    """A bright opening whose top side is 30 px below the frame's top edge (closer than the prior's
    search range): all four sides are found and the centre is right; a side on the border itself is not."""
    pose = T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, 0.70))
    corners = pose.corners_px(CAM, WIN)
    shift = 30.0 - corners[:, 1].min()
    corners = corners + [0.0, shift]
    img = np.full((CAM.height, CAM.width), 60, np.uint8)
    cv2.fillPoly(img, [np.round(corners * 16).astype(np.int32)], 190, lineType=cv2.LINE_AA, shift=4)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    truth = Q.solve_pose(corners, CAM, WIN)
    prior = T.OpeningPrior(tuple(truth.rvec), tuple(np.asarray(truth.center_cam_m) + [0.02, -0.02, 0.03]))
    fit, why = T.refine_on_edges(img, prior, CAM, WIN)
    assert fit is not None, why
    assert fit.sides == (True, True, True, True)
    u, v = Q.diagonal_center(fit.corners_px)
    cu, cv_ = Q.diagonal_center(corners)
    assert math.hypot(u - cu, v - cv_) < 1.0
    # the same opening cut by the frame's top edge 2 px below its top side: that side is not the border
    cut = img.copy()
    cut[: int(corners[:, 1].min()) + 2] = 190
    fit, why = T.refine_on_edges(cut, prior, CAM, WIN)
    assert fit is None or not fit.sides[0]


def _opening_with_strip(strip_px: float) -> tuple[np.ndarray, np.ndarray]:
    """A bright opening (190) on a dark wall (60), its right side out of the frame, and, seen through it along
    its bottom, a ``strip_px`` band darker, nearer the wall's grey (the room's floor): the opening's true bottom
    edge faint, the strip's top edge strong and of the same polarity."""
    pose = T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, 0.80))
    corners = pose.corners_px(CAM, WIN) + [200.0, 0.0]  # right side beyond the frame's right edge
    img = np.full((CAM.height, CAM.width), 60, np.uint8)
    cv2.fillPoly(img, [np.round(corners * 16).astype(np.int32)], 190, lineType=cv2.LINE_AA, shift=4)
    if strip_px > 0:
        band = corners.copy()
        band[0, 1] = band[1, 1] = corners[3, 1] - strip_px
        cv2.fillPoly(img, [np.round(band * 16).astype(np.int32)], 95, lineType=cv2.LINE_AA, shift=4)
    return cv2.GaussianBlur(img, (0, 0), 0.8), corners


def test_a_side_with_a_rival_edge_beyond_it_and_nothing_to_decide_gives_no_answer():
    """Three sides in view, no matches: a bottom side found on the strip's edge inside the opening, with the
    opening's own faint edge beyond it, is not trusted (without the check it put the centre 22 px off);
    without the strip the same opening is found."""
    img, corners = _opening_with_strip(0.0)
    truth = Q.solve_pose(corners, CAM, WIN)
    prior = T.OpeningPrior(tuple(truth.rvec), tuple(np.asarray(truth.center_cam_m) + [0.0, -0.01, 0.0]))
    fit, why = T.refine_on_edges(img, prior, CAM, WIN)
    assert fit is not None, why
    assert fit.sides == (True, False, True, True)
    cu, cv_ = Q.diagonal_center(corners)
    assert math.hypot(*(np.subtract(Q.diagonal_center(fit.corners_px), (cu, cv_)))) < 1.0
    img, _ = _opening_with_strip(22.0)
    fit, why = T.refine_on_edges(img, prior, CAM, WIN)
    assert fit is None, np.subtract(Q.diagonal_center(fit.corners_px), (cu, cv_))
    assert "rival edge" in why


def test_three_sides_whose_fourth_would_lie_where_nothing_changes_are_refused_with_matches_the_fit_drops():
    """A bright region wider than the opening, its top, left and bottom edges the opening's, its right edge
    beyond the frame: the fit of the three puts the right side 13 px from the frame's right border, where
    the bright region goes on (nothing changes across it) and too little of the top goes on past its corner
    to tell: refused.  Two matches near the prediction that the fit does not explain (9 and 12 px off) take
    no part in it, and the fit is refused as without them (before, matches offered at all spared a fit the
    check)."""
    corners = T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, 0.80)).corners_px(CAM, WIN) + [80.0, 0.0]
    wide = corners.copy()
    wide[[1, 2], 0] += 200.0
    img = np.full((CAM.height, CAM.width), 90, np.uint8)
    cv2.fillPoly(img, [np.round(wide * 16).astype(np.int32)], 190, lineType=cv2.LINE_AA, shift=4)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    truth = Q.solve_pose(corners, CAM, WIN)
    prior = T.OpeningPrior(tuple(truth.rvec), tuple(truth.center_cam_m))
    fit, why = T.refine_on_edges(img, prior, CAM, WIN)
    assert fit is None and "right side, not found, would lie where nothing changes" in why, why
    p3 = np.array([[0.3, 0.0, 0.0], [0.32, 0.05, 0.0]])
    pp = edge_sides.project(np.array([*truth.rvec, *truth.center_cam_m]), p3, CAM) + [9.0, -7.0]
    fit, why = T.refine_on_edges(img, prior, CAM, WIN, points3=p3, points_px=pp)
    assert fit is None and "nothing changes" in why, (why, None if fit is None else fit.matches)


def test_matches_none_of_which_lie_near_the_prediction_are_no_matches():
    """The bright region wider than the opening with the right side in view: the top runs on past the fit's
    top-right corner, so the fit of three is refused; matches from elsewhere on the frame (beyond the search
    range) change nothing (they spared the fit that check before: 2 of 3 wrong answers on 600 fresh SITL
    frames from inside, a side on the box's inner corner, 88-93 px off)."""
    corners = T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, 0.80)).corners_px(CAM, WIN)
    wide = corners.copy()
    wide[[1, 2], 0] += 0.45 * (corners[1, 0] - corners[0, 0])
    img = np.full((CAM.height, CAM.width), 90, np.uint8)
    cv2.fillPoly(img, [np.round(wide * 16).astype(np.int32)], 190, lineType=cv2.LINE_AA, shift=4)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    truth = Q.solve_pose(corners, CAM, WIN)
    prior = T.OpeningPrior(tuple(truth.rvec), tuple(truth.center_cam_m))
    far3, far_px = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]), np.array([[5.0, 5.0], [470.0, 350.0]])
    for kw in ({}, {"points3": far3, "points_px": far_px}):
        fit, why = T.refine_on_edges(img, prior, CAM, WIN, **kw)
        assert fit is None and "runs on past a corner" in why, (kw, why)


_WALL_BGR = (150, 110, 120)  # a pinkish wall, grey 118


def _dark_room(shift_px: float = 0.0, floor_grey: int = 118, depth_m: float = 0.75, horizon: float = 0.8):
    """From inside: the opening (``shift_px`` to the right) showing a dark room above its floor's horizon
    (``horizon`` of the way down) and the lit floor below, grey ``floor_grey`` (118: the wall's grey, in another
    colour), on a plain wall; BGR image and the opening's corners."""
    corners = T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, depth_m)).corners_px(CAM, WIN) + [shift_px, 0.0]
    img = np.empty((CAM.height, CAM.width, 3), np.uint8)
    img[:] = _WALL_BGR
    cv2.fillPoly(img, [np.round(corners * 16).astype(np.int32)], (floor_grey,) * 3, lineType=cv2.LINE_AA, shift=4)
    room = corners.copy()
    room[2:, 1] = corners[0, 1] + horizon * (corners[3, 1] - corners[0, 1])
    cv2.fillPoly(img, [np.round(room * 16).astype(np.int32)], (40, 40, 40), lineType=cv2.LINE_AA, shift=4)
    return cv2.GaussianBlur(img, (0, 0), 0.8), corners


def _refine_off(img, corners, dt, color: bool = True):
    """:func:`T.refine_on_edges` on ``img`` from the true pose moved by ``dt`` (m), with or without colour."""
    truth = Q.solve_pose(corners, CAM, WIN)
    prior = T.OpeningPrior(tuple(truth.rvec), tuple(np.asarray(truth.center_cam_m) + dt))
    return T.refine_on_edges(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), prior, CAM, WIN, color=img if color else None)


def _centre_error(fit, corners) -> float:
    return math.hypot(*np.subtract(Q.diagonal_center(fit.corners_px), Q.diagonal_center(corners)))


def test_a_horizon_taken_for_the_bottom_is_found_out_by_leaving_each_side_out():
    """The whole opening in view, its floor's edge against the wall invisible in grey: the bottom side is found
    on the horizon, 5.6 cm inside the opening, and the four sides do not fit one opening.  Left out in turn:
    without the top, the sides and the horizon fit an opening 5.6 cm higher, whose top would lie on plain wall
    (no colour step across it: refused); without the bottom, the true opening, whose bottom separates the
    floor from the wall in colour, and is found there on the second look in colour.  The answer is the true
    opening on all four sides, within 1 px and 1 %."""
    img, corners = _dark_room()
    fit, why = _refine_off(img, corners, [0.01, 0.015, 0.02])
    assert fit is not None, why
    assert fit.sides == (True, True, True, True)
    assert _centre_error(fit, corners) < 1.0
    assert abs(Q.width_depth_m(fit.corners_px, CAM, WIN) / 0.75 - 1.0) < 0.01
    # in grey alone the region steps cannot tell the two fits apart: no answer rather than a wrong one
    fit, why = _refine_off(img, corners, [0.01, 0.015, 0.02], color=False)
    assert fit is None, why


def _print_beyond_right(img, corners, gap_px: float = 30.0, width_px: float = 25.0, grey: int = 95) -> None:
    """A grey bar on the wall ``gap_px`` beyond the opening's right side, taller than the opening: its far
    edge is a rival of the right side's, of its polarity and a quarter of its strength."""
    x = corners[1:3, 0].max()
    bar = np.array([[x + gap_px, corners[1, 1] - 30], [x + gap_px + width_px, corners[1, 1] - 30],
                    [x + gap_px + width_px, corners[2, 1] + 30], [x + gap_px, corners[2, 1] + 30]])
    cv2.fillPoly(img, [np.round(bar).astype(np.int32)], (grey,) * 3)


def test_the_fourth_side_found_where_the_fit_puts_it_decides_against_a_rival_whose_is_not():
    """The dark-room opening (its floor's edge against the wall visible in colour only) with a bar on the
    wall beyond its right side, whose far edge, 53 px out, rivals the right side.  No match pins the fit;
    the fit of the top, the sides and the bottom found on the second look in colour stands against the
    rival's fit (the bar's edge for the right side), whose bottom would lie on plain wall: the true opening
    within 1 px.  Where the rival's bottom finds an edge too (a light panel below), no answer."""
    img, corners = _dark_room()
    _print_beyond_right(img, corners)
    fit, why = _refine_off(img, corners, [0.01, 0.015, 0.02])
    assert fit is not None, why
    assert fit.sides == (True, True, True, True)
    assert _centre_error(fit, corners) < 1.0
    rival_bottom = corners[1, 1] + (corners[2, 1] - corners[1, 1]) * (corners[1, 0] - corners[0, 0] + 55.0) / (
        corners[1, 0] - corners[0, 0])  # the rival's opening, 55 px wider, of the same aspect
    cv2.rectangle(img, (60, int(round(rival_bottom))), (479, int(round(rival_bottom)) + 46), (200, 200, 200), -1)
    fit, why = _refine_off(img, corners, [0.01, 0.015, 0.02])
    assert fit is None and "rival edge" in why, why


def test_a_second_look_on_a_print_where_the_horizon_puts_the_top_does_not_confirm_it():
    """The dark-room opening, and a dark print on the wall just where the sides and the horizon (taken for
    the bottom) put the top of an opening 5.6 cm higher: the print's lower edge steps from the wall to
    something darker going out, where an opening's sides step from what is seen through it to the wall.
    That top does not confirm the wrong fit; the answer is the true opening, within 1 px."""
    img, corners = _dark_room()
    top = corners[0, 1] - 0.2 * (corners[3, 1] - corners[0, 1])  # the top of the fit on the horizon
    cv2.rectangle(img, (int(corners[0, 0]) - 40, int(round(top)) - 25), (int(corners[1, 0]) + 40, int(round(top))),
                  (50, 50, 50), -1)
    fit, why = _refine_off(img, corners, [0.01, 0.015, 0.02])
    assert fit is not None, why
    assert _centre_error(fit, corners) < 1.0


def test_a_fit_whose_sides_run_on_past_its_corners_is_refused_and_the_next_edge_out_tried():
    """The opening's right side out of the frame, the floor lighter than the wall, the prediction 8 cm too far:
    top, left and the horizon (taken for the bottom) fit a smaller opening farther away, its centre 30 px
    left and 18 px high, but the left side's edge runs on below that opening's bottom-left corner.  The
    bottom taken at its next edge out instead gives the true opening."""
    img, corners = _dark_room(shift_px=150.0, floor_grey=170)
    fit, why = _refine_off(img, corners, [0.0, 0.02, 0.08])
    assert fit is not None, why
    assert fit.sides == (True, False, True, True)
    assert _centre_error(fit, corners) < 1.0


def test_a_side_runs_on_past_a_corner_only_where_its_edge_goes_on():
    """A dark opening on a speckled wall (noise sigma 12): its left side's edge stops at its corners, so it
    does not run on past the true ones (the wall's grain there is no coherent edge); past the corners of
    an opening 30 % shorter it does."""
    corners = T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, 0.8)).corners_px(CAM, WIN)
    img = np.full((CAM.height, CAM.width), 110.0, np.float32)
    cv2.fillPoly(img, [np.round(corners * 16).astype(np.int32)], 40.0, lineType=cv2.LINE_AA, shift=4)
    img += np.random.default_rng(0).normal(0.0, 12.0, img.shape).astype(np.float32)
    grayf = cv2.GaussianBlur(img, (0, 0), 1.0)
    truth = Q.solve_pose(corners, CAM, WIN)
    x = np.array([*truth.rvec, *truth.center_cam_m])
    left, why = edge_sides.find_side(grayf, x, 3, WIN, CAM, 4.0, 4.0, 2.5, 1.2, 0.5)
    assert left is not None, why
    assert not edge_sides.runs_past(grayf, corners, left)
    shorter = corners.copy()
    shorter[2:, 1] = corners[0, 1] + 0.7 * (corners[3, 1] - corners[0, 1])
    assert edge_sides.runs_past(grayf, shorter, left)


def test_a_side_between_two_colours_of_one_grey_is_found_in_colour_and_only_along_one_edge():
    """The bottom side of an opening at 0.8 m, a flat lit floor (BGR 90, 128, 150) within it and a flat
    wall of the same grey level (BGR 160, 134, 112) beyond: no edge in grey, an edge in colour where the grey
    search puts the same side of a dark floor (within 0.05 px).  Beyond the left half of the side another
    colour (the same grey again): the halves step between other colours, no one edge, so the colour search
    does not take it."""
    corners = T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, 0.8)).corners_px(CAM, WIN)
    floor, wall, other = (90, 128, 150), (160, 134, 112), (60, 140, 140)
    grey = [float(cv2.cvtColor(np.uint8([[c]]), cv2.COLOR_BGR2GRAY)[0, 0]) for c in (floor, wall, other)]
    assert max(grey) - min(grey) <= 2.0

    def render(inside):
        out = np.empty((CAM.height, CAM.width, 3), np.uint8)
        out[:] = wall
        cv2.fillPoly(out, [np.round(corners * 16).astype(np.int32)], inside, lineType=cv2.LINE_AA, shift=4)
        return out

    img = render(floor)
    truth = Q.solve_pose(corners, CAM, WIN)
    x = np.array([*truth.rvec, *truth.center_cam_m])
    grayf = cv2.GaussianBlur(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32), (0, 0), 1.0)
    side, why = edge_sides.find_side(grayf, x, 2, WIN, CAM, 4.0, 4.0, 2.5, 1.2, 0.5)
    assert side is None, "no edge in grey"
    side, why = edge_sides.find_side(grayf, x, 2, WIN, CAM, 4.0, 4.0, 2.5, 1.2, 0.5, color=img)
    assert side is not None, why
    dark = render((40, 40, 40))
    dark_grayf = cv2.GaussianBlur(cv2.cvtColor(dark, cv2.COLOR_BGR2GRAY).astype(np.float32), (0, 0), 1.0)
    in_grey, why = edge_sides.find_side(dark_grayf, x, 2, WIN, CAM, 4.0, 4.0, 2.5, 1.2, 0.5)
    assert in_grey is not None, why
    assert abs(float(np.median(side.edge_px[:, 1])) - float(np.median(in_grey.edge_px[:, 1]))) < 0.05
    bottom_y = 0.5 * (corners[2, 1] + corners[3, 1])
    mid_x = 0.5 * (corners[2, 0] + corners[3, 0])
    img[int(bottom_y) + 1:, :int(mid_x)] = other
    side, why = edge_sides.find_side(grayf, x, 2, WIN, CAM, 4.0, 4.0, 2.5, 1.2, 0.5, color=img)
    assert side is None, "halves stepping between other colours"
