"""Rendered calibration boards: a checkerboard seen through a camera with a known K and distortion.

Each pixel of the (distorted) image is traced back: undistorted to the ideal pinhole image, then through
the inverse of the board-to-image homography K [r1 r2 t] onto the board, where the board's colour is
looked up (4 x 4 supersampled, so edges are anti-aliased as a real sensor's are); sensor noise on top.
"""

from __future__ import annotations

import cv2
import numpy as np

from companion.config import CameraModel


def board_texture(cols: int, rows: int, px_per_square: int = 40, margin_squares: float = 1.0) -> np.ndarray:
    """White-margined checkerboard with ``cols x rows`` inner corners; 1 texel = 1/px_per_square square."""
    n_x, n_y = cols + 1, rows + 1
    m = int(margin_squares * px_per_square)
    tex = np.full((n_y * px_per_square + 2 * m, n_x * px_per_square + 2 * m), 235, np.uint8)
    for j in range(n_y):
        for i in range(n_x):
            if (i + j) % 2 == 0:
                tex[m + j * px_per_square: m + (j + 1) * px_per_square, m + i * px_per_square: m + (i + 1) * px_per_square] = 20
    return tex


_IDEAL: dict = {}


def _ideal_pixels(camera: CameraModel, ss: int) -> np.ndarray:
    """Where each (supersampled) pixel of the distorted image lies in the ideal pinhole image (cached)."""
    key = (camera, ss)
    if key not in _IDEAL:
        w, h = camera.width, camera.height
        ys, xs = np.mgrid[0:h * ss, 0:w * ss].astype(np.float64)
        pix = np.stack([(xs + 0.5) / ss - 0.5, (ys + 0.5) / ss - 0.5], axis=-1).reshape(-1, 1, 2)
        _IDEAL[key] = cv2.undistortPoints(pix, camera.K, camera.dist_coeffs, P=camera.K).reshape(-1, 2)
    return _IDEAL[key]


def render_board(camera: CameraModel, cols: int, rows: int, square_m: float, rvec, tvec, **kw) -> np.ndarray:
    """BGR image of the checkerboard (its first inner corner at the board origin, x along cols) at rvec, tvec."""
    pps = 40  # board metres -> texel: the first inner corner is at texel (margin + pps, margin + pps)
    return render_texture(camera, board_texture(cols, rows, pps), pps / square_m, pps * 2.0, rvec, tvec, **kw)


def render_charuco(camera: CameraModel, board, rvec, tvec, **kw) -> np.ndarray:
    """BGR image of an OpenCV ChArUco board (board origin at its outer top-left corner) at rvec, tvec."""
    cols, rows = board.getChessboardSize()
    pps, margin = 60, 60
    tex = board.generateImage((cols * pps + 2 * margin, rows * pps + 2 * margin), marginSize=margin)
    return render_texture(camera, tex, pps / board.getSquareLength(), float(margin), rvec, tvec, **kw)


def render_texture(camera: CameraModel, tex: np.ndarray, texel_per_m: float, origin_texel: float, rvec, tvec, *,
                   noise: float = 2.0, seed: int = 0, background: int = 120, ss: int = 2) -> np.ndarray:
    """A flat grey texture (board metres x, y -> texel origin + texel_per_m * (x, y)) seen through the camera."""
    tex = tex.astype(np.float32)
    off, s = origin_texel, texel_per_m
    w, h = camera.width, camera.height
    ideal = _ideal_pixels(camera, ss)
    r, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
    H = camera.K @ np.column_stack([r[:, 0], r[:, 1], np.asarray(tvec, np.float64).reshape(3)])
    b = np.linalg.inv(H) @ np.vstack([ideal.T, np.ones(len(ideal))])
    bx, by = b[0] / b[2], b[1] / b[2]
    map_x = (bx * s + off - 0.5).reshape(h * ss, w * ss).astype(np.float32)
    map_y = (by * s + off - 0.5).reshape(h * ss, w * ss).astype(np.float32)
    img = cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=background)
    img = img.reshape(h, ss, w, ss).mean(axis=(1, 3))
    rng = np.random.default_rng(seed)
    img = img + rng.normal(0, noise, img.shape)
    g = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)


def random_pose(rng: np.random.Generator, camera: CameraModel, cols: int, rows: int, square_m: float):
    """A pose with the whole board in view, tilted up to ~40 deg, filling a good part of the frame."""
    bw, bh = (cols - 1) * square_m, (rows - 1) * square_m
    corners = np.array([[0, 0, 0], [bw, 0, 0], [bw, bh, 0], [0, bh, 0]], np.float64)
    for _ in range(200):
        rvec = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3)])
        dist_m = rng.uniform(1.1, 2.0) * max(bw, bh) * camera.fx / camera.width
        r, _ = cv2.Rodrigues(rvec)
        centre = r @ np.array([bw / 2, bh / 2, 0])
        target = np.array([rng.uniform(-0.15, 0.15) * dist_m, rng.uniform(-0.12, 0.12) * dist_m, dist_m])
        tvec = target - centre
        p, _ = cv2.projectPoints(corners, rvec, tvec, camera.K, camera.dist_coeffs)
        p = p.reshape(-1, 2)
        m = 1.2 * square_m / dist_m * camera.fx  # a square of white margin stays in view
        if (p[:, 0] > m).all() and (p[:, 0] < camera.width - m).all() and (p[:, 1] > m).all() \
                and (p[:, 1] < camera.height - m).all():
            return rvec, tvec
    raise RuntimeError("no pose found")  # pragma: no cover
