"""The box face's outline from straight edge segments, when its edge loop is broken or merged (Part 1).

Face-first (:class:`~companion.vision.WindowDetector`, ``face_first``) needs a quad of the box face's
shape; it takes them from closed edge loops.  A far box face whose loop is not closed (a print on the wall
touching it, the stand or the box's side wall joining it, a mark breaking its top edge) gives no such loop,
yet three of its four sides are still long straight edges.  :func:`face_quads_from_lines` finds them as
the straight runs of the edge outlines already traced (Douglas-Peucker; a merged loop still runs straight
along the face's sides), joins collinear pieces, and puts a face quad on every two roughly parallel sides
a face's width apart with a third side across them; the fourth side, not needed, goes where the face's
known (square) shape puts it.  Those quads are rough (the fourth side by a few per cent, and most are not
faces at all): :func:`box_ring_contrast` ranks them all at once, from an integral image, on a darker
middle inside four bands of one shade of face, and the caller refines the opening only the best few
predict and holds it to the whole face outline, as it does a loop's.

Coordinates: the outlines are in downscaled px (``scale`` of the frame); the quads come back in
full-resolution pixels, TL, TR, BR, BL.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from companion.config import Box, CameraModel, Window

#: A side is within this angle of the image axis it runs along (the face seen at up to ~30 deg of roll
#: and perspective).
_AXIS_TOL = math.tan(math.radians(20.0))
#: Two sides of a pair are within this angle of each other (cosine).
_PARALLEL_COS = math.cos(math.radians(10.0))
#: Collinear pieces of one edge: within this angle (cosine) and this many px of each other's line.
_MERGE_COS, _MERGE_PX = math.cos(math.radians(6.0)), 1.5
#: Segments kept per direction, longest first (a textured wall gives dozens; a face's sides are long).
_MAX_SEGMENTS = 24
#: Faces kept per frame, those of the darkest middles first.
LINE_FACES = 8
#: The ring's four bands may differ by the middle's contrast plus this many grey levels (one face).
_SPREAD_PX = 6.0
#: Faces kept per frame by their middle's colour step, when none has a darker middle.
_COLOUR_FACES = 2


def _segments(outlines: list[np.ndarray], min_len: float) -> tuple[np.ndarray, np.ndarray]:
    """(horizontal, vertical) segments, each n x 4 (x0, y0, x1, y1): the straight runs (Douglas-Peucker
    at 1.5 px) of the traced edge outlines, at least ``min_len`` long, collinear pieces joined, longest
    first; horizontal ones left to right, vertical ones top to bottom."""
    polys = []
    for c in outlines:
        if len(c) < 2 * min_len:
            continue
        p = cv2.approxPolyDP(c, 1.5, True).reshape(-1, 2)
        if len(p) >= 2:
            polys.append(p)
    if not polys:
        return np.zeros((0, 4)), np.zeros((0, 4))
    # every polygon's sides at once: each vertex with the next one round its own polygon
    p = np.concatenate(polys).astype(np.float64)
    sizes = np.array([len(q) for q in polys])
    ends = np.cumsum(sizes)
    nxt = np.arange(1, len(p) + 1)
    nxt[ends - 1] = ends - sizes
    s = np.hstack([p, p[nxt]])
    s = s[np.hypot(s[:, 2] - s[:, 0], s[:, 3] - s[:, 1]) >= min_len]
    dx, dy = s[:, 2] - s[:, 0], s[:, 3] - s[:, 1]
    h = s[np.abs(dy) <= _AXIS_TOL * np.abs(dx)]
    h = np.where((h[:, 2] < h[:, 0])[:, None], h[:, [2, 3, 0, 1]], h)
    v = s[np.abs(dx) <= _AXIS_TOL * np.abs(dy)]
    v = np.where((v[:, 3] < v[:, 1])[:, None], v[:, [2, 3, 0, 1]], v)
    return _merge(h, 0, min_len), _merge(v, 1, min_len)


def _merge(segs: np.ndarray, k: int, gap_px: float) -> np.ndarray:
    """Collinear pieces (within 6 deg and 1.5 px of each other's line, ``gap_px`` or less apart along it)
    joined into one segment: a mark on a long edge, or a print touching it, breaks its run.  ``k``: the coordinate they
    run along (0 horizontal, 1 vertical), start < end in it.  The ``_MAX_SEGMENTS`` longest come back."""
    length = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
    order = np.argsort(-length)[:2 * _MAX_SEGMENTS]
    out: list[list[float]] = []
    dirs: list[tuple[float, float]] = []
    for x0, y0, x1, y1 in segs[order].tolist():
        ln = math.hypot(x1 - x0, y1 - y0)
        ux, uy = (x1 - x0) / ln, (y1 - y0) / ln
        for i, o in enumerate(out):
            vx, vy = dirs[i]
            if abs(ux * vx + uy * vy) < _MERGE_COS:
                continue
            if (abs(vx * (y0 - o[1]) - vy * (x0 - o[0])) > _MERGE_PX
                    or abs(vx * (y1 - o[1]) - vy * (x1 - o[0])) > _MERGE_PX):
                continue
            lo_s, hi_s = (x0, x1) if k == 0 else (y0, y1)
            if lo_s > o[k + 2] + gap_px or hi_s < o[k] - gap_px:
                continue
            ta = vx * (x0 - o[0]) + vy * (y0 - o[1])
            tb = vx * (x1 - o[0]) + vy * (y1 - o[1])
            tl = math.hypot(o[2] - o[0], o[3] - o[1])
            t0, t1 = min(0.0, ta, tb), max(tl, ta, tb)
            out[i] = [o[0] + t0 * vx, o[1] + t0 * vy, o[0] + t1 * vx, o[1] + t1 * vy]
            break
        else:
            out.append([x0, y0, x1, y1])
            dirs.append((ux, uy))
    m = np.array(out, np.float64).reshape(-1, 4)
    return m[np.argsort(-np.hypot(m[:, 2] - m[:, 0], m[:, 3] - m[:, 1]))[:_MAX_SEGMENTS]]


def _three_sides(pairs: np.ndarray, across: np.ndarray, gap_lo: float, gap_hi: float,
                 *extents) -> tuple[np.ndarray, np.ndarray]:
    """Faces from a pair of sides running top to bottom (x0, y0, x1, y1 with y0 < y1; transpose the
    image for left-to-right ones) and a side across them: (k x 4 x 2 corners TL, TR, BR, BL of this
    frame, k scores: the three sides' length over the gap).  ``extents``: functions ``(length, on)``
    (arrays) of the face's extent along the pair, from the across side's length between the pair and how
    far both sides run on from it; one face per function for every three sides, in the functions' order."""
    none = np.zeros((0, 4, 2)), np.zeros(0)
    if len(pairs) < 2 or len(across) == 0:
        return none
    x0, y0, x1, y1 = pairs.T
    dx, dy = x1 - x0, y1 - y0
    ln = np.hypot(dx, dy)
    ya, yb = np.maximum(y0[:, None], y0[None, :]), np.minimum(y1[:, None], y1[None, :])
    mid = 0.5 * (ya + yb)
    gap = (x0[None, :] + dx[None, :] * (mid - y0[None, :]) / dy[None, :]
           - x0[:, None] - dx[:, None] * (mid - y0[:, None]) / dy[:, None])  # b's x minus a's at the middle
    ok = (gap >= gap_lo) & (gap <= gap_hi) & (yb - ya >= 0.0)
    ok &= np.abs(dx[:, None] * dx[None, :] + dy[:, None] * dy[None, :]) >= _PARALLEL_COS * ln[:, None] * ln[None, :]
    ok &= np.minimum(ln[:, None], ln[None, :]) >= 0.3 * gap
    i, j = np.nonzero(ok)
    if i.size == 0:
        return none
    g = gap[i, j][:, None]                                   # P x 1
    cx0, cy0, cx1, cy1 = (v[None, :] for v in across.T)      # 1 x C
    cdx, cdy = cx1 - cx0, cy1 - cy0
    meets = []
    for m in (i, j):  # where c's line meets a's (b's) line: p0 + t d
        mdx, mdy = dx[m][:, None], dy[m][:, None]
        den = mdx * cdy - mdy * cdx
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((cx0 - x0[m][:, None]) * cdy - (cy0 - y0[m][:, None]) * cdx) / den
        meets.append((x0[m][:, None] + t * mdx, y0[m][:, None] + t * mdy))
    (pax, pay), (pbx, pby) = meets
    near = 0.5 * g
    with np.errstate(invalid="ignore"):
        good = (np.minimum(cx1, pbx) - np.maximum(cx0, pax) >= 0.5 * g)  # c runs between a and b
        good &= (pay >= y0[i][:, None] - near) & (pay <= y1[i][:, None] + near)
        good &= (pby >= y0[j][:, None] - near) & (pby <= y1[j][:, None] + near)
    good &= np.isfinite(pay) & np.isfinite(pby)
    p, c = np.nonzero(good)
    if p.size == 0:
        return none
    ia, ib = i[p], j[p]
    pa = np.stack([pax[p, c], pay[p, c]], axis=1)
    pb = np.stack([pbx[p, c], pby[p, c]], axis=1)
    gg = g[p, 0]
    length = np.hypot(*(pb - pa).T)
    da = np.stack([dx[ia], dy[ia]], axis=1) / ln[ia, None]
    db = np.stack([dx[ib], dy[ib]], axis=1) / ln[ib, None]
    score = (ln[ia] + ln[ib] + np.hypot(cdx[0, c], cdy[0, c])) / gg
    quads, scores = [], []
    for other_of in extents:
        for below in (True, False):
            # the face on the side of c where both sides run on for 0.3 of the gap at least (the stand or a
            # print may continue a side past the face: either side may hold)
            on = (np.minimum(y1[ia] - pa[:, 1], y1[ib] - pb[:, 1]) if below
                  else np.minimum(pa[:, 1] - y0[ia], pb[:, 1] - y0[ib]))
            keep = on >= 0.3 * gg
            ext = (1.0 if below else -1.0) * other_of(length, on)[:, None]
            qa, qb = pa + ext * da, pb + ext * db
            q = np.stack([pa, pb, qb, qa] if below else [qa, qb, pb, pa], axis=1)
            quads.append(q[keep])
            scores.append(score[keep])
    return np.concatenate(quads), np.concatenate(scores)


def face_quads_from_lines(outlines: list[np.ndarray], *, scale: float, side_px: tuple[float, float],
                          aspect: float = 1.0) -> np.ndarray:
    """Face quads (full-resolution px, TL, TR, BR, BL) from three sides found as straight segments.

    ``side_px``: the face's (min, max) side in downscaled pixels (its range of distances); ``aspect``: the
    face's height over width in the image of a frontal view (``fy * H / (fx * W)``).  Two parallel sides
    (left and right, or top and bottom) a face's width apart, each at least 0.3 of it long, side by side,
    and a third side across them over half the gap, meeting both within half the gap of their ends: the
    corners are the lines' meeting points, the face on the side of the third where both run on for 0.3
    of the gap, the fourth side at the face's height along a left-right pair (or the pair's own run when
    longer, up to 1.3 x), at the pair's own run along a top-bottom one (0.75-1 x the height: the face
    seen at an angle is narrower, not shorter) and also at the height (the face seen square on, when
    what touches its top and bottom cut their runs short: a print above it, the stand below).  Every such
    quad, k x 4 x 2, unranked."""
    lo, hi = side_px
    hs, vs = _segments(outlines, max(6.0, 0.3 * lo))

    def height(length: np.ndarray, on: np.ndarray) -> np.ndarray:  # the face's, or the sides' own run
        return np.minimum(np.maximum(length * aspect, on), 1.3 * length * aspect)

    def width(length: np.ndarray, on: np.ndarray) -> np.ndarray:  # the sides' own run: yaw narrows a face
        return np.minimum(np.maximum(on, 0.75 * length / aspect), length / aspect)

    def frontal(length: np.ndarray, on: np.ndarray) -> np.ndarray:  # the pair's runs cut short, no yaw
        return length / aspect

    qv, _ = _three_sides(vs, hs, 0.8 * lo, hi, height)
    qh, _ = _three_sides(hs[:, [1, 0, 3, 2]], vs[:, [1, 0, 3, 2]], lo, hi, width, frontal)
    # a quad of the transposed image, back: x and y swapped, then TL stays and TR and BL trade places
    quads = np.concatenate([qv, qh[:, :, ::-1][:, [0, 3, 2, 1]]])
    return (quads + 0.5) / scale - 0.5


def _px(v: np.ndarray, limit: int) -> np.ndarray:
    return np.clip(np.round(v), 0, limit).astype(int)


def _ring_means(integral: np.ndarray, quads_px: np.ndarray, *, scale: float,
                opening_frac: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The regions of :func:`box_ring_contrast` for each quad: the mean of the opening's central box
    (k x C, C the integral's channels), the means of the ring's four bands (4 x k x C, NaN where empty) and
    whether the central box is not empty (k)."""
    q = (np.asarray(quads_px, np.float64) + 0.5) * scale - 0.5   # k x 4 x 2, downscaled px
    ctr = q.mean(axis=1)
    side = np.hypot(*(q[:, [1, 2, 3, 0]] - q).transpose(2, 0, 1))  # k x 4: top, right, bottom, left
    fw, fh = 0.25 * (side[:, 0] + side[:, 2]), 0.25 * (side[:, 1] + side[:, 3])  # half sizes
    ow, oh = opening_frac[0] * fw, opening_frac[1] * fh
    h, w = integral.shape[0] - 1, integral.shape[1] - 1
    ii = integral.reshape(h + 1, w + 1, -1)

    def rect(x0: np.ndarray, x1: np.ndarray, y0: np.ndarray, y1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x1, y1 = np.maximum(x1, x0), np.maximum(y1, y0)
        tot = ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0]
        return tot.astype(np.float64), ((x1 - x0) * (y1 - y0)).astype(np.float64)[:, None]

    def edges(hw: np.ndarray, hh: np.ndarray) -> tuple[np.ndarray, ...]:  # x0, x1, y0, y1 of a centred box
        return (_px(ctr[:, 0] - hw, w), _px(ctr[:, 0] + hw + 1, w), _px(ctr[:, 1] - hh, h),
                _px(ctr[:, 1] + hh + 1, h))

    s_in, a_in = rect(*edges(0.7 * ow, 0.7 * oh))
    ix0, ix1, iy0, iy1 = edges(fw - 0.1 * (fw - ow), fh - 0.1 * (fh - oh))  # the ring's outside
    hx0, hx1, hy0, hy1 = edges(ow + 0.3 * (fw - ow), oh + 0.3 * (fh - oh))  # its hole
    bands = [rect(ix0, ix1, iy0, hy0), rect(ix0, ix1, hy1, iy1), rect(ix0, hx0, hy0, hy1),
             rect(hx1, ix1, hy0, hy1)]
    with np.errstate(divide="ignore", invalid="ignore"):
        means = np.array([np.where(a > 0, t / a, np.nan) for t, a in bands])
        inner = s_in / a_in
    return inner, means, a_in[:, 0] > 0


def box_ring_contrast(integral: np.ndarray, quads_px: np.ndarray, *, scale: float,
                      opening_frac: tuple[float, float]) -> np.ndarray:
    """A cheap, axis-aligned stand-in for :func:`~companion.vision.face.face_ring_contrast` on many face
    quads at once: how much darker the box of the opening's central 0.7 is than the ring of face between
    1.3 x the opening and 0.9 of the way to the face's edges, each box centred on the quad's centre with
    its mean width and height; four look-ups each in ``integral`` (``cv2.integral`` of the downscaled
    frame).  ``opening_frac``: the opening's width and height over the face's."""
    if len(quads_px) == 0:
        return np.zeros(0)
    inner, means, ok = _ring_means(integral, quads_px, scale=scale, opening_frac=opening_frac)
    inner, means = inner[:, 0], means[:, :, 0]
    # the ring's four bands (above, below, left and right of the opening): each must be face, lighter
    # than the middle, and of about one shade (patches of a textured wall are not)
    with np.errstate(invalid="ignore"):
        least = means.min(axis=0) - inner
        spread = means.max(axis=0) - means.min(axis=0)
    least = np.where(spread <= np.maximum(least, 0.0) + _SPREAD_PX, least, 0.0)
    return np.where(ok & np.isfinite(least), least, 0.0)


def box_ring_colour_step(integral: np.ndarray, quads_px: np.ndarray, *, scale: float,
                         opening_frac: tuple[float, float]) -> np.ndarray:
    """:func:`box_ring_contrast` in colour (``integral`` of the downscaled BGR frame): the length of the
    colour step from the ring's mean to the middle's, where the ring's four bands are of about one colour
    (each within half the step plus a few levels of their mean); 0 elsewhere.  For an opening lit about
    as the face, of another colour, whose middle is not darker."""
    if len(quads_px) == 0:
        return np.zeros(0)
    inner, means, ok = _ring_means(integral, quads_px, scale=scale, opening_frac=opening_frac)
    with np.errstate(invalid="ignore"):
        ring = means.mean(axis=0)                                    # k x 3
        step = np.linalg.norm(ring - inner, axis=1)
        spread = np.linalg.norm(means - ring[None], axis=2).max(axis=0)
    step = np.where(spread <= 0.5 * step + _SPREAD_PX, step, 0.0)
    return np.where(ok & np.isfinite(step), step, 0.0)


def best_line_faces(outlines: list[np.ndarray], small: np.ndarray, camera: CameraModel, box: Box, window: Window,
                    *, scale: float, ranges_m: tuple[float, float], min_contrast: float,
                    known: list[np.ndarray] = (), limit: int = LINE_FACES, small_bgr: np.ndarray | None = None,
                    min_colour: float | None = None) -> list[np.ndarray]:
    """The ``limit`` face quads (full-resolution px) of :func:`face_quads_from_lines` on the traced
    ``outlines`` of ``small`` (the frame downscaled by ``scale``) whose :func:`box_ring_contrast` is the
    highest and at least ``min_contrast``, for a box face between ``ranges_m`` (min, max) away; none
    within 4 px of another or of a ``known`` one.  When none passes and ``small_bgr`` (the frame in
    colour, downscaled alike) is given: up to ``_COLOUR_FACES`` whose :func:`box_ring_colour_step` is the
    highest and at least ``min_colour``."""
    side_lo = camera.fx * box.width_m / ranges_m[1] * scale
    side_hi = min(camera.height * scale, camera.fy * box.height_m / ranges_m[0] * scale)
    aspect = camera.fy * box.height_m / (camera.fx * box.width_m)
    quads = face_quads_from_lines(outlines, scale=scale, side_px=(side_lo, side_hi), aspect=aspect)
    if len(quads) == 0:
        return []
    frac = (window.width_m / box.width_m, window.height_m / box.height_m)
    contrast = box_ring_contrast(cv2.integral(small), quads, scale=scale, opening_frac=frac)
    out: list[np.ndarray] = []
    for k in np.argsort(-contrast, kind="stable").tolist():
        if contrast[k] < min_contrast or len(out) >= limit:
            break
        if not any(np.abs(quads[k] - o).max() < 4.0 for o in [*out, *known]):
            out.append(quads[k])
    if small_bgr is None or min_colour is None or out:
        return out
    # none darker in the middle: those whose middle differs from one colour of face around it
    step = box_ring_colour_step(cv2.integral(small_bgr), quads, scale=scale, opening_frac=frac)
    for k in np.argsort(-step, kind="stable").tolist():
        if step[k] < min_colour or len(out) >= _COLOUR_FACES:
            break
        if not any(np.abs(quads[k] - o).max() < 4.0 for o in [*out, *known]):
            out.append(quads[k])
    return out
