"""The world: geometry, collisions and clearance, passage status, and what the camera sees."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sitl.scenarios import AeroConfig, BoxPlacement, OdometryConfig, Scenario, StartPose, WindConfig, builtin
from sitl.textures import world_textures
from sitl.world import World, WorldLayout

CLEAN = dict(odometry=OdometryConfig(enabled=False), wind=WindConfig(gust_std_m_s=0.0),
             aero=AeroConfig(box_turbulence=False))


def flying_world(start, height, yaw=0.0, render=False, **kw) -> World:
    sc = Scenario(name="t", seed=5, start=StartPose(start, yaw), **{**CLEAN, **kw})
    w = World(sc, render=render)
    w.takeoff(height)
    assert w.run_until(lambda: w.autopilot.done, 10.0)
    w.run_for(3.0)
    return w


# -- geometry ---------------------------------------------------------------------------------------------


def test_layout_puts_the_entrance_where_the_scenario_says():
    lay = WorldLayout(builtin("paper-1")[0])
    c = lay.entrance_corners("outside")
    np.testing.assert_allclose(c, [[3.5, -0.24, -1.14], [3.5, 0.24, -1.14], [3.5, 0.24, -0.86],
                                   [3.5, -0.24, -0.86]], atol=1e-12)
    ci = lay.entrance_corners("inside")  # seen from inside: left and right swap, inner plane
    np.testing.assert_allclose(ci[0], [3.51, 0.24, -1.14], atol=1e-12)
    np.testing.assert_allclose(lay.entrance_corners("inside", "far")[0], [3.5, 0.24, -1.14], atol=1e-12)
    lo, hi = lay.cavity_bounds()
    np.testing.assert_allclose(lo, [0.01, -0.365, -0.365])
    np.testing.assert_allclose(hi, [1.19, 0.365, 0.365])
    names = {b.name for b in lay.collision_boxes()}
    assert {"box/front_left", "box/front_right", "box/front_top", "box/front_bottom", "box/back", "box/left",
            "box/right", "box/lid", "box/floor", "stand"} == names
    stand = next(b for b in lay.collision_boxes() if b.name == "stand")
    assert stand.center[2] + stand.half[2] == pytest.approx(0.0)          # stands on the floor
    assert stand.center[2] - stand.half[2] == pytest.approx(-0.625)       # up to the box bottom


def test_box_pose_is_configurable():
    sc = Scenario(box=BoxPlacement(front_x_m=4.0, center_y_m=0.5, entrance_height_m=1.2, yaw_rad=0.3))
    lay = WorldLayout(sc)
    np.testing.assert_allclose(lay.entrance_center, [4.0, 0.5, -1.2])
    c = lay.entrance_corners()
    # the top edge runs along the rotated y axis (-sin, cos)
    d = c[1] - c[0]
    np.testing.assert_allclose(d / np.linalg.norm(d), [-math.sin(0.3), math.cos(0.3), 0.0], atol=1e-12)
    np.testing.assert_allclose(lay.entrance_normal, [-math.cos(0.3), -math.sin(0.3), 0.0], atol=1e-12)
    with World(sc, render=False) as w:
        g = w.model.geom("box/back")
        # the back wall's centre is 1.195 m behind the entrance along the box's heading
        np.testing.assert_allclose(w.data.geom_xpos[g.id][:2],
                                   [4.0 + 1.195 * math.cos(0.3), 0.5 + 1.195 * math.sin(0.3)], atol=1e-9)


def test_set_pose_round_trips_the_angles():
    with World(builtin("paper-1")[0], render=False) as w:
        w.set_pose((1.0, 2.0, -1.5), 0.7, roll_rad=0.1, pitch_rad=-0.2)
        p = w.pose()
        assert p.position_ned_m == pytest.approx((1.0, 2.0, -1.5))
        assert (p.roll_rad, p.pitch_rad, p.yaw_rad) == pytest.approx((0.1, -0.2, 0.7))
        assert w.range_down_m == pytest.approx(1.5, abs=0.01)


# -- collisions, clearance, passage -----------------------------------------------------------------------


def test_flying_into_the_front_wall_is_a_recorded_collision():
    w = flying_world((2.6, 0.32, -1.0), 1.0)   # beside the entrance (|y| <= 0.24 is open)
    assert w.truth.collisions == []
    w.command_velocity(0.3, 0, 0, 0, timeout_s=1e9)
    w.run_for(5.0)
    assert w.truth.collisions, "no collision recorded"
    c = w.truth.collisions[0]
    assert c.surface == "box/front_right" and c.part == "box"
    assert c.point_ned_m[0] == pytest.approx(3.5, abs=0.01)
    assert 0.24 <= c.point_ned_m[1] <= 0.42
    assert c.vehicle_ned_m[0] == pytest.approx(3.5 - 0.085, abs=0.015)
    assert c.speed_m_s == pytest.approx(0.3, abs=0.05)
    assert w.truth.min_clearance_m <= 0.0
    assert w.pose().position_ned_m[0] < 3.5 - 0.07  # the wall stopped it


def test_flying_through_the_centre_of_the_entrance_is_clean():
    w = flying_world((2.3, 0.0, -1.0), 1.0)
    p = w.pose().position_ned_m
    assert abs(p[1]) < 0.01 and abs(p[2] + 1.0) < 0.01
    # expected minimum clearance: the hull (17 x 17 x 5 cm) centred in the 48 x 28 cm entrance
    expected = min(0.14 - 0.025 - abs(p[2] + 1.0), 0.24 - 0.085 - abs(p[1]))
    w.command_velocity(0.3, 0, 0, 0, timeout_s=1e9)
    w.run_for(6.0)                                   # 1.8 m: through the entrance and into the box
    t = w.truth
    assert t.collisions == []
    assert t.inside_box and t.fully_inside and t.entered and not t.exited
    assert t.min_clearance_m == pytest.approx(expected, abs=0.008)
    assert t.min_clearance_surface in ("box/front_top", "box/front_bottom")
    assert 3.4 < w.pose().position_ned_m[0] < 4.7 - 0.1
    print(f"min clearance through the entrance: {t.min_clearance_m * 100:.2f} cm (expected "
          f"{expected * 100:.2f} cm)")
    w.command_velocity(-0.3, 0, 0, 0, timeout_s=1e9)
    w.run_for(6.0)                                   # and back out
    assert t.collisions == [] and t.exited and t.passed_through and not t.inside_box
    assert t.exited_time_s > t.entered_time_s
    # where it crossed the entrance plane, right and down of the entrance centre, in and out
    assert t.entry_offset_m == pytest.approx((p[1], p[2] + 1.0), abs=0.01)
    assert t.exit_offset_m == pytest.approx(t.entry_offset_m, abs=0.02)


def test_poses_reported_by_an_external_autopilot_are_scored_as_a_flight():
    """World.score_pose: the truth of a path given as poses (the sim camera on PX4/ArduPilot SITL)."""
    sc = Scenario(name="t", seed=5, start=StartPose((2.3, 0.0, -1.0), 0.0), **CLEAN)
    w = World(sc, render=False)
    t = w.truth
    path = [(x, 0.0) for x in np.arange(2.3, 4.2, 0.01)] + [(x, 0.0) for x in np.arange(4.2, 2.3, -0.01)]
    for i, (x, y) in enumerate(path):                  # in through the centre and back out, 1 cm steps
        w.set_pose((x, y, -1.0), 0.0)
        w.score_pose(i / 30.0)
    assert t.collisions == [] and t.passed_through
    assert t.min_clearance_m == pytest.approx(min(0.14 - 0.025, 0.24 - 0.085), abs=0.008)
    assert t.exited_time_s > t.entered_time_s > 0
    assert t.entry_offset_m == pytest.approx((0.0, 0.0), abs=1e-9) and t.exit_offset_m == t.entry_offset_m
    w.set_pose((3.45, 0.26, -1.0), 0.0)               # the hull 3.5 cm into the wall beside the entrance
    w.score_pose(20.0)
    assert t.collisions and {c.surface for c in t.collisions} == {"box/front_right"}
    assert t.collisions[0].time_s == pytest.approx(20.0) and t.min_clearance_m < 0


def test_clearance_tracks_an_offset_pass():
    w = flying_world((2.3, 0.08, -1.0), 1.0)         # 8 cm right of centre: 7.5 cm lateral clearance
    p = w.pose().position_ned_m
    w.command_velocity(0.3, 0, 0, 0, timeout_s=1e9)
    w.run_for(5.0)
    assert w.truth.collisions == []
    assert w.truth.min_clearance_m == pytest.approx(0.24 - 0.085 - p[1], abs=0.008)
    assert w.truth.min_clearance_surface == "box/front_right"


def test_floor_contacts_count_only_when_airborne():
    w = World(Scenario(**CLEAN), render=False)
    w.run_for(1.0)                                   # resting on the floor, motors off
    w.takeoff()
    w.run_until(lambda: w.autopilot.done, 10.0)
    w.land()
    assert w.run_until(lambda: w.autopilot.done, 20.0)
    assert w.truth.collisions == []                  # take-off and landing are not collisions
    w = flying_world((0.0, 0.0, -0.4), 0.4)
    w.command_velocity(0, 0, 0.6, 0, timeout_s=1e9)  # fly down into the floor
    w.run_for(2.0)
    assert [c.surface for c in w.truth.collisions][:1] == ["room/floor"]
    assert w.truth.collisions[0].part == "room"


# -- what the camera sees ---------------------------------------------------------------------------------


def _ring_means(gray, corners, grow=10):
    mask_in = np.zeros(gray.shape, np.uint8)
    cv2.fillConvexPoly(mask_in, corners.astype(np.int32), 1)
    inner = cv2.erode(mask_in, np.ones((7, 7), np.uint8))
    outer = cv2.dilate(mask_in, np.ones((2 * grow + 1, 2 * grow + 1), np.uint8)) - \
        cv2.dilate(mask_in, np.ones((5, 5), np.uint8))
    return float(gray[inner > 0].mean()), float(gray[outer > 0].mean())


@pytest.fixture(scope="module")
def paper_world():
    w = World(builtin("paper-1")[0])
    yield w
    w.close()


def test_opening_is_darker_from_outside_and_brighter_from_inside(paper_world):
    w = paper_world
    for pos, yaw in (((0.0, 0.0, -0.4), 0.0), ((1.9, 0.0, -1.0), 0.0), ((0.0, -1.5, -0.4), 0.0)):
        w.set_pose(pos, yaw)
        v = w.project_entrance()
        gray = cv2.cvtColor(w.render_frame(), cv2.COLOR_BGR2GRAY).astype(float)
        inside, frame = _ring_means(gray, v.corners_px)
        assert inside < 0.75 * frame, (pos, inside, frame)
    w.set_pose((4.3, 0.0, -1.0), math.pi)             # inside, 0.8 m from the front wall
    v = w.project_entrance()
    assert v.side == "inside" and v.in_image
    gray = cv2.cvtColor(w.render_frame(), cv2.COLOR_BGR2GRAY).astype(float)
    inside, frame = _ring_means(gray, v.corners_px, grow=40)
    assert inside > 1.4 * frame, (inside, frame)


def test_canny_finds_the_entrance_edges_from_every_paper_start(paper_world):
    w = paper_world
    for sc in builtin("paper"):
        x, y, z = sc.start.position_ned_m
        w.set_pose((x, y, z), sc.start.yaw_rad)
        v = w.project_entrance()
        assert v.in_image, sc.name
        edges = cv2.Canny(cv2.cvtColor(w.render_frame(), cv2.COLOR_BGR2GRAY), 50, 150)
        near = cv2.dilate(edges, np.ones((5, 5), np.uint8))   # an edge pixel within 2 px
        for k in range(4):
            p0, p1 = v.corners_px[k], v.corners_px[(k + 1) % 4]
            pts = [p0 + s * (p1 - p0) for s in np.linspace(0.1, 0.9, 30)]
            hit = np.mean([near[int(round(p[1])), int(round(p[0]))] > 0 for p in pts])
            assert hit >= 0.8, f"{sc.name}: side {k} only {hit:.0%} covered by Canny edges"


def test_sift_finds_and_matches_features_on_the_inner_front_wall(paper_world):
    """Part 2's homography: SIFT features around the opening, matched between two views from inside."""
    w = paper_world
    sift = cv2.SIFT_create()
    views = []
    for pos, yaw in (((4.3, 0.0, -1.0), math.pi), ((4.15, 0.04, -0.97), math.pi - 0.05)):
        w.set_pose(pos, yaw)
        gray = cv2.cvtColor(w.render_frame(), cv2.COLOR_BGR2GRAY)
        v = w.project_entrance()
        mask = np.full(gray.shape, 255, np.uint8)
        cv2.fillConvexPoly(mask, v.corners_px.astype(np.int32), 0)  # the wall, not the room behind
        kp, des = sift.detectAndCompute(gray, mask)
        views.append((kp, des, v.corners_px))
    assert len(views[0][0]) >= 150 and len(views[1][0]) >= 150, [len(v[0]) for v in views]
    matches = cv2.BFMatcher().knnMatch(views[0][1], views[1][1], k=2)
    good = [m for m, n in matches if m.distance < 0.75 * n.distance]
    src = np.float32([views[0][0][m.queryIdx].pt for m in good])
    dst = np.float32([views[1][0][m.trainIdx].pt for m in good])
    H, inl = cv2.findHomography(src, dst, cv2.RANSAC, 3.0)
    assert int(inl.sum()) >= 40, int(inl.sum())
    mapped = cv2.perspectiveTransform(views[0][2].reshape(-1, 1, 2).astype(np.float64), H).reshape(-1, 2)
    assert np.abs(mapped - views[1][2]).max() < 4.0


def test_textures_are_seeded_and_differ_between_seeds():
    a, b = world_textures(3), world_textures(3)
    assert a is b or all(np.array_equal(a[k], b[k]) for k in a)
    c = world_textures(4)
    assert not np.array_equal(a["box_inner_front"], c["box_inner_front"])
    world_textures.cache_clear()
    d = world_textures(3)
    assert all(np.array_equal(a[k], d[k]) for k in a)
    assert sum(k.startswith("poster_") for k in world_textures(3, distractors=6)) == 6


def test_rendered_frames_are_deterministic():
    sc = builtin("paper-2")[0]
    imgs = []
    for _ in range(2):
        with World(sc) as w:
            w.streaming = True
            w.takeoff()
            w.run_until(lambda: w.autopilot.done, 10.0)
            w.command_velocity(0.3, 0.1, 0, 0.1)
            w.run_for(0.5)
            imgs.append([f.image for f in list(w.pending)])
    assert len(imgs[0]) == len(imgs[1]) > 5
    assert all(np.array_equal(x, y) for x, y in zip(imgs[0], imgs[1]))


def test_sitl_errors_are_the_projects_typed_errors():
    """Misuse of the simulator raises the project's errors (catchable as PassageError), with the
    built-in base a caller may already catch (ValueError, RuntimeError)."""
    from companion.errors import InvalidArgument, PassageError, StateError
    from sitl.synthetic import WallWorld

    sc = builtin("paper-1")[0]
    w = World(sc, render=False)
    with pytest.raises(StateError, match="render=False"):
        w.camera.render_clean()
    w.close()
    with pytest.raises(StateError, match="closed") as closed:
        w.step()
    assert isinstance(closed.value, (PassageError, RuntimeError))
    with pytest.raises(InvalidArgument, match="side must be") as bad:
        WorldLayout(sc).entrance_corners(side="above")
    assert isinstance(bad.value, (PassageError, ValueError))
    with pytest.raises(InvalidArgument, match="kind must be"):
        WallWorld(1, kind="door")
