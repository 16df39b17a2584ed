"""The camera's mount on the body (tilt, offset): errors from the body origin, the same camera pose as the
SITL renders with, the exit predicted from odometry, the entrance placed in the odometry frame, config."""

from __future__ import annotations

import asyncio
import dataclasses
import math

import cv2
import numpy as np
import pytest

from companion.config import PAPER_CAMERA, CameraMount, MissionConfig, Window, load_config
from companion.errors import ConfigError
from companion.geometry import target_errors
from companion.vision import quad as Q
from companion.vision import track as T
from companion.vision.confirm import EntranceConfirmer
from companion.vision.exit import OpeningMemory
from companion.vision.observation import WindowPose
from sitl.scenarios import CameraConfig, OdometryConfig, Scenario, StartPose, resolve
from sitl.world import World

CAM = PAPER_CAMERA
#: tilted down 8 deg, 4 cm ahead of the body origin, 1 cm right, 3 cm above
MOUNT = CameraMount(math.radians(-8.0), (0.04, 0.01, -0.03))


def test_errors_are_the_body_origins_not_the_cameras():
    # a camera 3 cm above the body origin centres the target: the body is 3 cm under it
    up = CameraMount(0.0, (0.0, 0.0, -0.03))
    e = target_errors((CAM.cx, CAM.cy), 1.5, CAM, mount=up)
    assert (e.forward_m, e.right_m, e.down_m) == pytest.approx((1.5, 0.0, -0.03), abs=1e-12)
    # tilted down 8 deg: a target straight ahead at the camera's height shows fy tan(8 deg) = 65.6 px above
    # the principal point; without the mount that reads as 0.28 m above, with it as level
    tilt = CameraMount(math.radians(-8.0))
    v = CAM.cy - CAM.fy * math.tan(math.radians(8.0))
    depth = 2.0 * math.cos(math.radians(8.0))  # along the optical axis
    naive = target_errors((CAM.cx, v), depth, CAM)
    assert naive.down_m == pytest.approx(-2.0 * math.sin(math.radians(8.0)), abs=1e-3)
    e = target_errors((CAM.cx, v), depth, CAM, mount=tilt)
    assert (e.forward_m, e.right_m, e.down_m) == pytest.approx((2.0, 0.0, 0.0), abs=1e-9)
    # the level mount is the paper's frame: the same errors as before
    assert target_errors((300.0, 150.0), 1.2, CAM, 0.05, -0.02, mount=CameraMount()) == \
        target_errors((300.0, 150.0), 1.2, CAM, 0.05, -0.02)


def _world(mount: CameraMount) -> World:
    base = resolve("paper-1")[0]
    sc = dataclasses.replace(base, start=StartPose((1.6, 0.1, -1.0), 0.05), odometry=OdometryConfig(enabled=False),
                             camera=CameraConfig(tilt_rad=mount.tilt_rad, offset_m=mount.offset_frd_m))
    return World(sc, render=False)


def test_mount_gives_the_camera_pose_the_simulator_renders_with():
    with _world(MOUNT) as w:
        w.set_pose((1.7, 0.08, -1.05), 0.12, roll_rad=0.04, pitch_rad=-0.06)
        p = w.pose()
        r_nc, pos = MOUNT.camera_pose_ned(p.position_ned_m, p.roll_rad, p.pitch_rad, p.yaw_rad)
        r_true, pos_true = w.camera_pose()
        np.testing.assert_allclose(r_nc, r_true, atol=1e-9)
        np.testing.assert_allclose(pos, pos_true, atol=1e-9)
        # a camera-frame point back to NED: the entrance centre as the true camera sees it
        ctr = np.asarray(w.layout.entrance_center, float)
        cam_pt = r_true.T @ (ctr - pos_true)
        np.testing.assert_allclose(MOUNT.camera_to_ned(cam_pt, p.position_ned_m, p.roll_rad, p.pitch_rad,
                                                       p.yaw_rad), ctr, atol=1e-9)


def test_predicted_opening_matches_the_true_projection_with_a_mount():
    with _world(MOUNT) as w:
        w.set_pose((1.9, -0.05, -1.02), -0.07, roll_rad=0.02, pitch_rad=0.05)
        p = w.pose()
        ctr = np.asarray(w.layout.entrance_center, float)
        through = math.atan2(-w.layout.entrance_normal[1], -w.layout.entrance_normal[0])  # heading into the box
        truth_px, _ = w.project(np.asarray(w.layout.entrance_corners("outside"), float))
        kw = dict(position_ned_m=p.position_ned_m, roll_rad=p.roll_rad, pitch_rad=p.pitch_rad, yaw_rad=p.yaw_rad)
        with_mount = T.prior_from_odometry(ctr, through, mount=MOUNT, **kw).corners_px(CAM, Window())
        without = T.prior_from_odometry(ctr, through, **kw).corners_px(CAM, Window())
        np.testing.assert_allclose(with_mount, truth_px, atol=1e-6)
        # unmounted, the prediction is off by about fy tan(8 deg) = 66 px vertically
        assert abs(Q.diagonal_center(without)[1] - Q.diagonal_center(truth_px)[1]) > 50


def test_entrance_placed_in_the_odometry_frame_through_the_mount():
    ctr = np.array([3.5, 0.0, -1.0])
    position, yaw = np.array([2.0, 0.1, -1.05]), 0.03
    r_nc, cam = MOUNT.camera_pose_ned(position, 0.0, 0.0, yaw)
    center_cam = r_nc.T @ (ctr - cam)
    # the opening faces the camera: its z axis (through it) along NED north
    r_cw = r_nc.T @ np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    rvec, _ = cv2.Rodrigues(r_cw)
    pose = WindowPose(tuple(center_cam), 0.0, tuple(rvec.reshape(3)), 0.5)
    mem = OpeningMemory(mount=MOUNT)
    mem.update(pose, 1.0, position, 0.0, 0.0, yaw)
    np.testing.assert_allclose(mem.center_ned_m, ctr, atol=1e-9)
    assert mem.through_yaw_rad == pytest.approx(0.0, abs=1e-9)
    plain = OpeningMemory()
    plain.update(pose, 1.0, position, 0.0, 0.0, yaw)
    assert np.linalg.norm(plain.center_ned_m - ctr) > 0.15  # 8 deg at 1.5 m, plus the offset
    # the confirmer places it there too: the same point from four poses along the line of sight
    conf = EntranceConfirmer(mount=MOUNT)
    for i, dx in enumerate((0.0, 0.08, 0.16, 0.24)):
        pos = position + [dx, 0.0, 0.0]
        r_nc, cam = MOUNT.camera_pose_ned(pos, 0.0, 0.0, yaw)
        v = conf.update(r_nc.T @ (ctr - cam), 0.1 * i, pos, 0.0, 0.0, yaw)
    assert v.confirmed and v.spread_m < 1e-9


def test_mount_config_reads_checks_and_the_simulator_supplies_it(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text("[camera_mount]\ntilt_rad = -0.14\noffset_frd_m = [0.05, 0.0, -0.02]\n")
    assert load_config(path).camera_mount == CameraMount(-0.14, (0.05, 0.0, -0.02))
    for bad in ("tilt_rad = 2.0", "offset_frd_m = [0.0, 0.0]", "offset_frd_m = [0.0, 5.0, 0.0]"):
        path.write_text(f"[camera_mount]\n{bad}\n")
        with pytest.raises(ConfigError, match="camera_mount"):
            load_config(path)
    from companion.mission import flown_geometry
    from vehicles.sim import SimVehicle

    base = resolve("skewed-box")[0]
    vehicle = SimVehicle(base, render=False)
    try:
        config, info = flown_geometry(vehicle, MissionConfig(), "vehicle")
        assert config.camera_mount == CameraMount(base.camera.tilt_rad, base.camera.offset_m)
        assert config.camera_mount.tilt_rad == pytest.approx(math.radians(-5.0))
        assert info["camera_mount"] == "vehicle"
    finally:
        asyncio.run(vehicle.close())
