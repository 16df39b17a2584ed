"""Part 2's matches guided by a prediction of the opening (:class:`~companion.vision.track.OpeningPrior`).

After ENTER and the half turn the vehicle's motion predicts where the exit is to a few centimetres and
degrees, so where each reference feature should appear in the frame is known to tens of pixels.
:func:`guided_matches` matches each frame feature only among the reference features predicted near it
(nearest within the gate, ratio test against the nearest other feature in a wider one), so a plain
wall's few, ambiguous descriptors need only beat their neighbours, not the whole wall; the matches of
the plain ratio test over the whole reference are kept as well.  Pure functions of their arguments.
"""

from __future__ import annotations

import cv2
import numpy as np

from companion.config import CameraModel, Window
from companion.vision import quad as Q
from companion.vision.track import OpeningPrior


def predicted_homography(prior: OpeningPrior, reference_corners_px: np.ndarray, camera: CameraModel, window: Window,
                         sigmas: float = 2.5, max_px: float = 120.0) -> tuple[np.ndarray, float] | None:
    """The reference -> frame homography the prior predicts and the gate radius (px) around it: ``sigmas``
    times the prior's 1-sigma in pixels at its range, at most ``max_px``; None when it projects nowhere."""
    pc = prior.corners_px(camera, window)
    if not np.all(np.isfinite(pc)):
        return None
    h = Q.plane_homography(pc, window) @ np.linalg.inv(Q.plane_homography(reference_corners_px, window))
    return h, min(max_px, sigmas * prior.sigma_px(camera))


def ratio_in_gate(dd: np.ndarray, gate: np.ndarray, rivals: np.ndarray, same_place: np.ndarray,
                  ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Per row of squared descriptor distances ``dd`` (frame x reference), the nearest column within
    ``gate`` when it passes the ratio test against the nearest other column within ``rivals``; columns
    ``same_place`` as the nearest (SIFT's duplicates of other orientations) are no rivals, and no rival
    means no match.  One column matched by several rows keeps the closest.  (rows, cols)."""
    d = np.where(gate, dd, np.inf)
    j = np.argmin(d, axis=1)
    best = d[np.arange(len(d)), j]
    second = np.where(rivals & ~same_place[j], dd, np.inf).min(axis=1)
    ok = np.isfinite(best) & np.isfinite(second) & (best < ratio * ratio * second)
    rows = np.nonzero(ok)[0]
    order = rows[np.argsort(best[rows], kind="stable")]
    _, first = np.unique(j[order], return_index=True)
    rows = np.sort(order[first])
    return rows, j[rows]


def guided_matches(desc: np.ndarray, pts: np.ndarray, ref_points: np.ndarray, ref_desc: np.ndarray,
                   ref_sq: np.ndarray, same_place: np.ndarray, h: np.ndarray, radius: float, ratio: float = 0.8,
                   refine_px: float = 15.0):
    """Frame features (``desc`` N x 128 float32 at ``pts`` N x 2 full-res px) matched to the reference's
    (``ref_desc`` M x 128, squared norms ``ref_sq``, at ``ref_points``) with the prediction ``h``
    (reference -> frame) and its gate ``radius``: first within the gate; then, when three or more of
    those agree on a common shift (within ``refine_px / 2``; the odometry's error is mostly a shift of the
    whole view), within ``refine_px`` of the shifted prediction, rivals still sought in the whole gate;
    with the plain ratio test's matches over the whole reference, which no wrong prediction can bias.

    Returns (reference points, frame points) of all matches, and the plain ratio test's alone as a pair."""
    pred = cv2.perspectiveTransform(ref_points.reshape(-1, 1, 2), h).reshape(-1, 2)
    dd = np.einsum("ij,ij->i", desc, desc)[:, None] + ref_sq[None, :] - 2.0 * desc @ ref_desc.T
    sep = pts[:, None, :] - pred[None, :, :]
    wide = np.einsum("ijk,ijk->ij", sep, sep) <= radius * radius
    i, j = ratio_in_gate(dd, wide, wide, same_place, ratio)
    if len(i) >= 3 and refine_px > 0:
        offs = pts[i] - pred[j]
        near = np.hypot(*(offs[:, None, :] - offs[None, :, :]).transpose(2, 0, 1)) <= 0.5 * refine_px
        votes = near.sum(axis=1)
        k = int(np.argmax(votes))
        if votes[k] >= 3:
            sep2 = sep - offs[near[k]].mean(axis=0)[None, None, :]
            d2 = np.einsum("ijk,ijk->ij", sep2, sep2)
            i, j = ratio_in_gate(dd, d2 <= refine_px * refine_px, d2 <= radius * radius, same_place, ratio)
    everywhere = np.ones_like(wide)
    i0, j0 = ratio_in_gate(dd, everywhere, everywhere, same_place, ratio)
    extra = ~np.isin(i, i0) & ~np.isin(j, j0)
    i, j = np.concatenate([i0, i[extra]]), np.concatenate([j0, j[extra]])
    return ref_points[j], pts[i], (ref_points[j0], pts[i0])
