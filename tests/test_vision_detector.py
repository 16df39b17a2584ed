"""Part 1 detector on seeded synthetic scenes with known ground truth (sitl.synthetic)."""

from __future__ import annotations

import numpy as np
import pytest

from companion.config import PAPER_CAMERA, Window
from companion.vision import quad as Q
from sitl import synthetic as S
from companion.vision.detector import WindowDetector
from companion.vision.observation import WindowObservation

N_SCENES = 80
N_EMPTY = 40


def _center_error(obs, scene) -> float:
    return float(np.hypot(obs.center_px[0] - scene.center_px[0], obs.center_px[1] - scene.center_px[1]))


@pytest.fixture(scope="module")
def detector() -> WindowDetector:
    return WindowDetector(PAPER_CAMERA, Window())


@pytest.fixture(scope="module")
def outside_results(detector):
    """(scene, observation) over N seeded scenes: 0.8-3 m, yaw +-20, roll/pitch +-5, all degradations."""
    out = []
    for i in range(N_SCENES):
        sc = S.random_outside_scene(10_000 + i)
        out.append((sc, detector.detect(sc.image)))
    return out


def test_scenes_cover_the_required_ranges(outside_results):
    poses = [sc.pose for sc, _ in outside_results]
    d = [p.distance_m for p in poses]
    yaw = [p.yaw_deg for p in poses]
    assert min(d) < 1.0 and max(d) > 2.7
    assert min(yaw) < -15 and max(yaw) > 15
    assert max(abs(p.roll_deg) for p in poses) > 4 and max(abs(p.pitch_deg) for p in poses) > 4
    degr = [sc.degrade for sc, _ in outside_results]
    assert sum(g.jpeg_quality is not None for g in degr) > N_SCENES // 3
    assert sum(g.blur_sigma > 0.3 for g in degr) > N_SCENES // 4
    assert max(g.noise_sigma for g in degr) > 5
    assert min(g.gain for g in degr) < 0.7 and max(g.gain for g in degr) > 1.2
    assert all(sc.fully_visible for sc, _ in outside_results)


def test_detection_rate_and_no_wrong_detections(outside_results):
    found = [(sc, o) for sc, o in outside_results if o is not None]
    wrong = [(sc.info, _center_error(o, sc)) for sc, o in found if _center_error(o, sc) > 5.0]
    assert not wrong, f"detections away from the entrance: {wrong}"
    # The face check (a hole in a box face: the face's outline must be where the box geometry puts it)
    # costs some frames where the synthetic face barely stands out of a strongly textured wall (92 % here
    # with the check in colour, 95 % without it); it removes most look-alike decoys (tests/test_vision_broad.py).
    assert len(found) / N_SCENES >= 0.87


def test_center_accuracy(outside_results):
    errs = np.array([_center_error(o, sc) for sc, o in outside_results if o is not None])
    assert np.median(errs) < 0.3
    assert np.percentile(errs, 95) < 1.0


def test_corners_are_ordered_and_accurate(outside_results):
    errs = []
    for sc, o in outside_results:
        if o is None:
            continue
        assert o.corners_px.shape == (4, 2)
        # TL, TR, BR, BL: each corner is nearest to its own ground-truth corner
        d = np.linalg.norm(o.corners_px[:, None, :] - sc.corners_px[None, :, :], axis=2)
        assert list(np.argmin(d, axis=1)) == [0, 1, 2, 3]
        errs.append(np.diag(d).max())
    assert np.median(errs) < 0.5 and np.percentile(errs, 95) < 1.5


def test_depth_accuracy(outside_results):
    rel = np.array([abs(o.depth_m - sc.depth_m) / sc.depth_m for sc, o in outside_results if o is not None])
    assert np.median(rel) < 0.01
    assert np.percentile(rel, 95) < 0.03
    # Eq. 7 (mean of top and bottom edges) is kept beside the PnP depth; it is biased when the entrance
    # is seen obliquely (yaw, off-axis), PnP is not
    wide = [(sc, o) for sc, o in outside_results if o is not None and abs(sc.pose.yaw_deg) > 12]
    assert len(wide) > 10
    e_width = np.median([abs(o.extra["depth_width_m"] - sc.depth_m) / sc.depth_m for sc, o in wide])
    e_pnp = np.median([abs(o.depth_m - sc.depth_m) / sc.depth_m for sc, o in wide])
    assert e_width > 0.02 and e_width > 5 * e_pnp
    assert all(o.pose is not None and o.pose.reprojection_px < 1.0 for _, o in wide)


def test_yaw_error_sign_follows_eq8(outside_results):
    checked = 0
    for sc, o in outside_results:
        if o is None or abs(sc.pose.yaw_deg) < 4:
            continue
        # camera turned right of the normal (yaw > 0): the left edge is nearer, the vehicle must yaw left
        assert np.sign(o.yaw_error_px) == -np.sign(sc.pose.yaw_deg), (sc.pose, o.yaw_error_px)
        # far away the planar pose ambiguity makes the PnP yaw weak; so it is on an answer found on faint
        # edges in colour (extra["colour"]: a 0.5 px corner error there is 5 deg of PnP yaw at 1.4 m)
        if sc.pose.distance_m < 2.0 and "colour" not in o.extra:
            assert np.sign(o.pose.normal_yaw_rad) == -np.sign(sc.pose.yaw_deg)
            assert abs(np.degrees(o.pose.normal_yaw_rad) + sc.pose.yaw_deg) < 3.0
        checked += 1
    assert checked > N_SCENES // 2


@pytest.mark.parametrize("yaw", [-20.0, -10.0, 10.0, 20.0])
def test_yaw_error_sign_at_fixed_poses(detector, yaw):
    sc = S.random_outside_scene(77, pose=S.ViewPose(distance_m=1.6, yaw_deg=yaw))
    o = detector.detect(sc.image)
    assert o is not None
    assert np.sign(o.yaw_error_px) == -np.sign(yaw)
    assert abs(o.yaw_error_px - Q.yaw_error_px(sc.corners_px)) < 1.0


def test_frontal_view_numbers(detector):
    sc = S.random_outside_scene(5, pose=S.ViewPose(distance_m=1.6), degrade_strength=0.0)
    o = detector.detect(sc.image)
    assert isinstance(o, WindowObservation)
    assert o.source == "contour" and not o.partial
    assert abs(o.center_px[0] - PAPER_CAMERA.cx) < 0.3 and abs(o.center_px[1] - PAPER_CAMERA.cy) < 0.3
    assert abs(o.depth_m - 1.6) < 0.01 and abs(o.extra["depth_width_m"] - 1.6) < 0.02
    assert abs(o.yaw_error_px) < 1.0
    assert o.confidence > 0.8
    assert o.moments_center_px is not None
    js = o.to_json()
    assert js["source"] == "contour" and len(js["corners_px"]) == 4


def test_moments_center_is_biased_under_perspective(detector):
    sc = S.random_outside_scene(9, pose=S.ViewPose(distance_m=0.9, yaw_deg=20.0), degrade_strength=0.0)
    o = detector.detect(sc.image)
    assert o is not None
    diag = _center_error(o, sc)
    mom = float(np.hypot(o.moments_center_px[0] - sc.center_px[0], o.moments_center_px[1] - sc.center_px[1]))
    assert diag < 0.3 < mom


def test_no_false_positives_without_entrance(detector):
    hits = []
    for i in range(N_EMPTY):
        sc = S.random_empty_scene(20_000 + i)
        assert not sc.has_entrance
        o = detector.detect(sc.image)
        if o is not None:
            hits.append((i, o.corners_px.round(1).tolist()))
    assert hits == []


def test_distractor_rectangles_are_rejected_by_shape(detector):
    """Dark rectangles of other aspect ratios in view; only the entrance is reported."""
    n = 0
    for i in range(15):
        sc = S.random_outside_scene(30_000 + i, distractors=6)
        o = detector.detect(sc.image)
        if o is not None:
            n += 1
            assert _center_error(o, sc) < 2.0
    assert n >= 13  # (the face check misses the entrance in one: its face barely stands out of the wall)


def test_bright_polarity(detector):
    bright = WindowDetector(PAPER_CAMERA, Window(), polarity="bright")
    either = WindowDetector(PAPER_CAMERA, Window(), polarity="either")
    ok_b = ok_e = dark_found = by_colour = 0
    for i in range(20):
        sc = S.random_outside_scene(40_000 + i, polarity="bright")
        ob, oe = bright.detect(sc.image), either.detect(sc.image)
        ok_b += ob is not None and _center_error(ob, sc) < 2
        ok_e += oe is not None and _center_error(oe, sc) < 2
        # the dark-polarity detector's own stages must not see it; face-first may, in colour, side by side
        # (a box face whose opening is lit brighter than it), and then it must be right
        od = detector.detect(sc.image)
        if od is not None and od.extra.get("colour") == 1.0:
            assert _center_error(od, sc) < 2 and abs(od.depth_m - sc.depth_m) < 0.03 * sc.depth_m
            by_colour += 1
        else:
            dark_found += od is not None
    assert ok_b >= 17 and ok_e >= 17
    assert dark_found <= 1
    assert by_colour <= 10


def test_entrance_partly_outside_is_not_reported(detector):
    sc = S.random_outside_scene(3, pose=S.ViewPose(distance_m=1.0, center_px=(20.0, 180.0)))
    assert not sc.fully_visible
    assert detector.detect(sc.image) is None


def test_too_far_or_too_small_is_not_reported():
    det = WindowDetector(PAPER_CAMERA, Window(), max_range_m=2.0)
    sc = S.random_outside_scene(11, pose=S.ViewPose(distance_m=2.8), degrade_strength=0.0)
    assert det.detect(sc.image) is None
    assert WindowDetector(PAPER_CAMERA, Window()).detect(sc.image) is not None


def test_other_window_size_and_scaled_camera():
    win = Window(0.6, 0.45)
    cam = PAPER_CAMERA.scaled(640, 480)
    sc = S.random_outside_scene(12, cam, win, pose=S.ViewPose(distance_m=2.0, yaw_deg=8.0))
    o = WindowDetector(cam, win).detect(sc.image)
    assert o is not None and _center_error(o, sc) < 0.5 and abs(o.depth_m - 2.0) < 0.04
    # the paper's entrance (48 x 28) is another shape: no detection
    assert WindowDetector(cam, Window()).detect(sc.image) is None


def test_rejects_bad_tuning():
    with pytest.raises(ValueError):
        WindowDetector(polarity="grey")
    with pytest.raises(ValueError):
        WindowDetector(scale=0.0)


def test_face_first_finds_an_opening_lit_about_as_its_face():
    """Tuning seed 171 of the broadened set: the interior shows ~13 grey levels across the outline, the
    contours never close around it; the box face's outline predicts it and its faint edges confirm it."""
    from sitl import broad as B

    sc = B.part1_item(171).scene
    assert WindowDetector(PAPER_CAMERA, Window(), face_first=False).detect(sc.image) is None
    obs = WindowDetector(PAPER_CAMERA, Window()).detect(sc.image)
    assert obs is not None and obs.extra.get("face_first") == 1.0
    assert _center_error(obs, sc) <= 1.0
    assert abs(obs.depth_m - sc.depth_m) <= 0.01 * sc.depth_m


def test_face_first_adds_no_false_entrance_on_decoy_walls():
    """Broadened empty frames (entrance-aspect decoys, prints, panels): the face-first pass answers on no
    frame the contour stages did not already answer on (tuning seeds)."""
    from sitl import broad as B

    on, off = WindowDetector(PAPER_CAMERA, Window()), WindowDetector(PAPER_CAMERA, Window(), face_first=False)
    extra = 0
    for seed in range(100_000, 100_024):
        img = B.empty_item(seed).scene.image
        extra += on.detect(img) is not None and off.detect(img) is None
    assert extra == 0
