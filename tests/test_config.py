"""Config: the paper's defaults, the rc-to-SI gain conversion, TOML loading and its errors."""

import math

import numpy as np
import pytest

from companion.config import (
    PAPER_CAMERA,
    TELLO_RC_FULL_SCALE_M_S,
    CameraModel,
    Gains,
    MissionConfig,
    Thresholds,
    Window,
    dumps_toml,
    from_dict,
    load_config,
    read_toml,
    to_dict,
)
from companion.errors import ConfigError, PassageError


def test_paper_defaults():
    cfg = MissionConfig()
    np.testing.assert_array_equal(cfg.camera.K, [[466, 0, 247], [0, 467, 174], [0, 0, 1]])
    assert (cfg.camera.width, cfg.camera.height) == (480, 360)
    assert (cfg.window.width_m, cfg.window.height_m) == (0.48, 0.28)
    assert (cfg.box.width_m, cfg.box.height_m, cfg.box.depth_m) == (0.75, 0.75, 1.20)
    t = cfg.thresholds
    assert (t.d_t1_m, t.d_t2_m, t.d_t3_m, t.d_t4_m) == (1.55, 1.65, 0.70, 0.95)
    assert (t.y_t_m, t.z_t_m, t.psi_t_px) == (0.015, 0.015, 6.0)
    assert t.enter_depth_m == pytest.approx(1.60)
    assert t.exit_depth_m == pytest.approx(0.825)


def test_paper_gains_converted_once_to_si():
    g = Gains.paper()
    # 68 rc per metre at 1 m/s per 100 rc is 0.68 (m/s) per metre of lateral error.
    assert TELLO_RC_FULL_SCALE_M_S == 1.0
    assert (g.y.kp, g.y.ki, g.y.kd) == pytest.approx((0.68, 0.0073, 0.049))
    assert (g.z.kp, g.z.ki, g.z.kd) == pytest.approx((1.06, 0.005, 0.061))
    # 0.8 rc per pixel at 100 deg/s per 100 rc: 0.8 deg/s per pixel of yaw error.
    assert g.yaw.kp == pytest.approx(math.radians(0.8))
    assert g.yaw.ki == pytest.approx(math.radians(8e-4))
    assert MissionConfig().gains == g


def test_camera_projection_and_fov():
    cam = PAPER_CAMERA
    uv = cam.project(np.array([[0.24, -0.14, 2.0]]))
    assert uv[0] == pytest.approx([247 + 466 * 0.12, 174 - 467 * 0.07])
    assert math.degrees(cam.hfov_rad) == pytest.approx(54.5, abs=0.1)
    half = cam.scaled(240, 180)
    assert (half.fx, half.cy) == (233.0, 87.0)
    with pytest.raises(ValueError):
        cam.project(np.array([[0, 0, -1.0]]))


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(fx=-1.0), "camera.fx"),
        (dict(width=0), "camera.width"),
        (dict(cx=900.0), "principal point"),
        (dict(dist=(0.1, 0.2)), "camera.dist"),
    ],
)
def test_camera_rejects_impossible_values(kwargs, words):
    with pytest.raises(ConfigError, match=words):
        CameraModel(**kwargs)


def test_thresholds_and_window_validation():
    with pytest.raises(ConfigError, match="d_t1_m must be smaller"):
        Thresholds(d_t1_m=1.7)
    with pytest.raises(ConfigError, match="window.width_m"):
        Window(width_m=float("nan"))
    with pytest.raises(ConfigError, match="airframe is wider"):
        from_dict(MissionConfig, {"airframe": {"size_m": 0.5}})


def test_toml_round_trip(tmp_path):
    cfg = from_dict(MissionConfig, {"camera": {"fx": 500.0, "dist": [0.01, -0.02, 0.0, 0.0]},
                                    "thresholds": {"y_t_m": 0.03}, "end_action": "hold"})
    path = tmp_path / "c.toml"
    path.write_text(dumps_toml(to_dict(cfg)))
    back = load_config(path)
    assert back == cfg
    assert back.camera.fx == 500.0 and back.camera.dist == (0.01, -0.02, 0.0, 0.0)
    assert back.thresholds.y_t_m == 0.03 and back.thresholds.z_t_m == 0.015


@pytest.mark.parametrize(
    "text, words",
    [
        ("[camera]\nfocal = 3\n", r"unknown key\(s\) focal in \[camera\]"),
        ("speed = 3\n", "unknown key"),
        ('[camera]\nfx = "big"\n', "camera.fx must be a number"),
        ("[camera]\nwidth = 480.5\n", "camera.width must be a whole number"),
        ("[thresholds]\nd_t3_m = 2.0\n", "d_t3_m must be smaller"),
        ("camera = 3\n", "camera must be a table"),
        ("[camera\n", "not valid TOML"),
        ('end_action = "crash"\n', "end_action"),
    ],
)
def test_toml_errors_name_the_key(tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=words) as info:
        load_config(path)
    assert isinstance(info.value, PassageError) and isinstance(info.value, ValueError)
    assert str(path) in str(info.value)


def test_missing_file():
    with pytest.raises(ConfigError, match="does not exist"):
        read_toml("/nonexistent/x.toml")
