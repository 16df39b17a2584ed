"""Sub-pixel refinement of a quad on its edges (Part 1): the sides' lines from gradient peaks across them.

:func:`refine_quad` samples intensity profiles across each side of a coarse quad, finds the gradient peak
of the expected polarity to a fraction of a pixel, fits a line to each side with outlier rejection and
intersects adjacent lines for the corners; the fraction of profiles on each line is the side's support.
The :class:`Candidate` it returns carries that evidence and a confidence (weakest support, rectangle
error against :func:`rect_tolerance`, line residuals), which :class:`~companion.vision.WindowDetector`
holds to its checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.config import CameraModel, Window
from companion.vision import quad as Q


@dataclass
class Candidate:
    """A refined quad and its evidence (for debugging and tests)."""

    corners: np.ndarray
    support: np.ndarray        # per side, fraction of profiles on the fitted line
    residual_px: float         # RMS distance of the edge points to their side's line
    rect_error: float
    contrast: float            # frame band mean minus inside band mean (grey levels), signed
    confidence: float
    fill: float = 0.0          # (centre median - inside band) / (frame band - inside band): ~0 for the opening
    face: object = None        # FaceEvidence of the box face around it, when checked
    prior: np.ndarray | None = None  # the opening predicted from the box face's outline (face-first)
    line_face: bool = False    # that face found from its sides' lines, not as an edge loop
    colour: bool = False       # found on the colour-projected frame (a faint face-first prediction)
    hinted: bool = False       # predicted by the caller's hint (detect's hint_px), not by the face


def rect_tolerance(corners: np.ndarray, max_rect_error: float, rect_slack_px: float) -> float:
    """Allowed rectangle error for a quad: ``max_rect_error`` plus ``rect_slack_px`` over its height in
    pixels (the corners of a small, far entrance are good to a fraction of a pixel, which is several
    per cent of its aspect)."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = corners.tolist()
    h = 0.5 * (math.hypot(x2 - x1, y2 - y1) + math.hypot(x0 - x3, y0 - y3))
    return max_rect_error + rect_slack_px / max(4.0, h)


def refine_quad(grayf: np.ndarray, quad: np.ndarray, radius: int, *, camera: CameraModel, window: Window,
            polarity: str, min_contrast: float, min_support: float, max_rect_error: float,
            rect_slack_px: float, weak_support: float | None = None) -> Candidate | None:
    """Fit a line to each side from gradient peaks across it; corners = intersections of the lines.

    ``weak_support`` (a quad predicted from the box face): the two weakest sides may be supported down to
    it; the confidence then goes by the third weakest.

    ``polarity``: "dark" (inside darker than the frame), "bright", "either" (the quad's mean step decides)
    or "sides" (each side's own mean step decides: an opening lit about as the face, where the back wall
    seen through it is lighter and a side wall darker; the contrast is then the sides' mean step size and
    the middle's ``fill`` is not measured, 0).

    All four sides are processed at once: ``_SAMPLES`` profiles per side, each ``2 * radius + 3``
    px long across the edge, sampled with one ``cv2.remap``.
    """
    sides = _sides(quad, 4.0)
    if sides is None:
        return None
    a, d, length, n = sides
    offs = np.arange(-radius - 1, radius + 2, dtype=np.float64)
    p = a[:, None, :] + (_T[None, :, None] * length[:, None, None]) * d[:, None, :]  # 4 x K x 2
    mx = (p[:, :, 0, None] + offs[None, None, :] * n[:, None, None, 0]).reshape(-1, offs.size)
    my = (p[:, :, 1, None] + offs[None, None, :] * n[:, None, None, 1]).reshape(-1, offs.size)
    prof = cv2.remap(grayf, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    band_size = prof.shape[0] * radius  # .sum() / size: the mean, without np.mean's own overhead
    inside_mean = prof[:, :radius].sum() / band_size
    contrast = float(prof[:, -radius:].sum() / band_size - inside_mean)  # > 0: inside darker
    if polarity == "dark":
        sign = 1.0
    elif polarity == "bright":
        sign = -1.0
    elif polarity == "sides":  # each side its own: the step across it, averaged along it
        step = (prof[:, -radius:].mean(axis=1) - prof[:, :radius].mean(axis=1)).reshape(4, _K).mean(axis=1)
        sign = np.where(step >= 0, 1.0, -1.0).repeat(_K)[:, None]
        contrast = float(np.abs(step).mean())
    else:
        sign = 1.0 if contrast >= 0 else -1.0
    g = (0.5 * sign) * (prof[:, 2:] - prof[:, :-2])  # derivative along the outward normal
    rows = np.arange(g.shape[0])
    kmax = np.argmax(g, axis=1)
    km = np.minimum(np.maximum(kmax, 1), g.shape[1] - 2)
    y0, y1, y2 = g[rows, km - 1], g[rows, km], g[rows, km + 1]
    den = y0 - 2.0 * y1 + y2
    ok_den = (kmax == km) & (den < -1e-6)
    frac = np.where(ok_den, 0.5 * (y0 - y2) / np.where(ok_den, den, -1.0), 0.0)
    shift = (offs[1:-1][kmax] + np.minimum(np.maximum(frac, -0.5), 0.5)).reshape(4, _K)
    w = (g[rows, kmax] >= max(3.0, 0.25 * min_contrast)).reshape(4, _K)
    if (w.sum(axis=1) < 4).any():
        return None
    pts = p + shift[:, :, None] * n[:, None, :]  # 4 x K x 2 edge points
    # fit, drop points > 2 px off, refit; inliers within 1 px.  The weighted moments of each side's
    # points (1, x, y, xx, yy, xy) in one product per pass: these arrays are tiny, the calls are the cost
    x, y = pts[:, :, 0], pts[:, :, 1]
    feats = np.empty((4, _K, 6))  # 4 x K x 6: 1, x, y, xx, yy, xy
    feats[:, :, 0] = 1.0
    feats[:, :, 1], feats[:, :, 2] = x, y
    feats[:, :, 3], feats[:, :, 4], feats[:, :, 5] = x * x, y * y, x * y
    wf = w.astype(np.float64)
    for thr in (2.0, 1.0):
        mom = np.einsum("sk,skf->sf", wf, feats)
        sw = mom[:, 0]
        if sw.min() < 3:
            return None
        mx_, my_ = mom[:, 1] / sw, mom[:, 2] / sw
        sxx = mom[:, 3] - sw * mx_ * mx_
        syy = mom[:, 4] - sw * my_ * my_
        sxy = mom[:, 5] - sw * mx_ * my_
        th = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of the line
        ln = np.empty((4, 2))  # line normals
        ln[:, 0], ln[:, 1] = -np.sin(th), np.cos(th)
        dist = np.abs((x - mx_[:, None]) * ln[:, 0, None] + (y - my_[:, None]) * ln[:, 1, None])
        if thr == 2.0:
            wf = wf * (dist <= thr)
        else:
            inl = (wf > 0) & (dist <= thr)
    support = inl.sum(axis=1) / _K
    d_in = dist[inl]
    res = math.sqrt(float(np.dot(d_in, d_in)) / d_in.size) if d_in.size else float("inf")
    m = np.empty((4, 2))
    m[:, 0], m[:, 1] = mx_, my_
    c = (ln * m).sum(axis=1)  # line i: ln_i . x = c_i
    n0, c0 = ln[_PREV], c[_PREV]  # the previous side meets this side at corner i
    det = n0[:, 0] * ln[:, 1] - n0[:, 1] * ln[:, 0]
    if np.abs(det).min() < 1e-6:
        return None
    corners = np.empty((4, 2))
    corners[:, 0] = (c0 * ln[:, 1] - n0[:, 1] * c) / det
    corners[:, 1] = (n0[:, 0] * c - c0 * ln[:, 0]) / det
    if not Q.is_convex_clockwise(corners):
        return None
    rect_err = Q.rectangle_error(corners, camera, window)
    # the middle of the quad (bilinear grid over the central half): an opening is dark all through,
    # a framed poster (dark frame, light middle) is light there
    tol = rect_tolerance(corners, max_rect_error, rect_slack_px)
    sup = np.sort(support)
    lenient = weak_support is not None
    weak = sup[0] < min_support and not (lenient and sup[0] >= weak_support and sup[2] >= min_support)
    if weak or rect_err > tol:
        return Candidate(corners=corners, support=support, residual_px=res, rect_error=rect_err,
                         contrast=contrast, confidence=0.0, fill=float("nan"))
    if polarity == "sides":
        fill = 0.0  # no one level inside: sides of either step (see refine_quad's doc)
    else:
        gp = corners[0] * _G00 + corners[1] * _G10 + corners[2] * _G11 + corners[3] * _G01
        mid = cv2.remap(grayf, gp[:, 0].astype(np.float32).reshape(1, -1),
                        gp[:, 1].astype(np.float32).reshape(1, -1), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
        med = float(np.partition(mid.ravel(), mid.size // 2)[mid.size // 2])
        fill = (med - float(inside_mean)) / contrast if abs(contrast) > 1e-6 else 1.0
    conf = (float(sup[2] if lenient else sup[0]) * math.exp(-((rect_err / tol) ** 2))
            * math.exp(-((res / 1.5) ** 2)))
    return Candidate(corners=corners, support=support, residual_px=res, rect_error=rect_err,
                     contrast=contrast, confidence=conf, fill=fill)


#: Profiles per side and where along the side they are taken (clear of the corners).
_K = 20
_T = np.linspace(0.1, 0.9, _K)
_PREV = np.array([3, 0, 1, 2])
#: Bilinear weights of the corners (TL, TR, BR, BL) for a 7 x 5 grid over the quad's central half.
_GU, _GV = (a.reshape(-1, 1) for a in np.meshgrid(np.linspace(0.25, 0.75, 7), np.linspace(0.25, 0.75, 5)))
_G00, _G10, _G11, _G01 = (1 - _GU) * (1 - _GV), _GU * (1 - _GV), _GU * _GV, (1 - _GU) * _GV


def _sides(quad: np.ndarray, min_length_px: float):
    """A quad's corners (4 x 2), its sides' unit directions, lengths and outward normals ((d_y, -d_x) for
    clockwise order, v down: :func:`~companion.vision.quad.side_frames`); None when a side is shorter than
    ``min_length_px``."""
    frames = Q.side_frames(quad)
    return None if frames[2].min() < min_length_px else frames


def fit_shift_scale(grayf: np.ndarray, quad: np.ndarray, *, max_shift_px: float, max_scale: float,
                    polarity: str = "dark", min_edge: float | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """The shift and scale (about its centre) of a predicted ``quad`` (TL, TR, BR, BL, clockwise) that puts
    its four sides on the strongest edges of ``polarity`` in ``grayf`` ("sides": of either sign on each
    side, see :func:`refine_quad`): three parameters, scored on the
    mean gradient across all four sides at once (a faint side on its own is lost in texture; four sides
    held to the prediction's shape add up).  Returns (moved quad, mean gradient per side at it), or None.

    A side's line moves along its normal by ``n . t + (s - 1) * dist``, ``dist`` the centre's distance to
    it, whatever the point along it: the search is over per-side offsets of one sampled profile each.

    ``min_edge``: None, or the mean gradient that three of the four sides must reach somewhere within the
    search's reach, else None before any search (the cheap part: one remap of the profiles).
    """
    sides = _sides(quad, 8.0)
    if sides is None:
        return None
    a, d, length, n = sides
    ctr = a.mean(axis=0)
    dist = ((a - ctr) * n).sum(axis=1)  # centre to each side's line, along its outward normal
    reach = max_shift_px + max_scale * float(dist.max()) + 2.0
    r = int(math.ceil(reach)) + 1
    offs = np.arange(-r, r + 1, dtype=np.float64)
    p = a[:, None, :] + (_T[None, :, None] * length[:, None, None]) * d[:, None, :]  # 4 x K x 2
    mx = (p[:, :, 0, None] + offs[None, None, :] * n[:, None, None, 0]).reshape(-1, offs.size)
    my = (p[:, :, 1, None] + offs[None, None, :] * n[:, None, None, 1]).reshape(-1, offs.size)
    prof = cv2.remap(grayf, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).reshape(4, _K, offs.size)
    sign = -1.0 if polarity == "bright" else 1.0
    gm = (0.5 * sign) * (prof[:, :, 2:] - prof[:, :, :-2]).mean(axis=1)  # 4 x (O - 2), at offs[1:-1]
    if polarity == "sides":  # a step of either sign on each side
        gm = np.abs(gm)
    if min_edge is not None and np.sort(gm.max(axis=1))[1] < min_edge:
        return None
    flat, row = gm.ravel(), np.arange(4) * gm.shape[1]  # gm[side, i] is flat[row[side] + i]

    def scores(tn: np.ndarray, sn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # tn: .. x 4, the shift's part of each side's offset (tx n_x + ty n_y); sn: .. x 4, the scale's
        delta = tn + sn
        pos = delta - offs[1]  # index into gm (offsets start at offs[1], 1 px apart)
        i0 = np.clip(np.floor(pos).astype(int), 0, gm.shape[1] - 2)
        fr = np.clip(pos - i0, 0.0, 1.0)
        i0 += row
        g_at = flat[i0] * (1.0 - fr) + flat[i0 + 1] * fr  # .. x 4
        # the weakest side counts twice: four edges, not one strong one and texture
        return g_at.sum(axis=-1) + g_at.min(axis=-1), g_at

    # coarse to fine: 1 px and 1 % steps over the whole range, then 0.5 px and 0.5 % around the best;
    # a side's offset tx n_x + ty n_y + (s - 1) dist, its terms on the grid's axes, summed broadcast
    ts = np.arange(-max_shift_px, max_shift_px + 1e-9, 1.0)
    ss = 1.0 + np.arange(-max_scale, max_scale + 1e-9, 0.01)
    score, _ = scores(ts[:, None, None, None] * n[:, 0] + ts[None, :, None, None] * n[:, 1],
                      (ss[None, None, :, None] - 1.0) * dist)
    k = np.unravel_index(int(np.argmax(score)), score.shape)
    t0, s0 = np.array([ts[k[0]], ts[k[1]]]), float(ss[k[2]])
    fine_t, fine_s = np.arange(-1.0, 1.0 + 1e-9, 0.5), np.arange(-0.01, 0.01 + 1e-9, 0.005)
    tx, ty, sc = np.meshgrid(np.clip(t0[0] + fine_t, -max_shift_px, max_shift_px),
                             np.clip(t0[1] + fine_t, -max_shift_px, max_shift_px),
                             np.clip(s0 + fine_s, 1.0 - max_scale, 1.0 + max_scale), indexing="ij")
    score, g_at = scores(tx[..., None] * n[:, 0] + ty[..., None] * n[:, 1], (sc[..., None] - 1.0) * dist)
    k = np.unravel_index(int(np.argmax(score)), score.shape)
    t = np.array([tx[k], ty[k]])
    s = float(sc[k])
    moved = ctr + s * (a - ctr) + t
    return moved, g_at[k]
