"""pytest-benchmark timings of the vision stages (run once each under the project's --benchmark-disable).

Speed targets are checked by ``companion bench`` only, never asserted here; these benchmarks assert that
the timed call does its job, so a broken stage cannot look fast.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sitl import synthetic as S
from companion.vision.detector import WindowDetector
from companion.vision.homography import HomographyLocator, plain_locate


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(before)


@pytest.fixture(scope="module")
def outside():
    return S.random_outside_scene(124, pose=S.ViewPose(distance_m=1.8, yaw_deg=10.0, roll_deg=3.0))


@pytest.fixture(scope="module")
def inside():
    w = S.inside_world(77)
    ref = w.render(S.REFERENCE_POSE)
    seq = S.inside_sequence(w, 40, seed=1)[:8]  # 8 consecutive frames of a 40-frame flight
    return ref, seq


def test_bench_part1_detect(benchmark, outside):
    det = WindowDetector()
    obs = benchmark(det.detect, outside.image)
    assert obs is not None and np.hypot(*(np.array(obs.center_px) - outside.center_px)) < 0.5


def test_bench_part1_empty_frame(benchmark):
    sc = S.random_empty_scene(5)
    assert benchmark(WindowDetector().detect, sc.image) is None


def test_bench_part2_sift_frame(benchmark, inside):
    ref, seq = inside
    loc = HomographyLocator(ref.image, ref.corners_px, track=False)
    obs = benchmark(loc.locate, seq[3].image)
    assert obs is not None and np.hypot(*(np.array(obs.center_px) - seq[3].center_px)) < 1.0


def test_bench_part2_dog_frame(benchmark, inside):
    ref, seq = inside
    loc = HomographyLocator(ref.image, ref.corners_px, track=False, features="dog")
    obs = benchmark(loc.locate, seq[3].image)
    assert obs is not None and np.hypot(*(np.array(obs.center_px) - seq[3].center_px)) < 1.0


def test_bench_part2_tracked_sequence(benchmark, inside):
    ref, seq = inside
    loc = HomographyLocator(ref.image, ref.corners_px)

    def run():
        loc.reset()
        return [loc.locate(sc.image) for sc in seq]

    out = benchmark(run)
    assert all(o is not None for o in out)
    assert sum(o.extra["tracked"] for o in out) >= len(seq) // 2


def test_bench_part2_plain_way(benchmark, inside):
    ref, seq = inside
    rg = cv2.cvtColor(ref.image, cv2.COLOR_BGR2GRAY)
    fg = cv2.cvtColor(seq[3].image, cv2.COLOR_BGR2GRAY)
    corners = benchmark(plain_locate, rg, ref.corners_px, fg)
    assert corners is not None and np.abs(corners - seq[3].corners_px).max() < 2.0


def test_bench_reference_setup(benchmark, inside):
    ref, _ = inside
    loc = benchmark(HomographyLocator, ref.image, ref.corners_px)
    assert len(loc.ref_points) >= 50


def test_bench_scene_render(benchmark):
    sc = benchmark(S.random_outside_scene, 1)
    assert sc.image.shape == (360, 480, 3)
