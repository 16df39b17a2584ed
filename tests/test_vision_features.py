"""Part 2's fast features (DoG keypoints without the 2x upsampling, upright SIFT descriptors) and the spread
gate on a homography's inliers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from companion.config import PAPER_CAMERA, Window
from companion.errors import InvalidArgument
from companion.vision.features import DOG_SETTINGS, FeatureSettings, describe
from companion.vision.homography import HomographyLocator, projection_spread
from sitl import synthetic as S


@pytest.fixture(scope="module")
def textured():
    w = S.inside_world(500)
    return cv2.cvtColor(w.render(S.REFERENCE_POSE).image, cv2.COLOR_BGR2GRAY)


def test_keypoints_are_upright_spread_and_within_the_budget(textured):
    small = cv2.resize(textured, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    kps, desc = describe(small, FeatureSettings(nfeatures=60))
    assert 30 <= len(kps) <= 60 and desc.shape == (len(kps), 128)
    assert all(k.angle == 0.0 for k in kps)
    xy = np.array([k.pt for k in kps])
    # the grid budget: no quarter of the image holds more than half of them
    for qx in (0, 1):
        for qy in (0, 1):
            inq = ((xy[:, 0] >= qx * 120) & (xy[:, 0] < (qx + 1) * 120)
                   & (xy[:, 1] >= qy * 90) & (xy[:, 1] < (qy + 1) * 90))
            assert inq.sum() <= len(kps) // 2
    assert len(set((round(k.pt[0], 1), round(k.pt[1], 1)) for k in kps)) == len(kps)  # no duplicates


def test_mask_and_blank_image(textured):
    small = cv2.resize(textured, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    mask = np.zeros_like(small)
    mask[:, :120] = 255
    kps, _ = describe(small, DOG_SETTINGS, mask)
    assert kps and max(k.pt[0] for k in kps) < 121
    assert describe(np.full((180, 240), 128, np.uint8)) == ([], None)
    with pytest.raises(InvalidArgument):
        describe(small.astype(np.float32))
    with pytest.raises(InvalidArgument):
        FeatureSettings(n_octave_layers=0)


def test_shifted_image_matches_its_original_to_subpixel(textured):
    """The same wall shifted by (3.4, -2.2) px: the descriptors match and the keypoints moved with it."""
    m = np.float32([[1, 0, 3.4], [0, 1, -2.2]])
    moved = cv2.warpAffine(textured, m, (480, 360), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    k1, d1 = describe(textured, DOG_SETTINGS)
    k2, d2 = describe(moved, DOG_SETTINGS)
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d2, d1, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.75 * p[1].distance]
    assert len(good) >= 0.5 * len(k2)
    shift = np.array([np.subtract(k2[g.queryIdx].pt, k1[g.trainIdx].pt) for g in good])
    inl = np.hypot(*(shift - [3.4, -2.2]).T) < 1.0
    assert inl.mean() >= 0.9
    # sub-pixel and sub-scale refinement: 0.01 px median and 0.17 px RMS when written
    assert np.abs(np.median(shift[inl], axis=0) - [3.4, -2.2]).max() < 0.05
    assert np.sqrt(np.mean((shift[inl] - [3.4, -2.2]) ** 2, axis=0)).max() < 0.3


def test_the_dog_locator_finds_the_views_of_a_printed_wall():
    """The fast features in the locator, every frame on its own, on the locator test's worlds: every
    view found (full and partial), centres within 3.5 px, depths within 3 %."""
    errs, found, n = [], 0, 0
    for k in range(2):
        w = S.inside_world(500 + k)
        ref = w.render(S.REFERENCE_POSE)
        loc = HomographyLocator(ref.image, ref.corners_px, PAPER_CAMERA, Window(), track=False, features="dog")
        rng = np.random.default_rng(k)
        for i in range(8):
            sc = w.render(S.random_inside_pose(rng, partial=i % 2 == 1), S.Degrade.random(rng, 0.6), seed=i)
            o = loc.locate(sc.image)
            n += 1
            if o is None:
                continue
            found += 1
            errs.append(np.hypot(o.center_px[0] - sc.center_px[0], o.center_px[1] - sc.center_px[1]))
            assert abs(o.depth_m - sc.depth_m) <= 0.03 * sc.depth_m
            assert o.extra["center_sigma_px"] <= 5.0 and o.extra["depth_sigma"] <= 0.05
    assert found == n
    assert np.median(errs) < 0.6 and max(errs) < 3.5
    with pytest.raises(InvalidArgument):
        HomographyLocator(ref.image, ref.corners_px, features="orb")


def test_the_spread_of_bunched_inliers_says_the_centre_is_not_pinned():
    """The same true homography fitted to 12 points spread over the wall and to 12 bunched in one corner
    (both with 1 px noise): the projected centre's 1-sigma is small for the first, several times larger
    for the second."""
    rng = np.random.default_rng(3)
    h = np.array([[1.2, 0.05, 20.0], [-0.03, 1.15, 10.0], [2e-4, -1e-4, 1.0]])
    corners = np.array([[140.0, 130.0], [340.0, 130.0], [340.0, 245.0], [140.0, 245.0]])

    def fit(src):
        dst = cv2.perspectiveTransform(src.reshape(-1, 1, 2), h).reshape(-1, 2) + rng.normal(0, 1.0, src.shape)
        hh, _ = cv2.findHomography(src, dst, 0)
        return projection_spread(hh, src, dst, corners)

    spread = np.column_stack([rng.uniform(20, 460, 12), rng.uniform(20, 340, 12)])
    bunched = np.column_stack([rng.uniform(20, 90, 12), rng.uniform(20, 80, 12)])
    c_spread, d_spread = fit(spread)
    c_bunched, d_bunched = fit(bunched)
    assert c_spread < 1.5 and d_spread < 0.01
    assert c_bunched > 3 * c_spread and d_bunched > 3 * d_spread
