"""The shift-and-scale fit of a predicted opening onto its edges (companion.vision.refine.fit_shift_scale)."""

from __future__ import annotations

import cv2
import numpy as np

from companion.vision.refine import fit_shift_scale


def _scene(contrast: float, noise: float, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A 480 x 360 grey frame: a slightly perspective dark quad ``contrast`` levels under its surround,
    Gaussian noise of sigma ``noise``; returns (float image, true corners TL, TR, BR, BL)."""
    truth = np.array([[180.0, 140.0], [300.0, 146.0], [300.0, 214.0], [180.0, 220.0]])
    ss = 8  # drawn 8x finer and area-averaged down: exact sub-pixel edges (pixel centres at integers)
    big = np.full((360 * ss, 480 * ss), 140.0, np.float32)
    cv2.fillConvexPoly(big, np.round((truth + 0.5) * ss - 0.5).astype(np.int32), 140.0 - contrast)
    img = cv2.GaussianBlur(cv2.resize(big, (480, 360), interpolation=cv2.INTER_AREA), (5, 5), 1.0)
    img += np.random.default_rng(seed).normal(0.0, noise, img.shape).astype(np.float32)
    return img, truth


def test_fit_recovers_shift_and_scale_of_faint_opening():
    """6 grey levels of edge under sigma-3 noise: a prediction 5 px left, 3 px low and 5 % too big (8 px
    off at a corner) comes back to within 1.5 px of every true corner, inside the narrow refinement's
    reach (2 px)."""
    img, truth = _scene(6.0, 3.0)
    ctr = truth.mean(axis=0)
    pred = ctr + 1.05 * (truth - ctr) + np.array([-5.0, 3.0])
    assert np.abs(pred - truth).max() >= 7.9
    fit = fit_shift_scale(img, pred, max_shift_px=8.0, max_scale=0.07)
    assert fit is not None
    moved, grad = fit
    assert np.abs(moved - truth).max() <= 1.5, moved - truth
    assert (grad > 1.0).all(), grad  # every side on an edge of the dark-inside polarity


def test_fit_keeps_to_its_bounds_and_polarity():
    """The fit never moves a prediction further than it is allowed; asked for the other polarity (inside
    brighter) on a dark opening, it finds no side with a positive gradient."""
    img, truth = _scene(30.0, 2.0)
    pred = truth + np.array([12.0, 0.0])
    moved, _ = fit_shift_scale(img, pred, max_shift_px=4.0, max_scale=0.03)
    ctr = pred.mean(axis=0)
    assert np.abs(moved.mean(axis=0) - ctr).max() <= 4.0 + 1e-9
    _, grad = fit_shift_scale(img, truth, max_shift_px=4.0, max_scale=0.03, polarity="bright")
    assert grad.min() < 1.0


def test_min_edge_refuses_a_plain_patch_before_searching_and_keeps_a_faint_opening():
    """``min_edge`` (the face-first gate, 2 grey levels per px there): the same 8-px-off prediction over
    the faint opening (6 levels, sigma 3) is fitted as without it; over a plain, noisy patch (no opening)
    and over an opening of 2 levels (1 level per px at most) it gives None."""
    img, truth = _scene(6.0, 3.0)
    ctr = truth.mean(axis=0)
    pred = ctr + 1.05 * (truth - ctr) + np.array([-5.0, 3.0])
    gated = fit_shift_scale(img, pred, max_shift_px=8.0, max_scale=0.07, min_edge=2.0)
    plain = fit_shift_scale(img, pred, max_shift_px=8.0, max_scale=0.07)
    assert gated is not None and np.allclose(gated[0], plain[0])
    for contrast in (0.0, 2.0):
        img, _ = _scene(contrast, 3.0)
        assert fit_shift_scale(img, pred, max_shift_px=8.0, max_scale=0.07, min_edge=2.0) is None
