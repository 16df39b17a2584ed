"""Part 2 homography locator on synthetic views from inside the box (known ground truth)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from companion.config import PAPER_CAMERA, Window
from companion.errors import VisionInputError
from sitl import synthetic as S
from companion.vision.detector import WindowDetector
from companion.vision.homography import HomographyLocator, check_homography, plain_locate, projected_quad_ok

N_WORLDS = 4
VIEWS_PER_WORLD = 12  # half of them partial


def _err(obs, scene) -> float:
    return float(np.hypot(obs.center_px[0] - scene.center_px[0], obs.center_px[1] - scene.center_px[1]))


@pytest.fixture(scope="module")
def worlds():
    out = []
    for k in range(N_WORLDS):
        w = S.inside_world(500 + k)
        ref = w.render(S.REFERENCE_POSE)
        out.append((w, ref))
    return out


@pytest.fixture(scope="module")
def views(worlds):
    """(scene, observation) for random full and partial views, every frame on its own (no tracking)."""
    res = []
    for k, (w, ref) in enumerate(worlds):
        loc = HomographyLocator(ref.image, ref.corners_px, PAPER_CAMERA, Window(), track=False)
        rng = np.random.default_rng(k)
        for i in range(VIEWS_PER_WORLD):
            sc = w.render(S.random_inside_pose(rng, partial=i % 2 == 1), S.Degrade.random(rng, 0.6), seed=i)
            res.append((sc, loc.locate(sc.image)))
    return res


def test_views_include_partial_ones(views):
    partial = [sc for sc, _ in views if not sc.fully_visible]
    assert len(partial) >= len(views) // 3


def test_full_views(views):
    full = [(sc, o) for sc, o in views if sc.fully_visible]
    assert all(o is not None for _, o in full)
    errs = np.array([_err(o, sc) for sc, o in full])
    assert np.median(errs) < 0.5 and errs.max() < 2.0
    assert not any(o.partial for _, o in full)
    assert all(o.source == "homography" and o.inliers >= 10 for _, o in full)


def test_partial_views(views):
    part = [(sc, o) for sc, o in views if not sc.fully_visible]
    found = [(sc, o) for sc, o in part if o is not None]
    assert len(found) >= 0.9 * len(part)
    errs = np.array([_err(o, sc) for sc, o in found])
    assert np.median(errs) < 0.8 and errs.max() < 3.0
    assert all(o.partial for _, o in found)
    # the corners outside the frame are extrapolated by the homography, to within a few pixels
    cerr = [np.abs(o.corners_px - sc.corners_px).max() for sc, o in found]
    assert np.median(cerr) < 1.5


def test_depth(views):
    rel = np.array([abs(o.depth_m - sc.depth_m) / sc.depth_m for sc, o in views if o is not None])
    assert np.median(rel) < 0.01 and np.percentile(rel, 95) < 0.03
    for sc, o in views:
        if o is not None:
            assert "depth_width_m" in o.extra and o.pose is not None


def test_tracking_sequence_matches_ground_truth(worlds):
    w, ref = worlds[0]
    seq = S.inside_sequence(w, 40, seed=3)
    loc = HomographyLocator(ref.image, ref.corners_px)
    errs, tracked = [], 0
    for sc in seq:
        o = loc.locate(sc.image)
        assert o is not None
        errs.append(_err(o, sc))
        tracked += o.extra["tracked"] > 0
    assert sum(not s.fully_visible for s in seq) >= 5
    assert tracked >= len(seq) // 2  # most frames are tracked, SIFT only on key frames
    assert np.median(errs) < 0.6 and max(errs) < 2.5


def test_unrelated_image_gives_none(worlds):
    _, ref = worlds[0]
    loc = HomographyLocator(ref.image, ref.corners_px, track=False)
    other_w, _ = worlds[1]
    rng = np.random.default_rng(9)
    for i in range(4):
        sc = other_w.render(S.random_inside_pose(rng), S.Degrade.random(rng, 0.5), seed=i)
        assert loc.locate(sc.image) is None
        assert loc.last_check is not None and not loc.last_check.ok
    outside = S.random_outside_scene(1)
    assert loc.locate(outside.image) is None
    flat = np.full((360, 480, 3), 128, np.uint8)
    assert loc.locate(flat) is None
    noise = np.random.default_rng(0).integers(0, 256, (360, 480, 3), dtype=np.uint8)
    assert loc.locate(noise) is None


def test_lost_track_recovers(worlds):
    w, ref = worlds[2]
    loc = HomographyLocator(ref.image, ref.corners_px)
    a = w.render(S.ViewPose(0.8, center_px=(240.0, 180.0)))
    assert loc.locate(a.image) is not None
    assert loc.locate(np.full((360, 480, 3), 90, np.uint8)) is None  # covered lens
    b = w.render(S.ViewPose(0.7, yaw_deg=6.0, center_px=(200.0, 170.0)))
    o = loc.locate(b.image)
    assert o is not None and _err(o, b) < 1.0


def test_check_homography_rejects_garbage():
    cam = PAPER_CAMERA
    rng = np.random.default_rng(0)
    src = rng.uniform(0, 480, (60, 2))
    h_ok = np.array([[1.05, 0.02, 5.0], [-0.01, 1.02, -3.0], [1e-5, 2e-5, 1.0]])
    dst = cv2.perspectiveTransform(src.reshape(-1, 1, 2), h_ok).reshape(-1, 2)
    mask = np.ones(60, np.uint8)
    assert check_homography(h_ok, src, dst, mask, cam).ok
    assert not check_homography(None, src, dst, mask, cam).ok
    mirror = np.diag([-1.0, 1.0, 1.0])
    chk = check_homography(mirror, src, cv2.perspectiveTransform(src.reshape(-1, 1, 2), mirror).reshape(-1, 2),
                           mask, cam)
    assert not chk.ok and "det" in chk.reason
    tiny = np.diag([0.05, 0.05, 1.0])
    assert not check_homography(tiny, src, cv2.perspectiveTransform(src.reshape(-1, 1, 2), tiny).reshape(-1, 2),
                                mask, cam).ok
    few = np.zeros(60, np.uint8)
    few[:8] = 1
    assert "inliers" in check_homography(h_ok, src, dst, few, cam).reason
    some = np.zeros(60, np.uint8)
    some[:16] = 1
    assert "ratio" in check_homography(h_ok, src, dst, some, cam).reason
    noisy = dst + rng.normal(0, 5, dst.shape)
    assert "reprojection" in check_homography(h_ok, src, noisy, mask, cam).reason
    near_singular = np.array([[1.0, 2.0, 0.0], [0.5, 1.0000001, 0.0], [0.0, 0.0, 1.0]])
    assert not check_homography(near_singular, src, cv2.perspectiveTransform(
        src.reshape(-1, 1, 2), near_singular).reshape(-1, 2), mask, cam).ok


def test_projected_quad_checks():
    cam, win = PAPER_CAMERA, Window()
    good = S.WallWorld(1, win).corners_px(S.ViewPose(0.8, yaw_deg=10.0), cam)
    assert projected_quad_ok(good, cam, win) == ""
    assert projected_quad_ok(good[[0, 3, 2, 1]], cam, win) != ""      # mirrored order
    bow = good.copy()
    bow[[1, 2]] = bow[[2, 1]]
    assert projected_quad_ok(bow, cam, win) != ""                     # self-intersecting
    square = np.array([[100, 100], [200, 100], [200, 200], [100, 200]], float)
    assert "shape" in projected_quad_ok(square, cam, win)             # not 48:28
    assert "size" in projected_quad_ok(good * 0.05, cam, win)         # far too small


def test_reference_from_live_frame(worlds):
    """Capture the reference in flight: the opening is a bright quad from inside the box."""
    w, _ = worlds[3]
    frame = w.render(S.ViewPose(0.9, yaw_deg=4.0, center_px=(250.0, 175.0)), S.Degrade.random(
        np.random.default_rng(1), 0.4))
    seen = WindowDetector(PAPER_CAMERA, Window(), polarity="bright").detect(frame.image)
    assert seen is not None and np.abs(seen.corners_px - frame.corners_px).max() < 1.0
    loc = HomographyLocator.from_frame(frame.image, seen.corners_px[[2, 3, 0, 1]])  # any order is fine
    later = w.render(S.ViewPose(0.6, yaw_deg=-5.0, center_px=(60.0, 200.0)))
    assert not later.fully_visible
    o = loc.locate(later.image)
    assert o is not None and o.partial and _err(o, later) < 1.5
    partly = w.render(S.ViewPose(0.6, center_px=(30.0, 180.0)))
    with pytest.raises(VisionInputError):
        HomographyLocator.from_frame(partly.image, partly.corners_px)


def test_reference_without_texture_is_refused():
    flat = np.full((360, 480, 3), 120, np.uint8)
    corners = np.array([[150, 120], [330, 120], [330, 225], [150, 225]], float)
    with pytest.raises(VisionInputError, match="features"):
        HomographyLocator(flat, corners)


def test_plain_way_agrees(worlds):
    w, ref = worlds[0]
    sc = w.render(S.ViewPose(0.7, yaw_deg=5.0, center_px=(230.0, 190.0)))
    c = plain_locate(cv2.cvtColor(ref.image, cv2.COLOR_BGR2GRAY), ref.corners_px,
                     cv2.cvtColor(sc.image, cv2.COLOR_BGR2GRAY))
    assert c is not None and np.abs(c - sc.corners_px).max() < 1.0


def test_options(worlds):
    w, ref = worlds[1]
    sc = w.render(S.ViewPose(0.75, yaw_deg=-6.0, center_px=(260.0, 160.0)))
    for kw in ({"method": "ransac"}, {"matcher": "flann"}, {"roi": True}, {"scale": 1.0, "nfeatures": 600}):
        loc = HomographyLocator(ref.image, ref.corners_px, **kw)
        for _ in range(2):  # the second call uses the ROI / tracks
            o = loc.locate(sc.image)
            assert o is not None and _err(o, sc) < 1.0, kw
    with pytest.raises(ValueError):
        HomographyLocator(ref.image, ref.corners_px, method="lmeds")
    with pytest.raises(ValueError):
        HomographyLocator(ref.image, ref.corners_px, matcher="exhaustive")


def test_exact_matcher_gives_the_brute_force_ratio_test_pairs(worlds):
    """The exact matcher (one matrix product) keeps the pairs ``cv2.BFMatcher(NORM_L2)``'s kNN and the ratio
    test keep, in the same order, on real SIFT descriptors of live frames and on random ones; no reference
    pair for an empty frame."""
    w, ref = worlds[2]
    loc = HomographyLocator(ref.image, ref.corners_px, track=False, matcher="bf")
    feat = loc._ref
    assert feat.matcher is None and loc.matcher_name == "bf"
    bf = cv2.BFMatcher(cv2.NORM_L2)
    sift = cv2.SIFT_create(nfeatures=400)
    rng = np.random.default_rng(3)
    descs = []
    for i in range(4):
        sc = w.render(S.ViewPose(0.6 + 0.1 * i, yaw_deg=8.0 * (i - 1.5), center_px=(200.0 + 30 * i, 180.0)))
        descs.append(sift.detectAndCompute(cv2.cvtColor(sc.image, cv2.COLOR_BGR2GRAY), None)[1])
    descs.append((rng.random((300, 128)) * 60).astype(np.float32))
    total = 0
    for d in descs:
        d = d.astype(np.float32)
        for ratio in (0.75, 0.9):
            query, train = feat.ratio_pairs(d, ratio)
            want = [p[0] for p in bf.knnMatch(d, feat.desc, k=2) if p[0].distance < ratio * p[1].distance]
            assert query.tolist() == [m.queryIdx for m in want]
            assert train.tolist() == [m.trainIdx for m in want]
            total += len(want)
    assert total > 100
    q, t = feat.ratio_pairs(np.zeros((0, 128), np.float32), 0.75)
    assert len(q) == len(t) == 0
