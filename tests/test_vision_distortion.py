"""The vision with a distorted camera: measured points are undistorted, the frame is not.

A rendered entrance (ideal pinhole image, exact ground truth) is warped through a strong barrel
distortion, as a wide lens would see it; the detector given the calibrated distortion reports the centre
and depth of the ideal image, the same detector without it is off.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from companion.config import PAPER_CAMERA, Window
from companion.vision.detector import WindowDetector
from companion.vision.quad import undistort_px
from sitl import synthetic as S

DISTORTED = PAPER_CAMERA.__class__(**{**PAPER_CAMERA.__dict__, "dist": (-0.28, 0.09, 0.0, 0.0, 0.0)})


def distort_image(pinhole_bgr: np.ndarray, camera) -> np.ndarray:
    """What a lens with ``camera.dist`` sees of the scene whose ideal pinhole image is ``pinhole_bgr``."""
    h, w = pinhole_bgr.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    pix = np.stack([xs, ys], axis=-1).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(pix, camera.K, camera.dist_coeffs, P=camera.K).reshape(h, w, 2).astype(np.float32)
    return cv2.remap(pinhole_bgr, ideal[..., 0], ideal[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def test_undistort_px_inverts_the_distortion():
    pts = np.array([[10.0, 12.0], [240.0, 170.0], [470.0, 350.0], [400.0, 40.0]])
    p3 = cv2.undistortPoints(pts.reshape(-1, 1, 2), DISTORTED.K, None).reshape(-1, 2)  # normalised
    distorted, _ = cv2.projectPoints(np.hstack([p3, np.ones((4, 1))]), np.zeros(3), np.zeros(3), DISTORTED.K,
                                     DISTORTED.dist_coeffs)
    assert np.allclose(undistort_px(distorted.reshape(-1, 2), DISTORTED), pts, atol=0.05)
    assert np.array_equal(undistort_px(pts, PAPER_CAMERA), pts)


def test_detector_with_the_calibrated_distortion_reports_the_ideal_centre():
    errs, errs_without, depth_errs = [], [], []
    for seed in range(20):
        scene = S.random_outside_scene(seed, distractors=0)
        img = distort_image(scene.image, DISTORTED)
        obs = WindowDetector(DISTORTED, Window()).detect(img)
        without = WindowDetector(PAPER_CAMERA, Window()).detect(img)
        if obs is None or without is None:
            continue
        errs.append(float(np.hypot(*np.subtract(obs.center_px, scene.center_px))))
        errs_without.append(float(np.hypot(*np.subtract(without.center_px, scene.center_px))))
        depth_errs.append(abs(obs.depth_m / scene.depth_m - 1))
        # the measured corners stay in the distorted image (drawn there; a Part 2 reference is cut there)
        assert np.allclose(obs.corners_px, without.corners_px, atol=1.0)
    assert len(errs) >= 10
    assert np.median(errs) < 0.5 and max(errs) < 1.5, errs
    assert np.median(errs_without) > 0.8, errs_without  # the same frames read as a pinhole camera
    assert max(depth_errs) < 0.02, depth_errs
