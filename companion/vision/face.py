"""Edge evidence along predicted lines: is a detected quad a hole in a box face, is a projected exit real?

:func:`side_support` samples intensity profiles across each side of a predicted quad (each averaged over
three parallel lines, so sensor noise and JPEG blocks average out) and asks whether an edge runs along
it: the mean profile's strongest gradient (of either polarity, or the one asked for), within ``band`` of
the predicted line, shared by most of the individual profiles.  Texture has gradients too, but they
neither add up in the mean profile nor agree from profile to profile.

:func:`face_evidence`: a dark print, a screen or a shelf of the entrance's aspect on a room wall cannot
be told from the opening by its own outline.  The opening, though, is cut into the box's front face
(``Box.width_m`` x ``Box.height_m``, the entrance centred on it), and that face ends in edges: folds
toward the box's sides, top and bottom, or its silhouette against the room.  From the opening's four
corners the plane homography puts those edges in the image; the face is confirmed where they are found,
in colour (the step across each side, projected on its own colour direction: a tan face on a grey-blue
wall has the wall's grey level; for an opening predicted from the face's own outline, failing that, each
half of the side on its own, for what lies beyond a side may change along it) and within 2 % of the
face's size of the predicted line (refined corners put it there to a pixel or two; a look-alike framed by
a panel of about the face's size rarely lines up).  A side's edge counts only where the face and what
lies beyond it differ (``min_step``, the detector's 5 grey levels): the grain of a wall or the outline of
clutter gives an edge within the band by chance, with the same surface on both sides of it.  A face about
the wall's own shade may fall short of that on a side or two; its whole outline's edges confirm it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from companion.config import Box, Window
from companion.vision import quad as Q


@dataclass(frozen=True)
class FaceEvidence:
    """Sides of the face in view (top, right, bottom, left), of those the ones found (an edge where the face
    puts it and a step between the face and what lies beyond), and the ones whose edge alone was found."""

    visible: int
    supported: int
    per_side: tuple[float, ...] = ()
    edges: int = 0

    def ok(self, min_supported: int = 2, edges: bool = False) -> bool:
        """The face is confirmed by all sides in view but one, and by at least ``min_supported`` (or by
        every side in view when fewer are), or by its whole outline's edges (a face about the shade of the
        wall behind it steps by less than the region test asks on a side or two, but its four edges are
        there).  With ``edges`` (the entrance is expected there) every side whose edge was found counts,
        whatever its step.  Nothing is decided when no side is in view."""
        if self.visible == 0:
            return True
        found = self.edges if edges else self.supported
        return found >= max(min(min_supported, self.visible), self.visible - 1) or self.edges == self.visible


class SideSupport(NamedTuple):
    """One side of :func:`side_support`: the fraction of its profiles that agree on the edge, whether it is
    supported (the edge and the step), and whether its edge alone was found."""

    agree: float
    supported: bool
    edge: bool


_SAMPLES = 14
_CHUNKS = 2
_T = np.linspace(0.12, 0.88, _SAMPLES)
_ALONG = np.array([-1.0, 0.0, 1.0])


def side_support(grayf: np.ndarray, quad: np.ndarray, *, band: float, min_grad: float = 3.0,
                 agree_px: float = 1.5, min_agree: float = 0.6, polarity: int = 0, min_visible: float = 1.0,
                 sides: tuple[int, ...] = (0, 1, 2, 3), halves: bool = False,
                 min_step: float = 0.0) -> list[SideSupport | None]:
    """Per side of ``quad`` (4 x 2, clockwise; side i runs from corner i to i+1): ``None`` when fewer than
    ``min_visible`` of its profiles lie inside the image, else its :class:`SideSupport`.

    ``polarity``: 0 either; +1 the inside of the quad brighter than the outside; -1 darker.  ``halves``
    (colour only): a side not supported on its own colour step gets a second chance, each half of it on
    its own step.  ``min_step``: a supported side must also separate two regions, the mean of its profiles
    beyond the line differing from the mean within by at least this many grey levels (colour: the norm of
    the step; with ``halves``, each half's): an edge of texture or clutter has a gradient at the line but
    the same surface on both sides of it.
    """
    h, w = grayf.shape[:2]
    r = int(np.ceil(band)) + 2
    offs = np.arange(-r, r + 1, dtype=np.float64)
    out: list[SideSupport | None] = [None] * 4
    q4, d, ln, n = Q.side_frames(quad)  # n outward for a clockwise quad (v down)
    p = q4[:, None, :] + (_T[None, :, None] * ln[:, None, None]) * d[:, None, :]  # 4 x S x 2
    lo_ok = np.array([1.0, 1.0])
    hi_ok = np.array([w - 2.0, h - 2.0])
    inside = np.ones((4, _SAMPLES), bool)
    for e in (p + r * n[:, None, :], p - r * n[:, None, :]):
        inside &= ((e >= lo_ok) & (e <= hi_ok)).all(axis=2)
    cnt = inside.sum(axis=1)
    sel = [i for i in sides if ln[i] >= 12 and cnt[i] >= max(4.0, min_visible * _SAMPLES)]
    if not sel:
        return out
    idx = np.array(sel)
    k = len(sel)
    # k sides x 3 parallel lines x S profiles x O offsets: one remap
    pk, dk, nk = p[idx], d[idx], n[idx]
    maps = [(pk[:, None, :, None, j] + _ALONG[None, :, None, None] * dk[:, None, None, None, j]
             + offs[None, None, None, :] * nk[:, None, None, None, j]).reshape(-1, offs.size).astype(np.float32)
            for j in (0, 1)]  # separate, contiguous x and y maps (a strided view costs remap a copy)
    prof = cv2.remap(grayf, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    ins = inside[idx]
    cs = cnt[idx].astype(np.float64)
    if prof.ndim == 3:  # colour: each side's profiles projected on the colour step across it
        prof = prof.reshape(k, 3, _SAMPLES, offs.size, prof.shape[2]).sum(axis=1, dtype=np.float32) * (1.0 / 3.0)
        # the mean beyond the line minus the mean within, summed along the side first (a mean over two
        # strided axes of so small an array cost three times as much)
        along = prof.sum(axis=1)  # sides x O x C
        step = along[:, r + 1:].sum(axis=1) / (_SAMPLES * r) - along[:, :r].sum(axis=1) / (_SAMPLES * r)
        size = np.sqrt((step * step).sum(axis=1))  # np.linalg.norm's own sum, without its overhead
        step /= size[:, None] + 1e-6
        frac, edge = _agreement(np.einsum("ksoc,kc->kso", prof, step.astype(np.float32)), ins, cs, offs, band,
                                min_grad, agree_px, min_agree, polarity)
        ok = edge & (size >= min_step)
        if halves and not ok.all():
            # a second chance, each half of a side on its own step: what lies beyond a side may change
            # along it (a dark print behind one end of the face's top, the light wall behind the other),
            # and one step for the whole side cancels the two
            half = (prof[:, :, r + 1:].reshape(k, _CHUNKS, -1, prof.shape[3]).mean(axis=2)
                    - prof[:, :, :r].reshape(k, _CHUNKS, -1, prof.shape[3]).mean(axis=2))  # sides x 2 x C
            hsize = np.linalg.norm(half, axis=2)
            half /= hsize[:, :, None] + 1e-6
            half = np.repeat(half, _SAMPLES // _CHUNKS, axis=1)  # sides x S x C
            frac2, edge2 = _agreement(np.einsum("ksoc,ksc->kso", prof, half.astype(np.float32)), ins, cs, offs,
                                      band, min_grad, agree_px, min_agree, polarity)
            ok2 = edge2 & (hsize.min(axis=1) >= min_step)
            frac, ok, edge = np.where(ok2 & ~ok, frac2, frac), ok | ok2, edge | edge2
    else:
        prof = prof.reshape(k, 3, _SAMPLES, offs.size).sum(axis=1) * (1.0 / 3.0)
        frac, edge = _agreement(prof, ins, cs, offs, band, min_grad, agree_px, min_agree, polarity)
        ok = edge if min_step <= 0 else edge & (
            np.abs(prof[:, :, r + 1:].mean(axis=(1, 2)) - prof[:, :, :r].mean(axis=(1, 2))) >= min_step)
    for j, i in enumerate(sel):
        out[i] = SideSupport(float(frac[j]), bool(ok[j]), bool(edge[j]))
    return out


def _agreement(prof: np.ndarray, ins: np.ndarray, cs: np.ndarray, offs: np.ndarray, band: float, min_grad: float,
               agree_px: float, min_agree: float, polarity: int) -> tuple[np.ndarray, np.ndarray]:
    """Per side of :func:`side_support`, from its profiles (sides x S x offsets, grey or projected): the
    fraction of in-view profiles that agree on the mean profile's edge, and whether the side is supported."""
    k = prof.shape[0]
    gs = (prof[:, :, 2:] - prof[:, :, :-2]) * 0.5            # signed gradient along the outward normal
    gm = (gs * ins[:, :, None]).sum(axis=1) / cs[:, None]    # of the mean profile: an edge adds up
    kk = np.argmax(-polarity * gm if polarity else np.abs(gm), axis=1)
    rows = np.arange(k)
    peak = gm[rows, kk]
    a, m = int(agree_px), gm.shape[1]
    # each profile's strongest gradient of the peak's sign within ``a`` of the peak's offset (a slice per
    # side: a gathered window cost four times as much)
    near = np.zeros((k, gs.shape[1]), gs.dtype)
    for j, (c, pk) in enumerate(zip(kk.tolist(), peak.tolist())):
        win = gs[j, :, max(0, c - a):min(m, c + a + 1)]
        if pk > 0:
            near[j] = win.max(axis=1)
        elif pk < 0:
            near[j] = -win.min(axis=1)
    thr = np.maximum(0.4 * np.abs(peak), 0.5 * min_grad)
    frac = ((near >= thr[:, None]) & ins).sum(axis=1) / cs
    ok = (np.abs(peak) >= min_grad) & (frac >= min_agree) & (np.abs(offs[1:-1][kk]) <= band)
    if polarity:
        ok &= peak * -polarity > 0
    return frac, ok


def face_evidence(image: np.ndarray, corners: np.ndarray, window: Window, box: Box, *,
                  band_frac: float = 0.02, min_grad: float = 3.0, agree_px: float = 1.5,
                  min_agree: float = 0.6, min_visible: float = 0.5, halves: bool = False,
                  min_step: float = 0.0) -> FaceEvidence:
    """Look for the box face's outline around the opening ``corners`` (TL, TR, BR, BL) in ``image`` (the
    BGR frame, or a float grey one).  In colour each side's edge is looked for along the colour step
    across it (a tan face on a grey-blue wall has the wall's grey level); it must lie within
    ``band_frac`` of the face's diagonal (at least 3 px) of where the opening's corners put it.  A side
    counts as in view when ``min_visible`` of it is (a side cut by the image border is evidence too), and as
    supported when the face and what lies beyond it also differ by ``min_step`` grey levels
    (:func:`side_support`; ``edges`` counts the sides whose edge alone was found)."""
    grayf = image
    hgr = Q.plane_homography(corners, window)
    pf = cv2.perspectiveTransform(box.face_corners_m().reshape(-1, 1, 2), hgr).reshape(4, 2)
    if not np.all(np.isfinite(pf)) or not Q.is_convex_clockwise(pf):
        return FaceEvidence(0, 0)
    band = max(3.0, band_frac * float(np.hypot(*(pf[2] - pf[0]))))
    res = side_support(grayf, pf, band=band, min_grad=min_grad, agree_px=agree_px, min_agree=min_agree,
                       min_visible=min_visible, halves=halves, min_step=min_step)
    seen = [x for x in res if x is not None]
    return FaceEvidence(len(seen), sum(x.supported for x in seen), tuple(x.agree for x in seen),
                        sum(x.edge for x in seen))


def face_ring_contrast(small: np.ndarray, face_quad_px: np.ndarray, window: Window, box: Box, *,
                       scale: float) -> float:
    """How much darker the middle of the opening is than the face around it, in grey levels of ``small``
    (the frame downscaled by ``scale``), for a box face whose outline is ``face_quad_px`` (TL, TR, BR, BL,
    full-resolution px): the face plane's homography puts the opening's central half (0.7 of its width
    and height) and the ring of face between 1.3 x the opening and 0.9 of the way to the face's edges.

    A cheap region test (two filled polygons and two masked means) that goes before any edge search on a
    face-first prediction: a panel, frame or print of the face's shape on a wall has no darker middle."""
    return float(face_ring_step(small, face_quad_px, window, box, scale=scale)[0])


def face_ring_step(small: np.ndarray, face_quad_px: np.ndarray, window: Window, box: Box, *,
                   scale: float) -> np.ndarray:
    """The face ring's mean minus the opening's middle mean (the regions of :func:`face_ring_contrast`),
    per channel of ``small`` (grey: one value; BGR: three, whose direction is the colour step from the
    face to what is seen through the opening); zeros when the face is too small to tell."""
    ch = 1 if small.ndim == 2 else small.shape[2]
    fw, fh = box.width_m / 2.0, box.height_m / 2.0
    ww, wh = window.width_m / 2.0, window.height_m / 2.0
    hgr = cv2.getPerspectiveTransform(box.face_corners_m().astype(np.float32),
                                      np.asarray(face_quad_px, np.float32).reshape(4, 2))
    off = 0.5 * scale - 0.5
    to_small = np.array([[scale, 0.0, off], [0.0, scale, off], [0.0, 0.0, 1.0]]) @ hgr

    def poly(half_w: float, half_h: float) -> np.ndarray:
        pts = np.array([[-half_w, -half_h], [half_w, -half_h], [half_w, half_h], [-half_w, half_h]])
        return np.round(cv2.perspectiveTransform(pts.reshape(-1, 1, 2), to_small)).astype(np.int32).reshape(4, 2)

    outer = poly(fw - 0.1 * (fw - ww), fh - 0.1 * (fh - wh))
    x0, y0 = np.maximum(outer.min(axis=0), 0)
    x1, y1 = np.minimum(outer.max(axis=0) + 1, (small.shape[1], small.shape[0]))
    if x1 - x0 < 2 or y1 - y0 < 2:
        return np.zeros(ch)
    roi, o = small[y0:y1, x0:x1], np.array([x0, y0], np.int32)  # the face's bounding box only
    inner = np.zeros(roi.shape[:2], np.uint8)
    cv2.fillConvexPoly(inner, poly(0.7 * ww, 0.7 * wh) - o, 1)
    ring = np.zeros_like(inner)
    cv2.fillConvexPoly(ring, outer - o, 1)
    cv2.fillConvexPoly(ring, poly(ww + 0.3 * (fw - ww), wh + 0.3 * (fh - wh)) - o, 0)
    if not inner.any() or not ring.any():
        return np.zeros(ch)
    return np.subtract(cv2.mean(roi, ring), cv2.mean(roi, inner))[:ch]


def colour_projection(bgr: np.ndarray, small_bgr: np.ndarray, face_quad_px: np.ndarray, window: Window,
                      box: Box, *, scale: float, min_step: float, step_to: float) -> np.ndarray | None:
    """The frame ``bgr`` projected on the colour step from the face ring to the opening's middle
    (:func:`face_ring_step` on ``small_bgr``, the frame downscaled by ``scale``), scaled so that the
    step is at least ``step_to`` grey levels with the opening the darker, and blurred 7 x 7 (float32,
    the frame's size, projected only within ``_PROJECTED_MARGIN_PX`` of the face's bounding box);
    None when the step is shorter than ``min_step``.

    An opening lit about as the face but of another colour (a tan face, a grey-green inside) has no grey
    contrast, yet a colour step of 5-10 levels; under sensor noise of 4-6 levels only the averaged,
    scaled-up projection shows its edges to a per-profile edge search."""
    step = face_ring_step(small_bgr, face_quad_px, window, box, scale=scale)
    size = float(np.linalg.norm(step))
    if size < min_step:
        return None
    u = (max(1.0, step_to / size) * step / size).astype(np.float32).reshape(1, 3)
    # only around the face (its bounding box and ``_PROJECTED_MARGIN_PX``; zeros elsewhere): the refinement
    # reads nothing farther, and the whole frame cost 1.2 ms.  Blurred on 3 px more, so that the part kept
    # is what the whole frame's blur gives
    h, w = bgr.shape[:2]
    fq = np.asarray(face_quad_px, np.float64).reshape(4, 2)
    lo = np.floor(fq.min(axis=0)).astype(int) - _PROJECTED_MARGIN_PX
    hi = np.ceil(fq.max(axis=0)).astype(int) + _PROJECTED_MARGIN_PX + 1
    x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
    x1, y1 = min(w, int(hi[0])), min(h, int(hi[1]))
    out = np.zeros((h, w), np.float32)
    if x1 - x0 < 1 or y1 - y0 < 1:
        return out
    bx0, by0, bx1, by1 = max(0, x0 - 3), max(0, y0 - 3), min(w, x1 + 3), min(h, y1 + 3)
    proj = cv2.GaussianBlur(cv2.transform(bgr[by0:by1, bx0:bx1].astype(np.float32), u), (7, 7), 0)
    out[y0:y1, x0:x1] = proj[y0 - by0:y1 - by0, x0 - bx0:x1 - bx0]
    return out


#: How far beyond the face's bounding box (px) :func:`colour_projection` projects the frame: more than the
#: face-first fit and refinement reach past the opening (its shift and scale, 7 % each, and the profiles'
#: radius), which the face's margin round the opening (13.5 cm a side) already exceeds.
_PROJECTED_MARGIN_PX = 16
