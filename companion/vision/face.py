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
wall has the wall's grey level) and within 2 % of the face's size of the predicted line (refined corners
put it there to a pixel or two; a look-alike framed by a panel of about the face's size rarely lines up).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from companion.config import Box, Window
from companion.vision import quad as Q


@dataclass(frozen=True)
class FaceEvidence:
    """Sides of the face in view (top, right, bottom, left) and of those, the ones whose edge was found."""

    visible: int
    supported: int
    per_side: tuple[float, ...] = ()

    def ok(self, min_supported: int = 3) -> bool:
        """The face is confirmed by every side in view, or by at least ``min_supported`` of them; nothing
        is decided when no side is in view."""
        if self.visible == 0:
            return True
        return self.supported >= min(min_supported, self.visible)


_SAMPLES = 14
_T = np.linspace(0.12, 0.88, _SAMPLES)


def side_support(grayf: np.ndarray, quad: np.ndarray, *, band: float, min_grad: float = 3.0,
                 agree_px: float = 1.5, min_agree: float = 0.6, polarity: int = 0, min_visible: float = 1.0,
                 sides: tuple[int, ...] = (0, 1, 2, 3)) -> list[tuple[float, bool] | None]:
    """Per side of ``quad`` (4 x 2, clockwise; side i runs from corner i to i+1): ``None`` when fewer than
    ``min_visible`` of its profiles lie inside the image, else (agreeing fraction, supported).

    ``polarity``: 0 either; +1 the inside of the quad brighter than the outside; -1 darker.
    """
    h, w = grayf.shape[:2]
    r = int(np.ceil(band)) + 2
    offs = np.arange(-r, r + 1, dtype=np.float64)
    out: list[tuple[float, bool] | None] = [None] * 4
    todo = []
    for i in sides:
        a, b = quad[i], quad[(i + 1) % 4]
        d = b - a
        ln = float(np.hypot(*d))
        if ln < 12:
            continue
        d = d / ln
        n = np.array([d[1], -d[0]])  # outward for a clockwise quad (v down)
        p = a[None, :] + (_T * ln)[:, None] * d[None, :]
        inside = np.ones(_SAMPLES, bool)
        for e in (p + r * n, p - r * n):
            inside &= (e[:, 0] >= 1) & (e[:, 0] <= w - 2) & (e[:, 1] >= 1) & (e[:, 1] <= h - 2)
        if inside.mean() < min_visible or inside.sum() < 4:
            continue
        todo.append((i, p, d, n, inside))
    if not todo:
        return out
    mx, my = [], []
    for _i, p, d, n, _in in todo:
        for along in (-1.0, 0.0, 1.0):
            q = p + along * d[None, :]
            mx.append(q[:, 0, None] + offs[None, :] * n[0])
            my.append(q[:, 1, None] + offs[None, :] * n[1])
    prof = cv2.remap(grayf, np.concatenate(mx).astype(np.float32), np.concatenate(my).astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if prof.ndim == 3:  # colour: each side's profiles projected on the colour step across it
        prof = prof.reshape(len(todo), 3, _SAMPLES, offs.size, prof.shape[2]).astype(np.float32).mean(axis=1)
        step = prof[:, :, offs > 0].mean(axis=(1, 2)) - prof[:, :, offs < 0].mean(axis=(1, 2))  # sides x C
        step /= np.linalg.norm(step, axis=1, keepdims=True) + 1e-6
        prof = np.einsum("skoc,sc->sko", prof, step)
    else:
        prof = prof.reshape(len(todo), 3, _SAMPLES, offs.size).mean(axis=1)
    gs = (prof[:, :, 2:] - prof[:, :, :-2]) * 0.5            # signed gradient along the outward normal
    for s, (i, _p, _d, _n, inside) in enumerate(todo):
        g = gs[s][inside]
        gm = g.mean(axis=0)                                   # of the mean profile: an edge adds up
        if polarity:
            k = int(np.argmax(-polarity * gm))               # inside brighter: the profile falls outward
        else:
            k = int(np.argmax(np.abs(gm)))
        peak = float(gm[k])
        lo, hi = max(0, k - int(agree_px)), min(gm.size, k + int(agree_px) + 1)
        near = (g[:, lo:hi] * np.sign(peak)).max(axis=1)
        frac = float((near >= max(0.4 * abs(peak), 0.5 * min_grad)).mean())
        ok = abs(peak) >= min_grad and frac >= min_agree and abs(offs[1:-1][k]) <= band
        if polarity and peak * -polarity <= 0:
            ok = False
        out[i] = (frac, bool(ok))
    return out


def face_evidence(image: np.ndarray, corners: np.ndarray, window: Window, box: Box, *,
                  band_frac: float = 0.02, min_grad: float = 3.0, agree_px: float = 1.5,
                  min_agree: float = 0.6) -> FaceEvidence:
    """Look for the box face's outline around the opening ``corners`` (TL, TR, BR, BL) in ``image`` (the
    BGR frame, or a float grey one).  In colour each side's edge is looked for along the colour step
    across it (a tan face on a grey-blue wall has the wall's grey level); it must lie within
    ``band_frac`` of the face's diagonal (at least 3 px) of where the opening's corners put it."""
    grayf = image
    hgr = Q.plane_homography(corners, window)
    fw, fh = box.width_m / 2, box.height_m / 2
    face = np.array([[-fw, -fh], [fw, -fh], [fw, fh], [-fw, fh]], np.float64)
    pf = cv2.perspectiveTransform(face.reshape(-1, 1, 2), hgr).reshape(4, 2)
    if not np.all(np.isfinite(pf)) or not Q.is_convex_clockwise(pf):
        return FaceEvidence(0, 0)
    band = max(3.0, band_frac * float(np.hypot(*(pf[2] - pf[0]))))
    res = side_support(grayf, pf, band=band, min_grad=min_grad, agree_px=agree_px, min_agree=min_agree)
    seen = [x for x in res if x is not None]
    return FaceEvidence(len(seen), sum(ok for _f, ok in seen), tuple(f for f, _ok in seen))
