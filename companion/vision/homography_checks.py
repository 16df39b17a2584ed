"""Part 2's checks of a reference -> frame homography before it is trusted (see
:mod:`companion.vision.homography`): :func:`check_homography` (inliers, their ratio, median residual,
``det(H[:2,:2])``, the condition number in normalised coordinates), :func:`projection_spread` (how well
the inliers pin the projected opening's centre and scale) and :func:`projected_quad_ok` (the projected
corners an image of the W x H entrance)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from companion.config import CameraModel, Window
from companion.vision import quad as Q


@dataclass
class HomographyCheck:
    """Outcome of :func:`check_homography`: ``ok`` and, if not, the first ``reason`` it failed."""

    ok: bool
    reason: str = ""
    inliers: int = 0
    inlier_ratio: float = 0.0
    median_error_px: float = float("inf")
    det: float = 0.0
    condition: float = float("inf")


def normalised_condition(h: np.ndarray, width: int, height: int) -> float:
    """Condition number (sigma_1 / sigma_3) of H expressed in coordinates scaled to about [-1, 1]."""
    s = 2.0 / max(width, height)
    t = np.array([[s, 0, -s * width / 2], [0, s, -s * height / 2], [0, 0, 1.0]])
    hn = t @ h @ np.linalg.inv(t)
    sv = np.linalg.svd(hn, compute_uv=False)
    return float(sv[0] / sv[2]) if sv[2] > 0 else float("inf")


def check_homography(h: np.ndarray | None, src: np.ndarray, dst: np.ndarray, inlier_mask: np.ndarray | None,
                     camera: CameraModel, *, min_inliers: int = 15, min_inlier_ratio: float = 0.3,
                     max_median_error_px: float = 2.0, det_range: tuple[float, float] = (0.1, 10.0),
                     max_condition: float = 1e4) -> HomographyCheck:
    """Validate a reference -> frame homography fitted to ``src`` -> ``dst`` (N x 2, full-res px)."""
    if h is None or not np.all(np.isfinite(h)) or abs(h[2, 2]) < 1e-12:
        return HomographyCheck(False, "no homography")
    h = h / h[2, 2]
    n = len(src)
    inl = np.ones(n, bool) if inlier_mask is None else np.asarray(inlier_mask).reshape(-1).astype(bool)
    k = int(inl.sum())
    ratio = k / n if n else 0.0
    if k < min_inliers:
        return HomographyCheck(False, f"{k} inliers < {min_inliers}", k, ratio)
    if ratio < min_inlier_ratio:
        return HomographyCheck(False, f"inlier ratio {ratio:.2f} < {min_inlier_ratio}", k, ratio)
    p = cv2.perspectiveTransform(src[inl].reshape(-1, 1, 2).astype(np.float64), h).reshape(-1, 2)
    med = float(np.median(np.hypot(*(p - dst[inl]).T)))
    if med > max_median_error_px:
        return HomographyCheck(False, f"median reprojection error {med:.2f} px", k, ratio, med)
    det = float(np.linalg.det(h[:2, :2]))
    if not det_range[0] <= det <= det_range[1]:
        return HomographyCheck(False, f"det(H[:2,:2]) = {det:.3g} outside {det_range}", k, ratio, med, det)
    cond = normalised_condition(h, camera.width, camera.height)
    if cond > max_condition:
        return HomographyCheck(False, f"condition number {cond:.3g}", k, ratio, med, det, cond)
    return HomographyCheck(True, "", k, ratio, med, det, cond)


def projection_spread(h: np.ndarray, src: np.ndarray, dst: np.ndarray, corners_ref: np.ndarray,
                      min_sigma_px: float = 1.0) -> tuple[float, float]:
    """How well the inliers pin what the answer is made of: the 1-sigma of the projected opening's centre
    (px, largest axis) and of its scale (sqrt of its area, relative: the depth's relative 1-sigma), from
    the covariance of the 8 homography parameters fitted to ``src`` -> ``dst`` (N x 2 inliers, full-res
    px) with the inliers' RMS residual (at least ``min_sigma_px``) as their noise.

    A homography fitted to a few matches bunched in one corner of the wall fits them to a pixel and still
    puts the opening's far side, and so its centre and depth, where it likes: its spread says so."""
    h = h / h[2, 2]
    x, y = src[:, 0], src[:, 1]
    w = h[2, 0] * x + h[2, 1] * y + 1.0
    u = (h[0, 0] * x + h[0, 1] * y + h[0, 2]) / w
    v = (h[1, 0] * x + h[1, 1] * y + h[1, 2]) / w
    n = len(src)
    j = np.zeros((2 * n, 8))
    j[0::2, 0], j[0::2, 1], j[0::2, 2] = x / w, y / w, 1.0 / w
    j[1::2, 3], j[1::2, 4], j[1::2, 5] = x / w, y / w, 1.0 / w
    j[0::2, 6], j[0::2, 7] = -u * x / w, -u * y / w
    j[1::2, 6], j[1::2, 7] = -v * x / w, -v * y / w
    res = np.hypot(u - dst[:, 0], v - dst[:, 1])
    sig = max(min_sigma_px, float(np.sqrt(np.mean(res ** 2))))
    try:
        cov = np.linalg.inv(j.T @ j) * sig * sig
    except np.linalg.LinAlgError:
        return float("inf"), float("inf")
    hv = h.reshape(-1)[:8]
    steps = np.where(np.arange(8) < 6, 1e-6 * np.maximum(1.0, np.abs(hv)), 1e-9)
    params = np.vstack([hv, hv + np.diag(steps)])                       # 9 x 8: H and each nudge
    hs = np.concatenate([params, np.ones((9, 1))], axis=1).reshape(9, 3, 3)
    ch = np.column_stack([corners_ref, np.ones(4)]) @ hs.transpose(0, 2, 1)   # 9 x 4 x 3
    c = ch[..., :2] / ch[..., 2:]
    d1, d2 = c[:, 2] - c[:, 0], c[:, 3] - c[:, 1]
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    r = c[:, 1] - c[:, 0]
    t = (r[:, 0] * d2[:, 1] - r[:, 1] * d2[:, 0]) / np.where(np.abs(cross) > 1e-12, cross, 1e-12)
    centre = c[:, 0] + t[:, None] * d1                                     # the diagonals' intersection
    f = np.column_stack([centre, np.sqrt(np.maximum(0.5 * np.abs(cross), 1e-9))])
    f0 = f[0]
    jf = ((f[1:] - f0) / steps[:, None]).T
    cf = jf @ cov @ jf.T
    if not np.all(np.isfinite(cf)):
        return float("inf"), float("inf")
    c_sig = float(np.sqrt(max(0.0, np.max(np.linalg.eigvalsh(cf[:2, :2])))))
    d_sig = float(np.sqrt(max(0.0, cf[2, 2])) / f0[2])
    return c_sig, d_sig


def projected_quad_ok(corners: np.ndarray, camera: CameraModel, window: Window, *,
                      max_rect_error: float = 0.3, min_range_m: float = 0.25, max_range_m: float = 4.0) -> str:
    """'' if the projected reference corners form a plausible image of the entrance, else why not."""
    if not np.all(np.isfinite(corners)):
        return "projected corners not finite"
    if not Q.quad_shape_ok(corners, 30.0, 150.0, 4.0):
        return "projected quad not convex/clockwise or angles outside 30..150 deg"
    if not Q.plausible_size(corners, camera, window, min_range_m, max_range_m):
        return "projected quad of implausible size"
    err = Q.rectangle_error(corners, camera, window)
    if err > max_rect_error:
        return f"projected quad is not the entrance's shape (rectangle error {err:.2f})"
    return ""
