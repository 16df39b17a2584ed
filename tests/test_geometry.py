"""Geometry: pinhole model, depth from width and the camera-to-level rotation, with hand numbers."""

import math

import numpy as np
import pytest

from companion.config import PAPER_CAMERA
from companion.geometry import (
    camera_to_level,
    depth_from_width,
    level_from_body,
    pixel_to_camera,
    target_errors,
    wrap_angle,
)


def test_depth_from_known_width():
    # Eq. 7: a 0.48 m entrance 139.8 px wide under fx = 466 is 1.6 m away.
    assert depth_from_width(139.8, 0.48, 466.0) == pytest.approx(1.6)
    with pytest.raises(ValueError):
        depth_from_width(0.0, 0.48, 466.0)


def test_pixel_to_camera_eq5():
    # 46.6 px right of c_x and 23.35 px below c_y at 2 m: 0.2 m right and 0.1 m down.
    p = pixel_to_camera(247 + 46.6, 174 + 23.35, 2.0, PAPER_CAMERA)
    assert p == pytest.approx([0.2, 0.1, 2.0])


def test_camera_axes_map_to_body_frd():
    # Camera x right -> body y right; camera y down -> body z down; camera z forward -> body x.
    assert camera_to_level([1, 0, 0]) == pytest.approx([0, 1, 0])
    assert camera_to_level([0, 1, 0]) == pytest.approx([0, 0, 1])
    assert camera_to_level([0, 0, 1]) == pytest.approx([1, 0, 0])


def test_pitch_and_roll_are_taken_out():
    # Nose 10 deg down: a point straight ahead on the level sits 10 deg above the optical axis.
    pitch = math.radians(-10)
    d = 1.5
    point_cam = np.array([0.0, -d * math.sin(math.radians(10)), d * math.cos(math.radians(10))])
    lvl = camera_to_level(point_cam, pitch_rad=pitch)
    assert lvl == pytest.approx([d, 0.0, 0.0], abs=1e-12)
    # Right wing 5 deg down: a point 1 m to the right on the level lies above the body's y axis
    # (negative body z), and rotating it back gives the level point again.
    roll = math.radians(5)
    r = level_from_body(roll, 0.0)
    body = r.T @ np.array([0.0, 1.0, 0.0])
    assert body == pytest.approx([0.0, math.cos(roll), -math.sin(roll)])
    assert (r @ body) == pytest.approx([0.0, 1.0, 0.0])


def test_target_errors_level_vehicle():
    e = target_errors((247 + 46.6, 174 - 23.35), 2.0, PAPER_CAMERA)
    assert (e.forward_m, e.right_m, e.down_m) == pytest.approx((2.0, 0.2, -0.1))


def test_target_errors_with_reference_point():
    e = target_errors((300.0, 200.0), 1.0, PAPER_CAMERA, reference_px=(300.0, 200.0))
    assert (e.right_m, e.down_m) == pytest.approx((0.0, 0.0))


def test_target_errors_pitch_compensation_removes_false_vertical_error():
    # The vehicle pitched nose-down 8 deg sees a target that is level with it 8 deg up in the image.
    pitch = math.radians(-8)
    v = PAPER_CAMERA.cy - PAPER_CAMERA.fy * math.tan(math.radians(8))
    naive = target_errors((PAPER_CAMERA.cx, v), 1.6, PAPER_CAMERA)
    fixed = target_errors((PAPER_CAMERA.cx, v), 1.6, PAPER_CAMERA, pitch_rad=pitch)
    assert naive.down_m == pytest.approx(-1.6 * math.tan(math.radians(8)))
    assert abs(fixed.down_m) < 1e-9
    assert fixed.forward_m == pytest.approx(1.6 / math.cos(math.radians(8)))


def test_wrap_angle():
    assert wrap_angle(math.radians(190)) == pytest.approx(math.radians(-170))
    assert wrap_angle(-math.pi) == pytest.approx(-math.pi)


def test_skew_from_the_trapezoid_is_the_angle_that_made_it_near_and_far():
    from companion.errors import InvalidArgument
    from companion.geometry import PAPER_CAMERA, skew_rad
    from tests.scripted import observation

    for depth, deg in ((0.6, 2.5), (0.6, -8.0), (1.6, 12.0), (2.5, -12.0)):
        obs = observation(depth, yaw_rad=math.radians(deg))
        got = skew_rad(obs.yaw_error_px, obs.depth_m, PAPER_CAMERA.fy, 0.48, 0.28)
        assert math.degrees(got) == pytest.approx(deg, rel=0.06)
    # first order, on the depth from the width (Eq. 7, short by cos(angle)): 20 deg reads as 22.8
    wide = observation(2.5, yaw_rad=math.radians(20))
    assert 21.0 < math.degrees(skew_rad(wide.yaw_error_px, wide.depth_m, PAPER_CAMERA.fy, 0.48, 0.28)) < 24.0
    # the paper's psi_t of 6 px: 2.0 deg at 0.6 m, 14 deg at 1.6 m (fy 467)
    assert math.degrees(skew_rad(6.0, 0.6, PAPER_CAMERA.fy, 0.48, 0.28)) == pytest.approx(1.97, abs=0.02)
    assert math.degrees(skew_rad(6.0, 1.6, PAPER_CAMERA.fy, 0.48, 0.28)) == pytest.approx(14.2, abs=0.1)
    with pytest.raises(InvalidArgument):
        skew_rad(6.0, 0.0, PAPER_CAMERA.fy, 0.48, 0.28)
