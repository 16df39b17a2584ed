"""The opening's sides measured in the image, for the edge fit of :mod:`companion.vision.track`.

:func:`find_side` searches one side of a predicted opening along its normals (the offset at which the mean
gradient across its profiles peaks, weighted by the prediction, then profile by profile near it) and fits
a line to its edge points; :func:`runs_past` says whether a side's edge goes on past the corners of a
fitted opening (an opening's side ends at its corners); :func:`region_step` how much a side separates two
regions (the mean colours either side of it, :func:`side_means` and :func:`means_across`).  Pure functions
of the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.config import CameraModel, Window
from companion.vision import quad as Q


def corners3(window: Window) -> np.ndarray:
    """The opening's corners TL, TR, BR, BL in its own frame (metres, z = 0), 4 x 3."""
    c = np.zeros((4, 3), np.float64)
    c[:, :2] = window.corners_m()
    return c


def project(x: np.ndarray, pts3: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Points of the opening's frame (N x 3) in the image at pose ``x`` (rvec, tvec), N x 2 px."""
    p, _ = cv2.projectPoints(pts3.reshape(-1, 1, 3), x[:3], x[3:], camera.K, camera.dist_coeffs)
    return p.reshape(-1, 2)


@dataclass(frozen=True)
class Side:
    """One side of the opening as :func:`find_side` found it (side ``index``: 0 top, 1 right, 2 bottom, 3 left)."""

    index: int
    pts3: np.ndarray      # 3D sample points on the side (window frame)
    edge_px: np.ndarray   # measured edge points (image)
    rms_px: float
    sign: int
    agree: float = 1.0
    gradient: float = 0.0
    purity: float = 1.0   # of its edge points, the fraction of its polarity
    rival_out: float = 0.0  # the strongest other edge of its polarity beyond it (outward), relative to it
    rival_out_px: float = 0.0  # the outward rival's offset from the prediction (px, along the outward normal)
    alt_px: float | None = None  # the next edge out's offset (a later peak of the search, either polarity)
    second_look: bool = False  # found where the other sides' fit put it, not by the prior's search


SAMPLES_T = np.linspace(0.06, 0.94, 28)
BORDER_PX = 5.0  # edge points this close to the frame's border are not used


def find_side(grayf: np.ndarray, x0: np.ndarray, i: int, window: Window, camera: CameraModel, search_px: float,
               sigma_px: float, min_grad: float, max_side_rms_px: float, min_fraction: float,
               at_px: float | None = None, color: np.ndarray | None = None) -> tuple[Side | None, str]:
    """Side ``i`` of the opening predicted at ``x0``, searched along its normals within ``search_px``; with
    ``at_px``, the edge at that offset from the prediction (the rival of a first search) instead of the
    one the prior's weight prefers.  ``color``: the frame in BGR (uint8, unblurred): the profiles are then
    its colour projected on the colour step across the predicted line (:func:`_colour_profiles`), which
    shows an edge between two surfaces of about one grey level (the lit floor seen through the opening and
    a brown wall) that the grey profiles of ``grayf`` do not."""
    c3 = corners3(window)
    a3, b3 = c3[i], c3[(i + 1) % 4]
    pts3 = a3[None, :] + SAMPLES_T[:, None] * (b3 - a3)[None, :]
    p = project(x0, np.vstack([pts3, a3, b3]), camera)  # the samples and the ends, each on its own
    p, ends = p[:-2], p[-2:]
    d = ends[1] - ends[0]
    ln = float(np.hypot(*d))
    if ln < 20 or not np.all(np.isfinite(p)):
        return None, "too short"
    d /= ln
    n = np.array([d[1], -d[0]])  # outward for a clockwise quad (v down)
    h, w = grayf.shape
    r = int(math.ceil(search_px)) + 4
    offs = np.arange(-r, r + 1, dtype=np.float64)
    # a profile counts where the side itself is in view (3 px either side of it); the part of its search
    # range beyond the frame samples the border replicated, flat, so no edge is found there
    inside = np.ones(len(p), bool)
    for e in (p + 3 * n, p - 3 * n):
        inside &= (e[:, 0] >= 1) & (e[:, 0] <= w - 2) & (e[:, 1] >= 1) & (e[:, 1] <= h - 2)
    if inside.sum() < 8 or inside.sum() * ln / len(p) < 25:
        return None, "out of view"
    p, pts3 = p[inside], pts3[inside]
    mx = (p[:, 0, None] + offs[None, :] * n[0]).astype(np.float32)
    my = (p[:, 1, None] + offs[None, :] * n[1]).astype(np.float32)
    prof = None if color is None else _colour_profiles(color, mx, my, r)
    if prof is None:
        prof = cv2.remap(grayf, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    g = (prof[:, 2:] - prof[:, :-2]) * 0.5                     # signed gradient along the outward normal
    o = offs[1:-1]
    gm = g.mean(axis=0)
    keep = np.abs(o) <= search_px
    weight = np.exp(-0.5 * (o / max(sigma_px, 1.0)) ** 2) * keep
    # agreement: per profile, is there an edge within 2 px of each offset?  Either polarity, profile by
    # profile: the room's floor across the opening makes it brighter than the wall above the horizon and
    # darker below, so one side can change polarity along its length
    ag = np.abs(g)
    am = ag.mean(axis=0)
    wrap = np.concatenate([ag[:, -2:], ag, ag[:, :2]], axis=1)  # local[:, j]: max of ag[:, j-2 .. j+2], cyclic
    local = np.maximum(np.maximum(np.maximum(wrap[:, :-4], wrap[:, 1:-3]), np.maximum(wrap[:, 2:-2], wrap[:, 3:-1])),
                       wrap[:, 4:])
    frac_all = (local >= np.maximum(min_grad, 0.3 * am)[None, :]).mean(axis=0)
    score = am * frac_all * weight
    k = int(np.argmax(score)) if at_px is None else int(np.argmin(np.abs(o - at_px)))
    if score[k] <= 0:
        return None, "no edge"
    frac, peak = float(frac_all[k]), float(am[k])
    if peak < min_grad or frac < min_fraction:
        return None, f"weak edge (gradient {peak:.1f}, {100 * frac:.0f} % of profiles)"
    # the next edge out: the strongest other peak of the search 6 px or more beyond the chosen one (the
    # horizon seen through the opening lies inside it, the opening's own edge further out)
    others = np.zeros(len(score), bool)
    others[1:-1] = (score[1:-1] >= score[:-2]) & (score[1:-1] >= score[2:]) & (o[1:-1] >= o[k] + 6)
    others &= score >= 0.2 * score[k]
    alt_px = float(o[others][np.argmax(score[others])]) if others.any() else None
    # per profile: the strongest gradient within 3 px of the side's offset, sub-pixel
    lo, hi = max(1, k - 3), min(len(o) - 2, k + 3)
    j = np.argmax(ag[:, lo:hi + 1], axis=1)
    jj = np.clip(j + lo, 1, len(o) - 2)
    rows = np.arange(len(g))
    val = ag[rows, jj]
    ok = val >= max(min_grad * 0.6, 0.3 * peak)
    sg = np.sign(g[rows, jj])
    gl, gc, gr = sg * g[rows, jj - 1], sg * g[rows, jj], sg * g[rows, jj + 1]
    den = gl - 2 * gc + gr
    sub = np.where(np.abs(den) > 1e-6, 0.5 * (gl - gr) / np.where(np.abs(den) > 1e-6, den, 1.0), 0.0)
    off = o[jj] + np.clip(sub, -1, 1)
    sign = int(np.sign(np.sum(sg[ok]))) or 1
    purity = float(np.mean(sg[ok] == sign)) if ok.any() else 0.0
    # rivals: edges of the same polarity more than 3 px from the chosen one, unweighted by the prior
    ss = np.maximum(0.0, sign * gm) * frac_all * keep
    base = max(float(ss[k]), 1e-9)
    peak_at = np.zeros(len(ss), bool)
    peak_at[1:-1] = (ss[1:-1] >= ss[:-2]) & (ss[1:-1] >= ss[2:])
    far_out = peak_at & (o > o[k] + 3)
    rival_out = float(ss[far_out].max()) / base if far_out.any() else 0.0
    rival_out_px = float(o[far_out][np.argmax(ss[far_out])]) if far_out.any() else 0.0
    e = p + off[:, None] * n[None, :]
    # an edge at the frame's own border (its last columns or rows) is not the opening's
    ok &= (e[:, 0] >= BORDER_PX) & (e[:, 0] <= w - 1 - BORDER_PX) & (e[:, 1] >= BORDER_PX) & (e[:, 1] <= h - 1 - BORDER_PX)
    if ok.sum() < max(6, min_fraction * len(p)):
        return None, f"edge on {ok.sum()} of {len(p)} profiles"
    e, pts3 = e[ok], pts3[ok]
    for _ in range(2):  # a line through the edge points, outliers dropped
        vx, vy, x, y = cv2.fitLine(e.astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).reshape(4)
        dist = np.abs((e[:, 0] - x) * vy - (e[:, 1] - y) * vx)
        good = dist <= max(1.5, 2.5 * float(np.median(dist)))
        e, pts3 = e[good], pts3[good]
        if len(e) < max(6, min_fraction * inside.sum()):
            return None, "edge points not on a line"
    vx, vy, x, y = cv2.fitLine(e.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).reshape(4)
    rms = float(np.sqrt(np.mean(((e[:, 0] - x) * vy - (e[:, 1] - y) * vx) ** 2)))
    if rms > max_side_rms_px:
        return None, f"edge not straight (RMS {rms:.2f} px)"
    return Side(i, pts3, e, rms, sign, frac, peak, purity, rival_out, rival_out_px, alt_px), ""


#: BGR weights of OpenCV's grey conversion: a colour step is signed as its grey step is.
_GREY_BGR = np.array([0.114, 0.587, 0.299], np.float32)


def _colour_profiles(color: np.ndarray, mx: np.ndarray, my: np.ndarray, r: int, min_step: float = 5.0,
                     min_cos: float = 0.7) -> np.ndarray | None:
    """Profiles (rows of ``mx`` / ``my``, offset 0 at column ``r``) of the BGR frame ``color``, blurred
    along the normal as the grey frame is (sigma 1 px) and projected on the colour step across the middle
    (the mean 2..8 px beyond minus the mean 2..8 px within, over all the profiles), signed as the grey step
    is; None when the profiles are too short, when either half of the side steps by less than ``min_step``
    (no two surfaces meet there: the grain of a wall has colour gradients too), or when the two halves' steps
    are further apart in direction than ``min_cos`` (the same two surfaces meet all along an edge; across a
    line through a coloured wall's grain the step changes from place to place).  The projection is on the
    unit colour direction, so an achromatic step projects to sqrt(3) times its grey step: scaled down to grey
    units, fewer true sides were found on the development flights and more wrong fits won (1612 -> 1512
    found of 2400, 2 -> 7 wrong of 1200 elsewhere)."""
    far = min(8, r)
    if far < 3 or len(mx) < 4:
        return None
    pc = cv2.remap(color, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
    pc = cv2.GaussianBlur(pc, (5, 1), sigmaX=1.0, sigmaY=0.1)
    steps = pc[:, r + 2:r + far + 1].mean(axis=1) - pc[:, r - far:r - 1].mean(axis=1)  # per profile, P x 3
    half = len(steps) // 2
    a, b = steps[:half].mean(axis=0), steps[half:].mean(axis=0)
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if min(na, nb) < min_step or float(a @ b) < min_cos * na * nb:
        return None  # no step along part of it, or halves that step between other colours: no one edge
    step = a + b
    u = step / float(np.sqrt(step @ step))
    if float(step @ _GREY_BGR) < 0:
        u = -u
    return pc @ u


def runs_past(grayf: np.ndarray, corners: np.ndarray, side: Side, strength: float = 0.5, min_px: float = 8.0,
               fraction: float = 0.1, min_agree: float = 0.7) -> bool:
    """Whether the edge of ``side`` goes on past either of its corners (``corners``: the fitted opening's,
    px): along its line's extension, from 3 px past the corner for ``fraction`` of its length (at least
    ``min_px``), the mean signed gradient across the line (at its strongest within 2 px of it) is at least
    ``strength`` times the side's own, and ``min_agree`` of the samples in view have that sign and half
    that: one coherent edge, not the grain of the wall, whose gradients at the line average out."""
    a, b = corners[side.index], corners[(side.index + 1) % 4]
    d = b - a
    ln = float(np.hypot(*d))
    if ln < 12:
        return False
    d /= ln
    n = np.array([d[1], -d[0]])
    ext = np.arange(3.0, 3.0 + max(min_px, fraction * ln), 2.0)
    offs = np.arange(-3.0, 4.0)
    h, w = grayf.shape[:2]
    strong = max(2.0, strength * side.gradient)
    for end, sgn in ((a, -1.0), (b, 1.0)):
        p = end[None, :] + sgn * ext[:, None] * d[None, :]
        ok = (p[:, 0] >= BORDER_PX + 3) & (p[:, 0] <= w - 4 - BORDER_PX) & (p[:, 1] >= BORDER_PX + 3) \
            & (p[:, 1] <= h - 4 - BORDER_PX)
        if ok.sum() < 4:
            continue
        p = p[ok]
        mx = (p[:, 0, None] + offs[None, :] * n[0]).astype(np.float32)
        my = (p[:, 1, None] + offs[None, :] * n[1]).astype(np.float32)
        prof = cv2.remap(grayf, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        g = (prof[:, 2:] - prof[:, :-2]) * 0.5  # signed, across the line, offsets -2..2
        gm = g.mean(axis=0)
        k = int(np.argmax(np.abs(gm)))
        if abs(float(gm[k])) >= strong and float(np.mean(np.sign(gm[k]) * g[:, k] >= 0.5 * strong)) >= min_agree:
            return True
    return False


def region_step(image: np.ndarray, x: np.ndarray, i: int, window: Window, camera: CameraModel) -> float:
    """How much side ``i`` of the opening at pose ``x`` separates: the norm of the difference of
    :func:`side_means`' two means; infinite when too little of it is in view to tell."""
    m = side_means(image, x, i, window, camera)
    return math.inf if m is None else float(np.linalg.norm(m[0] - m[1]))


def side_means(image: np.ndarray, x: np.ndarray, i: int, window: Window, camera: CameraModel,
               part: tuple[float, float] = (0.0, 1.0), far_px: float = 8.0) -> tuple[np.ndarray, np.ndarray] | None:
    """The mean colour (or grey) of ``image`` just beyond side ``i`` of the opening at pose ``x`` and just
    within it (:func:`means_across`, to ``far_px``), over the ``part`` of its samples (fractions of its
    length from its first corner); None when too little of it is in view, or too short, to tell."""
    c3 = corners3(window)
    a3, b3 = c3[i], c3[(i + 1) % 4]
    t = SAMPLES_T[(SAMPLES_T >= part[0]) & (SAMPLES_T <= part[1])]
    p = project(x, np.vstack([a3, b3, a3[None, :] + t[:, None] * (b3 - a3)[None, :]]), camera)
    d = p[1] - p[0]
    ln = float(np.hypot(*d))
    if ln < 12 or not np.all(np.isfinite(p)):
        return None
    return means_across(image, p[2:], np.array([d[1], -d[0]]) / ln, far_px=far_px)


def means_across(image: np.ndarray, p: np.ndarray, n: np.ndarray, near_px: float = 2.0,
                 far_px: float = 8.0) -> tuple[np.ndarray, np.ndarray] | None:
    """The mean colour (or grey) of ``image`` ``near_px``..``far_px`` beyond the points ``p`` (along the
    unit normal ``n``) and within them, over the points in view; None when fewer than a third of them (or
    than 4) are."""
    h, w = image.shape[:2]
    inside = np.ones(len(p), bool)
    for e in (p + far_px * n, p - far_px * n):
        inside &= (e[:, 0] >= 0) & (e[:, 0] <= w - 1) & (e[:, 1] >= 0) & (e[:, 1] <= h - 1)
    if inside.sum() < max(4, len(p) // 3):
        return None
    offs = np.arange(near_px, far_px + 0.5)
    pv = p[inside]
    means = []
    for sgn in (1.0, -1.0):
        mx = (pv[:, 0, None] + sgn * offs[None, :] * n[0]).astype(np.float32)
        my = (pv[:, 1, None] + sgn * offs[None, :] * n[1]).astype(np.float32)
        prof = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        means.append(np.asarray(prof, np.float64).reshape(-1, 1 if prof.ndim == 2 else prof.shape[2]).mean(axis=0))
    return means[0], means[1]


def beyond_face_ratio(image: np.ndarray, corners_px: np.ndarray) -> float:
    """How little the band beyond some side of the opening ``corners_px`` (TL, TR, BR, BL, px) looks like
    the face around the opening: per side, the distance of its beyond-mean (:func:`means_across`) from the
    median of the other sides' beyond-means (the face, one surface) over the distance of its within-mean
    from it (+1 grey level); the largest over the sides with two others to compare with (0.0 when none).

    The band beyond each side of the opening is the box's face; within, what is seen through the opening.
    A side taken at another edge out (the edge of a print above the opening, in a dark room whose lit
    floor's horizon was taken for the bottom) has the face within it and the print beyond: a ratio of
    10-20, where the opening's own sides stay below 4 in 99 % of the development flights' fits."""
    c, d, ln, n = Q.side_frames(corners_px)
    means = [None if ln[i] < 12 else means_across(image, c[i] + (SAMPLES_T * ln[i])[:, None] * d[i], n[i])
             for i in range(4)]
    worst = 0.0
    for i, m in enumerate(means):
        others = [o[0] for j, o in enumerate(means) if j != i and o is not None]
        if m is None or len(others) < 2:
            continue
        face = np.median(np.array(others), axis=0)
        worst = max(worst, float(np.linalg.norm(m[0] - face) / (np.linalg.norm(m[1] - face) + 1.0)))
    return worst
