"""Part 2's matching guided by a prediction (companion.vision.guided)."""

from __future__ import annotations

import math

import numpy as np

from companion.config import PAPER_CAMERA, Window
from companion.vision import guided as G
from companion.vision.track import OpeningPrior

CAM, WIN = PAPER_CAMERA, Window()


def test_ratio_in_gate_needs_a_clear_nearest_among_rivals_not_at_the_same_place():
    # 3 frame features x 4 reference features, squared distances
    dd = np.array([[1.0, 4.0, 1.1, 9.0],
                   [9.0, 1.0, 9.0, 9.0],
                   [2.0, 9.0, 9.0, 9.0]])
    gate = np.array([[True, True, False, False],
                     [True, True, True, True],
                     [True, False, False, False]])
    rivals = np.ones_like(gate)
    same = np.eye(4, dtype=bool)
    same[0, 2] = same[2, 0] = True  # reference features 0 and 2: one place, two orientations
    rows, cols = G.ratio_in_gate(dd, gate, rivals, same, 0.8)
    # row 0: nearest 0 (1.0); its rival 2 (1.1) is at the same place, so the next is 1 (4.0): 1.0 < 0.64 * 4
    # row 1: nearest 1 (1.0), rivals 9.0: kept; row 2: nearest 0 (2.0), rival 1 (9.0): 2 < 5.76, but column 0
    # is row 0's too, which is closer: row 2 dropped
    assert rows.tolist() == [0, 1] and cols.tolist() == [0, 1]
    # without the same-place rule the duplicate is a rival and row 0 fails the ratio test (1.0 > 0.64 * 1.1)
    rows, cols = G.ratio_in_gate(dd, gate, rivals, np.eye(4, dtype=bool), 0.8)
    assert rows.tolist() == [1, 2] and cols.tolist() == [1, 0]


def test_predicted_homography_maps_the_reference_opening_onto_the_predicted_one():
    ref_pose = OpeningPrior((0.0, 0.0, 0.0), (0.0, 0.0, 0.85))
    ref_corners = ref_pose.corners_px(CAM, WIN)
    prior = OpeningPrior((0.0, math.radians(10.0), 0.0), (0.05, -0.02, 0.70), sigma_t_m=0.04,
                         sigma_r_rad=math.radians(3.0))
    h, radius = G.predicted_homography(prior, ref_corners, CAM, WIN, sigmas=2.5, max_px=120.0)
    mapped = (h @ np.column_stack([ref_corners, np.ones(4)]).T).T
    mapped = mapped[:, :2] / mapped[:, 2:]
    assert np.allclose(mapped, prior.corners_px(CAM, WIN), atol=1e-6)
    # 2.5 x fx (4 cm / 0.70 m + 3 deg) = 2.5 x 466 x (0.0571 + 0.0524) = 127.6 px, capped at 120
    assert radius == 120.0
    assert G.predicted_homography(prior, ref_corners, CAM, WIN, sigmas=1.0, max_px=120.0)[1] == \
        np.float64(CAM.fx * (0.04 / 0.70 + math.radians(3.0))).item()


def test_guided_matches_find_what_the_plain_ratio_test_refuses():
    """Two reference features with near-identical descriptors far apart (a repeated blotch): the plain
    ratio test refuses both frame features; guided by the prediction, each is matched to its own (its
    rivals in the gate: the features of other looks near it)."""
    rng = np.random.default_rng(0)
    ref_pts = np.array([[100.0, 100.0], [380.0, 260.0], [120.0, 110.0], [360.0, 250.0]])
    base = rng.normal(size=128).astype(np.float32)
    ref_desc = np.stack([base, base + 0.01 * rng.normal(size=128).astype(np.float32),
                         rng.normal(size=128).astype(np.float32), rng.normal(size=128).astype(np.float32)])
    shift = np.array([12.0, -8.0])  # the odometry's error
    pts = ref_pts[:2] + shift
    desc = ref_desc[:2] + 0.05 * rng.normal(size=(2, 128)).astype(np.float32)
    same = np.hypot(*(ref_pts[:, None] - ref_pts[None]).transpose(2, 0, 1)) <= 2.0
    sq = np.einsum("ij,ij->i", ref_desc, ref_desc)
    src, dst, (p_src, p_dst) = G.guided_matches(desc, pts, ref_pts, ref_desc, sq, same, np.eye(3), 60.0)
    assert len(p_src) == 0  # the plain ratio test: each blotch as near the other
    assert sorted(map(tuple, src.tolist())) == [(100.0, 100.0), (380.0, 260.0)]
    assert np.allclose(dst - src, shift)
    # a prediction 200 px off puts neither own feature in its gate: no guided match
    off = np.array([[1.0, 0, 200.0], [0, 1.0, 0], [0, 0, 1.0]])
    src, _, _ = G.guided_matches(desc, pts, ref_pts, ref_desc, sq, same, off, 60.0)
    assert len(src) == 0
