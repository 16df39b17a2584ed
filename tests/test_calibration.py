"""`companion calibrate` on rendered boards seen through a camera with a known K and distortion."""

from __future__ import annotations

import argparse
import json

import cv2
import numpy as np
import pytest

from companion.calibration import Board, CalibrationError, calibrate, find_board, has_charuco
from companion.commands import calibrate as cmd
from companion.config import CameraModel, load_config
from sitl import synthetic as S
from tests.calib_boards import random_pose, render_board, render_charuco

#: The truth: a wide lens with barrel distortion, off-centre principal point (a Tello-like camera).
TRUE = CameraModel(fx=472.0, fy=469.0, cx=243.5, cy=178.0, width=480, height=360,
                   dist=(-0.14, 0.06, 0.0012, -0.0009, 0.0))
#: A different camera: a picture taken with it is a bad view for TRUE.
OTHER = CameraModel(fx=590.0, fy=590.0, cx=225.0, cy=195.0, width=480, height=360, dist=(0.05, 0.0, 0.0, 0.0, 0.0))


def _run(argv, capsys):
    p = argparse.ArgumentParser()
    cmd.add_arguments(p)
    code = cmd.run(p.parse_args(argv))
    return code, capsys.readouterr().out


@pytest.fixture(scope="module")
def boards(tmp_path_factory):
    """38 good views, one taken with another camera and one with no board at all: 5 % bad views."""
    d = tmp_path_factory.mktemp("boards")
    rng = np.random.default_rng(11)
    paths, bad = [], []
    for i in range(40):
        path = d / f"view{i:02d}.png"
        if i == 13:
            cv2.imwrite(str(path), S.random_outside_scene(3).image)  # the entrance, no board
            bad.append(str(path))
        else:
            cam = OTHER if i == 29 else TRUE
            rvec, tvec = random_pose(rng, cam, 9, 6, 0.025)
            cv2.imwrite(str(path), render_board(cam, 9, 6, 0.025, rvec, tvec, seed=i))
            if i == 29:
                bad.append(str(path))
        paths.append(str(path))
    return paths, bad


def test_calibration_recovers_k_and_rejects_the_bad_views(boards, tmp_path, capsys):
    paths, bad = boards
    out = tmp_path / "tello.toml"
    code, text = _run([*paths, "--pattern", "9x6", "--square-m", "0.025", "--out", str(out), "--json",
                       "--width", "240", "--height", "180"], capsys)
    r = json.loads(text)
    print("calibration", {k: r[k] for k in ("fx", "fy", "cx", "cy", "dist", "rms_px")})
    assert code == 0
    assert abs(r["fx"] / TRUE.fx - 1) < 0.01 and abs(r["fy"] / TRUE.fy - 1) < 0.01, r
    assert abs(r["cx"] - TRUE.cx) < 2.0 and abs(r["cy"] - TRUE.cy) < 2.0, r
    assert abs(r["dist"][0] - TRUE.dist[0]) < 0.03
    assert (r["width"], r["height"]) == (480, 360)
    assert sorted(x["image"] for x in r["rejected"]) == sorted(bad)
    assert len(r["used"]) == 38 and r["rms_px"] < 0.3
    assert set(r["per_image_rms_px"]) == set(r["used"])
    assert r["quality"].startswith("good")
    cam = load_config(out).camera  # the [camera] section, scaled to the processing size
    assert (cam.width, cam.height) == (240, 180)
    assert cam.fx == pytest.approx(r["fx"] / 2) and cam.cy == pytest.approx(r["cy"] / 2)
    assert cam.dist == pytest.approx(tuple(r["dist"]), abs=1e-6)


def test_writing_the_camera_keeps_the_rest_of_the_config(boards, tmp_path, capsys):
    paths, _ = boards
    out = tmp_path / "mission.toml"
    out.write_text("end_action = \"hold\"\n\n[window]\nwidth_m = 0.5\nheight_m = 0.3\n")
    code, text = _run(paths[:12] + ["--out", str(out)], capsys)
    assert code == 0 and "views used" in text and "calibration" in text
    cfg = load_config(out)
    assert cfg.end_action == "hold" and cfg.window.width_m == 0.5
    assert (cfg.camera.width, cfg.camera.height) == (480, 360) and abs(cfg.camera.fx / TRUE.fx - 1) < 0.02


def test_too_few_views_is_an_error_that_says_what_to_do(boards):
    paths, _ = boards
    board = Board.parse("9x6", 0.025)
    views = [find_board(cv2.imread(p, cv2.IMREAD_GRAYSCALE), board, p) for p in paths[:3]]
    with pytest.raises(CalibrationError, match="take more pictures"):
        calibrate(views, (480, 360))
    with pytest.raises(CalibrationError, match="9x6"):
        Board.parse("nine by six", 0.025)


def test_views_from_a_camera_source(boards, tmp_path, capsys):
    """--camera reads any OpenCV source; a video file stands in for the device here."""
    paths, _ = boards
    video = tmp_path / "cam.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (480, 360))
    assert w.isOpened()
    for p in paths[:16]:
        w.write(cv2.imread(p))
    w.release()
    code, text = _run(["--camera", str(video), "--views", "10", "--json"], capsys)
    r = json.loads(text)
    assert code == 0 and len(r["used"]) + len(r["rejected"]) == 10
    assert abs(r["fx"] / TRUE.fx - 1) < 0.02 and abs(r["cx"] - TRUE.cx) < 4


@pytest.mark.skipif(not has_charuco(), reason="this OpenCV has no cv2.aruco")
def test_charuco_board():
    board = Board.parse("8x6", 0.03, charuco=True, marker_m=0.022)
    cb = board.charuco()
    rng = np.random.default_rng(5)
    views = []
    for i in range(14):
        rvec, tvec = random_pose(rng, TRUE, 9, 7, 0.03)  # the outer corners as a 9 x 7 corner grid
        img = render_charuco(TRUE, cb, rvec, tvec, seed=i)
        v = find_board(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), board, f"c{i}")
        if not isinstance(v, str):
            views.append(v)
    assert len(views) >= 12
    cal = calibrate(views, (480, 360))
    assert abs(cal.fx / TRUE.fx - 1) < 0.01 and abs(cal.cx - TRUE.cx) < 2.0 and abs(cal.cy - TRUE.cy) < 2.0
