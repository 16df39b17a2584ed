"""Observations of the entrance made from a known relative pose, for driving the controller by script."""

from __future__ import annotations

import math

import numpy as np

from companion.config import PAPER_CAMERA, CameraModel, Window
from companion.vision.observation import WindowObservation
from vehicles.base import Telemetry


def observation(forward_m: float, right_m: float = 0.0, down_m: float = 0.0, yaw_rad: float = 0.0,
                camera: CameraModel = PAPER_CAMERA, window: Window = Window(),
                source: str = "contour") -> WindowObservation:
    """The entrance whose centre is at (forward, right, down) in the camera's level frame, its plane
    turned by ``yaw_rad`` about the vertical (positive: the vehicle must yaw right to face it)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    corners = []
    for x, y in window.corners_m():  # x right, y down in the window plane
        # Point in the camera frame: plane axis "right" rotated by the yaw about the camera's y axis.
        px = right_m + x * c
        pz = forward_m - x * s
        corners.append((px, down_m + y, pz))
    cam = np.array(corners)
    uv = camera.project(cam)
    center = tuple(camera.project(np.array([[right_m, down_m, forward_m]]))[0])
    top = np.linalg.norm(uv[1] - uv[0])
    bottom = np.linalg.norm(uv[2] - uv[3])
    depth = camera.fx * window.width_m / (0.5 * (top + bottom))
    yaw_px = (uv[2, 1] - uv[1, 1]) - (uv[3, 1] - uv[0, 1])
    return WindowObservation(center_px=center, corners_px=uv, depth_m=depth, yaw_error_px=float(yaw_px),
                             source=source)


def telemetry(t: float, **kw) -> Telemetry:
    return Telemetry(time_s=t, flying=True, **kw)
