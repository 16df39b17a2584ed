"""Is a detected quad a hole in a box face?  The face's own outline, where the box geometry puts it.

A dark print, a screen or a shelf of the entrance's aspect on a room wall cannot be told from the opening
by its own outline.  The opening, though, is cut into the box's front face (``Box.width_m`` x
``Box.height_m``, the entrance centred on it), and that face ends in edges: folds toward the box's sides,
top and bottom, or its silhouette against the room.  From the opening's four corners the plane
homography puts those edges in the image; :func:`face_evidence` looks for them there.

For each side of the face that lies inside the image, ``samples`` intensity profiles across the
predicted edge (each averaged over three parallel lines, so sensor noise and JPEG blocks average out) give
the position of the strongest gradient, of either polarity; the side is *supported* when most profiles
agree on one position (a straight edge parallel to the predicted one, within ``band`` of it), with a
gradient above ``min_grad``.  A print on a wall has wall texture there, whose gradient peaks scatter.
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

    def ok(self, min_supported: int = 2) -> bool:
        """The face is confirmed by at least ``min_supported`` sides (or by every side in view when
        fewer are), and nothing is decided when no side is in view."""
        if self.visible == 0:
            return True
        return self.supported >= min(min_supported, self.visible)


_SAMPLES = 14
_T = np.linspace(0.12, 0.88, _SAMPLES)


def face_evidence(grayf: np.ndarray, corners: np.ndarray, window: Window, box: Box, *,
                  band_frac: float = 0.06, min_grad: float = 3.0, agree_px: float = 1.5,
                  min_agree: float = 0.6) -> FaceEvidence:
    """Look for the box face's outline around the opening ``corners`` (TL, TR, BR, BL) in ``grayf``."""
    hgr = Q.plane_homography(corners, window)
    fw, fh = box.width_m / 2, box.height_m / 2
    face = np.array([[-fw, -fh], [fw, -fh], [fw, fh], [-fw, fh]], np.float64)
    pf = cv2.perspectiveTransform(face.reshape(-1, 1, 2), hgr).reshape(4, 2)
    if not np.all(np.isfinite(pf)) or not Q.is_convex_clockwise(pf):
        return FaceEvidence(0, 0)
    h, w = grayf.shape
    size = float(np.hypot(*(pf[2] - pf[0])))
    band = max(3.0, band_frac * size)
    r = int(np.ceil(band)) + 2
    offs = np.arange(-r, r + 1, dtype=np.float64)
    sides = []
    for i in range(4):
        a, b = pf[i], pf[(i + 1) % 4]
        d = b - a
        ln = float(np.hypot(*d))
        if ln < 12:
            sides.append(None)
            continue
        d /= ln
        n = np.array([d[1], -d[0]])
        p = a[None, :] + (_T * ln)[:, None] * d[None, :]
        # the whole band of every profile inside the image: else this side is not in view
        ends = np.concatenate([p + r * n, p - r * n])
        if (ends[:, 0] < 1).any() or (ends[:, 0] > w - 2).any() or (ends[:, 1] < 1).any() or (ends[:, 1] > h - 2).any():
            sides.append(None)
            continue
        sides.append((p, d, n))
    visible = [s for s in sides if s is not None]
    if not visible:
        return FaceEvidence(0, 0)
    mx, my = [], []
    for p, d, n in visible:
        for along in (-1.0, 0.0, 1.0):
            q = p + along * d[None, :]
            mx.append(q[:, 0, None] + offs[None, :] * n[0])
            my.append(q[:, 1, None] + offs[None, :] * n[1])
    prof = cv2.remap(grayf, np.concatenate(mx).astype(np.float32), np.concatenate(my).astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.reshape(len(visible), 3, _SAMPLES, offs.size).mean(axis=1)
    gs = (prof[:, :, 2:] - prof[:, :, :-2]) * 0.5            # signed gradient across the edge, per profile
    gm = gs.mean(axis=1)                                      # of the mean profile: an edge adds up, texture not
    per = []
    supported = 0
    for s in range(len(visible)):
        k = int(np.argmax(np.abs(gm[s])))
        peak = float(gm[s, k])
        lo, hi = max(0, k - int(agree_px)), min(gm.shape[1], k + int(agree_px) + 1)
        # each profile's own gradient of that sign near there: most must share the edge
        near = (gs[s, :, lo:hi] * np.sign(peak)).max(axis=1)
        frac = float((near >= max(0.4 * abs(peak), 0.5 * min_grad)).mean())
        per.append(frac)
        if abs(peak) >= min_grad and frac >= min_agree and abs(offs[1:-1][k]) <= band:
            supported += 1
    return FaceEvidence(len(visible), supported, tuple(per))
