"""Perception's in-flight Part 2 reference capture when the wall around the exit is too plain for it."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from companion.config import PAPER_CAMERA, Window
from companion.mission import Perception
from sitl import synthetic as S


def _plain_inside_frame() -> tuple[np.ndarray, np.ndarray]:
    """A featureless dim wall with the bright opening 0.85 m ahead, centred."""
    world = S.WallWorld(7, kind="inside")
    world.wall = np.full_like(world.wall, 50)
    world.background = np.full_like(world.background, 190)
    sc = world.render(S.REFERENCE_POSE)
    return sc.image, sc.corners_px


def test_a_plain_wall_is_no_reference_but_the_bright_opening_still_guides():
    img, corners = _plain_inside_frame()
    p = Perception(PAPER_CAMERA, Window())
    obs = p.observe("exit", img, 10.0)
    assert obs is not None and np.abs(obs.corners_px - corners).max() < 1.0
    assert p.locator is None and p.reference_captured_at is None and p.capture_failures == 1
    assert p.observe("exit", img, 10.2) is not None and p.capture_failures == 1   # not retried so soon
    assert p.observe("exit", img, 10.6) is not None and p.capture_failures == 2   # retried later


def _approach_frames(dists_sides):
    """Frames of tuning world random-13-54 (its inside lit about as the box face, of another colour) seen
    level from (distance m, metres to the side) on its start line, each with the true corners, the true
    depth and the pose as a Telemetry (world NED: this test's odometry)."""
    import math

    from sitl.scenarios import random_scenarios
    from sitl.world import World
    from vehicles.base import Telemetry

    sc = random_scenarios(55, seed=13)[54]
    e = np.array([sc.box.front_x_m, sc.box.center_y_m, -sc.box.entrance_height_m])
    v = np.array(sc.start.position_ned_m, float) - e
    v[2] = 0.0
    v /= np.linalg.norm(v)
    out = []
    with World(sc) as w:
        for k, (dist, side) in enumerate(dists_sides):
            p = e + dist * v + side * np.array([-v[1], v[0], 0.0])
            p[2] = e[2] + 0.05
            yaw = math.atan2(-v[1], -v[0])
            w.set_pose(p, yaw)
            w.data.time += 0.05
            img, view = w.render_frame(), w.project_entrance()
            out.append((img, np.asarray(view.corners_px), view.depth_m,
                        Telemetry(time_s=float(k), yaw_rad=yaw, position_ned_m=tuple(float(x) for x in p))))
    return sc, out


def test_the_last_detection_carried_over_by_the_motion_finds_a_faint_entrance_the_search_alone_misses():
    """Perception hints Part 1 with the last entrance detection moved by the vehicle's own motion
    (:meth:`OpeningMemory.entrance_corners_px`): on frames of a faint, far entrance (random-13-54, a
    tuning world, 2.1-3.4 m, up to 0.3 m to the side) the hint lands within 3 px of the truth and many
    more are found with it than by the detector alone (13 -> 29 of 42 when this was written), every one
    within 5 px and 6 % of depth, all but one within the acceptance's 5 % (the colour-projected frame is
    blurred: a far answer's sides may lie a pixel out); without a detection, or once it is older than
    ``hint_max_age_s``, there is no hint."""
    from companion.geometry import CameraMount
    from companion.vision.detector import WindowDetector

    grid = [(d, s) for d in np.arange(2.1, 3.45, 0.1) for s in (-0.3, 0.0, 0.3)]
    sc, frames = _approach_frames(grid)
    mount = CameraMount(sc.camera.tilt_rad, sc.camera.offset_m)
    alone = WindowDetector(sc.camera.model, sc.window, box=sc.box.shape)
    found_alone = found = hinted = 0
    depth_err = []
    for k, (img, truth, depth, tel) in enumerate(frames):
        p = Perception(sc.camera.model, sc.window, mount=mount)
        assert p._entrance_hint(tel.time_s, tel) is None
        # the last detection: where the entrance was, 1 s ago, from 0.2 m further back and 0.1 m to the left
        prev = dataclasses.replace(tel, time_s=tel.time_s - 1.0, position_ned_m=(
            tel.position_ned_m[0] - 0.2 * math.cos(tel.yaw_rad) + 0.1 * math.sin(tel.yaw_rad),
            tel.position_ned_m[1] - 0.2 * math.sin(tel.yaw_rad) - 0.1 * math.cos(tel.yaw_rad),
            tel.position_ned_m[2]))
        p.last_entrance.update(_seen_from(prev, tel, truth, sc, mount), prev.time_s, prev.position_ned_m,
                               0.0, 0.0, prev.yaw_rad)
        hint = p._entrance_hint(tel.time_s, tel)
        assert hint is not None and np.abs(hint - truth).max() < 3.0, k
        assert p._entrance_hint(tel.time_s + p.hint_max_age_s + 0.5, tel) is None
        o = alone.detect(img)
        found_alone += o is not None and _near(o, truth, depth, 0.05)
        obs = p.observe("entrance", img, tel.time_s, tel)
        if obs is not None:
            assert _near(obs, truth, depth, 0.06), k
            found += 1
            hinted += obs.extra.get("hinted") == 1.0
            depth_err.append(abs(obs.depth_m - depth) / depth)
    assert found >= found_alone + 10 and hinted >= 10, (found_alone, found, hinted)
    assert sum(e > 0.05 for e in depth_err) <= 1, sorted(depth_err)[-3:]


def _near(obs, truth: np.ndarray, depth: float, depth_tol: float) -> bool:
    from companion.vision import quad as Q

    centre = np.hypot(*(np.asarray(obs.center_px) - Q.diagonal_center(truth)))
    return bool(centre <= 5.0 and abs(obs.depth_m - depth) <= depth_tol * depth)


def _seen_from(prev, tel, truth, sc, mount):
    """The entrance's pose as a detection at ``prev`` would have given it: the true pose at ``tel`` (from
    the true corners), moved into the camera at ``prev``."""
    from companion.vision import quad as Q
    from companion.vision.observation import WindowPose

    pose = Q.solve_pose(truth, sc.camera.model, sc.window)
    r_now, c_now = mount.camera_pose_ned(tel.position_ned_m, 0.0, 0.0, tel.yaw_rad)
    r_prev, c_prev = mount.camera_pose_ned(prev.position_ned_m, 0.0, 0.0, prev.yaw_rad)
    centre_ned = c_now + r_now @ np.asarray(pose.center_cam_m)
    rot, _ = cv2.Rodrigues(np.asarray(pose.rvec, np.float64))
    rvec, _ = cv2.Rodrigues(r_prev.T @ r_now @ rot)
    return dataclasses.replace(pose, center_cam_m=tuple(r_prev.T @ (centre_ned - c_prev)),
                               rvec=tuple(rvec.reshape(3)))


def test_part1_checks_the_face_of_the_box_the_config_names_not_the_papers():
    """A box larger than the paper's (89 x 89 x 142 cm around a 57 x 37 cm entrance, as a user's config
    says): the face check looks for that box's face around the opening.  Before the mission passed its
    ``config.box`` on, Part 1 looked for the paper's 75 cm face, found none, and hard-21-0 flown with
    rig-21-0's entrance and box searched until its time-out with the entrance in view (it passes now).
    From 1.2-2.4 m on the box's axis and 0.3 m to either side: every frame found (centre within 5 px,
    depth within 5 %) with the box, none with the paper's; the mission hands its config's box to Part 1."""
    from companion.config import Box, MissionConfig
    from companion.mission import _Mission
    from sitl.scenarios.schema import BoxPlacement, Scenario
    from sitl.world import World
    from vehicles.sim import SimVehicle

    sc = Scenario(name="big-box", window=Window(0.57, 0.37),
                  box=BoxPlacement(width_m=0.89, height_m=0.89, depth_m=1.42, entrance_height_m=1.0))
    b = sc.box
    found = {"box": 0, "paper": 0}
    with World(sc) as w:
        for d in (1.2, 1.6, 2.0, 2.4):
            for side in (-0.3, 0.0, 0.3):
                w.set_pose((b.front_x_m - d, b.center_y_m + side, -b.entrance_height_m), 0.0)
                img, view = w.render_frame(), w.project_entrance()
                for key, box in (("box", b.shape), ("paper", Box())):
                    obs = Perception(sc.camera.model, sc.window, box=box).observe("entrance", img, 0.0)
                    if obs is not None:
                        assert _near(obs, np.asarray(view.corners_px), view.depth_m, 0.05), (key, d, side)
                        found[key] += 1
    assert found == {"box": 12, "paper": 0}
    # the mission flies the vehicle's passage geometry (here the sim's world) and Part 1 checks that box
    vehicle = SimVehicle(sc)
    mission = _Mission(vehicle, MissionConfig(), None, None, False, 0.5, None)
    assert mission.config.box == b.shape and mission.perception.entrance.box == b.shape
