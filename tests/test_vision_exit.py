"""Part 2 as the mission runs it: the exit predicted from where Part 1 saw the entrance and the odometry,
and the reference captured from the opening's edges when it is no clean bright quad."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from companion.config import PAPER_CAMERA, Window
from companion.vision import quad as Q
from companion.vision import track as T
from companion.vision.exit import ExitFinder, OpeningMemory
from sitl import synthetic as S

CAM, WIN = PAPER_CAMERA, Window()


@pytest.fixture(scope="module")
def world():
    from sitl import scenarios as SC
    from sitl.world import World

    sc = SC.random_scenarios(1, 4242)[0]  # a box placed and turned at random in the room
    with World(sc) as w:
        yield w


def test_the_exit_is_predicted_where_the_sitl_camera_sees_it(world):
    """Part 1's pose of the entrance from outside + the vehicle's pose -> the odometry frame; from inside,
    facing out, rolled and pitched: the predicted corners are the SITL's own projection of the opening."""
    lay = world.layout
    normal = np.asarray(lay.entrance_normal)  # out of the box
    out_yaw = math.atan2(-normal[1], -normal[0])
    ctr = np.asarray(lay.entrance_center)
    # outside, 1.4 m before the entrance, a little to the side, yawed 5 deg
    p_out = ctr + 1.4 * normal + np.array([0.0, 0.0, 0.05]) + 0.1 * np.array([-normal[1], normal[0], 0.0])
    world.set_pose(p_out, out_yaw + math.radians(5), roll_rad=0.02, pitch_rad=-0.03)
    seen = world.project_entrance(side="outside")
    pose = Q.solve_pose(np.asarray(seen.corners_px), CAM, WIN)
    mem = OpeningMemory()
    mem.update(pose, 1.0, p_out, 0.02, -0.03, out_yaw + math.radians(5))
    assert np.linalg.norm(mem.center_ned_m - ctr) < 0.01
    # inside, 0.7 m from the exit, facing out, off-axis
    inner = lay.to_world(np.array([lay.t, 0.0, 0.0]))
    p_in = inner - 0.7 * normal + np.array([0.0, 0.0, -0.04]) + 0.06 * np.array([-normal[1], normal[0], 0.0])
    yaw_in = out_yaw + math.pi + math.radians(-9)
    world.set_pose(p_in, yaw_in, roll_rad=-0.03, pitch_rad=0.04)
    truth = np.asarray(world.project_entrance(side="inside").corners_px)
    prior = mem.exit_prior(p_in, -0.03, 0.04, yaw_in)
    assert prior is not None
    assert np.abs(prior.corners_px(CAM, WIN) - truth).max() < 3.0
    # facing away from the exit (mid-turn): no prediction
    assert mem.exit_prior(p_in, 0.0, 0.0, out_yaw) is None
    assert OpeningMemory().exit_prior(p_in, 0.0, 0.0, yaw_in) is None


def _horizon_frame():
    """From inside, 0.85 m from the exit: the room seen through it split by its floor's horizon, bright
    above and darker than the wall below: no clean bright quad."""
    world = S.inside_world(77)
    bg = world.background.astype(np.float32)
    h = bg.shape[0]
    bg[: h // 2] = np.clip(bg[: h // 2] * 0 + 200, 0, 255)
    bg[h // 2:] = 25
    world.background = bg.astype(np.uint8)
    return world.render(S.REFERENCE_POSE)


def test_a_reference_is_captured_from_the_edges_when_the_opening_is_no_bright_quad():
    sc = _horizon_frame()
    finder = ExitFinder(CAM, WIN)
    assert finder.bright.detect(sc.image) is None  # the old capture would wait for ever
    assert finder.observe(sc.image, 5.0) is None  # without a prediction, nothing
    prior = T.simulated_prior(sc.corners_px, CAM, WIN, np.random.default_rng(1))
    obs = finder.observe(sc.image, 5.1, prior)
    assert obs is not None and obs.source == "edges"
    assert math.hypot(obs.center_px[0] - sc.center_px[0], obs.center_px[1] - sc.center_px[1]) < 3.0
    assert finder.locator is not None and finder.reference_captured_at == 5.1
    assert np.abs(finder.locator.reference_corners - sc.corners_px).max() < 3.0
    assert "prior_offset_px" in obs.extra
    # the next frame is located by the homography on the captured reference
    nxt = finder.observe(sc.image, 5.2, prior)
    assert nxt is not None and nxt.source == "homography"


def test_the_prior_is_not_anchored_on_a_homography_looser_than_the_anchor_declares():
    """A homography's own spread, in metres at its range, must be within the anchor's declared 1 cm: at
    0.85 m a range sigma of 2 % (1.7 cm) or a centre sigma of 8 px (1.5 cm) is looser, and would make the
    prediction tighter than it is."""
    import dataclasses

    sc = _horizon_frame()
    finder = ExitFinder(CAM, WIN)
    prior = T.simulated_prior(sc.corners_px, CAM, WIN, np.random.default_rng(1))
    assert finder.observe(sc.image, 5.1, prior) is not None and finder.locator is not None
    obs = finder.observe(sc.image, 5.2, prior)
    assert obs is not None and obs.source == "homography" and finder.anchor.active
    assert obs.depth_m * max(obs.extra["depth_sigma"], obs.extra["center_sigma_px"] / CAM.fx) < 0.005
    assert finder._confident(obs)
    for loose in ({"depth_sigma": 0.02}, {"center_sigma_px": 8.0}):
        assert not finder._confident(dataclasses.replace(obs, extra={**obs.extra, **loose}))
    assert finder.anchor.settings.sigma_t_m == 0.01


def test_whole_opening_through_a_darker_room_only_where_the_prior_puts_it():
    """The room beyond darker than the box's lit inside (its lit floor across the opening's bottom, the
    broadened inside world 300004 of the tuning flights): no bright quad; with the odometry's prediction the
    contour of either polarity finds it, and the same answer is refused when the prediction is elsewhere."""
    from sitl import broad as B
    from companion.vision.track import OpeningPrior

    world = B.inside_world(300_004, beyond="darker")
    sc = world.render(S.ViewPose(distance_m=0.8), S.Degrade(), CAM, seed=3)
    finder = ExitFinder(CAM, WIN)
    assert finder.bright.detect(sc.image) is None and finder.whole_opening(sc.image) is None
    prior = T.simulated_prior(sc.corners_px, CAM, WIN, np.random.default_rng(1))
    obs = finder.whole_opening(sc.image, prior)
    assert obs is not None and obs.source == "contour"
    assert math.hypot(obs.center_px[0] - sc.center_px[0], obs.center_px[1] - sc.center_px[1]) < 3.0
    assert abs(obs.depth_m - sc.depth_m) < 0.03 * sc.depth_m
    # the prediction 25 cm to the side (some 4 sigma at this range), or 20 cm nearer: not where it is
    t = np.asarray(prior.tvec_m)
    for dt in ((0.25, 0.0, 0.0), (0.0, 0.0, -0.2)):
        off = OpeningPrior(prior.rvec, tuple(t + dt), prior.sigma_t_m, prior.sigma_r_rad)
        assert finder.whole_opening(sc.image, off) is None


def test_a_bright_quad_at_a_range_the_box_cannot_hold_is_not_the_exit():
    """A light print of the opening's shape on the inside wall, 82 x 48 px: the bright contour puts it 2.7 m
    away.  Without a prediction it stands, as the paper's bright opening; with the odometry's prediction of
    the exit 0.7 m ahead it is refused (beyond :attr:`ExitFinder.bright_depth_ratio`), and the same quad
    at about the predicted range stands with it."""
    img = np.full((CAM.height, CAM.width, 3), 70, np.uint8)
    for w_px, depth in ((82.0, 2.7), (300.0, 0.75)):
        x0, y0 = 240.0 - w_px / 2, 180.0 - 0.29 * w_px
        quad = np.array([[x0, y0], [x0 + w_px, y0], [x0 + w_px, y0 + 0.5833 * w_px], [x0, y0 + 0.5833 * w_px]])
        im = img.copy()
        cv2.fillPoly(im, [np.round(quad * 16).astype(np.int32)], (200, 200, 200), lineType=cv2.LINE_AA, shift=4)
        im = cv2.GaussianBlur(im, (0, 0), 0.8)
        finder = ExitFinder(CAM, WIN)
        alone = finder.whole_opening(im)
        assert alone is not None and abs(alone.depth_m - depth) < 0.1 * depth, alone
        prior = T.OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, 0.7))
        with_prior = finder.whole_opening(im, prior)
        assert (with_prior is None) == (depth > 2.0)


def _wrong_frames(seed: int, beyond: str = "darker") -> tuple[list[int], int]:
    """The frames of the 30-frame development flight ``seed`` (:func:`tests.vision_sets.flight_part2_set`)
    that the mission's finder answers outside the acceptance tolerance, and how many it answers within it."""
    from tests import vision_eval as E
    from tests import vision_sets as V

    frames = V.flight_part2_set(1, 30, seed, beyond)
    finder = ExitFinder(CAM, WIN)
    wrong, found = [], 0
    for k, f in enumerate(frames):
        prior = T.simulated_prior(f.corners_px, CAM, WIN, np.random.default_rng([0, f.group]))
        obs = finder.observe(f.image, k / 10.0, prior=prior)
        j = E._judge("part2", f, None if obs is None else obs.center_px, None if obs is None else obs.depth_m)
        wrong += [k] if j == "wrong" else []
        found += j == "found"
    return wrong, found


def test_no_reference_from_a_contour_closed_by_a_print_or_from_a_fit_a_second_look_completed():
    """Development flights where a wrong reference was once captured, and then followed by the homography
    for the rest of the flight: 7900013 (the room beyond darker, a band of dark wall above the opening and a
    print's edge above that, a contour of the opening's shape with its top on that edge along part of it
    only: 10 of 30 frames wrong before ``either_min_support``), 8900017 and 8900002 (the horizon taken for
    the bottom and a top found on the wall's grain on the second look: 20 and 19 frames wrong with a
    reference captured from such a fit, before a second look was kept from captures).  None wrong now: no
    answer rather than a wrong one on these three."""
    for seed in (7_900_013, 8_900_017, 8_900_002):
        wrong, found = _wrong_frames(seed)
        assert not wrong, (seed, wrong, found)
