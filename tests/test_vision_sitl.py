"""Part 1 detector on frames rendered by the MuJoCo SITL world (sensor model on), with exact ground truth.

A fixed sample: poses on the line from random and paper scenario starts toward the entrance, 4.5 .. 1.3 m
away, heading between facing the box and the start yaw (and up to 25 deg off), varied lighting, noise
and textures (posters on the walls are distractors).  Scored like ``tests/sitl_frames.score``: found =
centre within 3 px of the true one (diagonal intersection of the true corners), wrong = found but more
than 5 px off.  The thresholds sit a little below what the detector achieves, so a regression fails.
"""

from __future__ import annotations

import collections

import pytest

from companion.vision.detector import WindowDetector
from sitl.scenarios import builtin, random_scenarios
from tests.sitl_frames import pose_frames, score

pytestmark = pytest.mark.slow  # renders a SITL image set

#: random_scenarios(50, 1) indices: the former failures first, then a spread of others
RANDOM_IDX = (3, 13, 28, 41, 42, 5, 8, 14, 20, 27, 39, 46)
PAPER = ("paper-1", "paper-4", "paper-6")
DISTANCES = (4.5, 3.5, 2.5, 1.6, 1.3)
#: minimum detection rate per distance on this sample.  Since the random family was broadened (issue 9:
#: the interior lit up to 1 x, JPEG 50-70, noise up to 8, blur, entrance-aspect decoys on the walls) these
#: sit at 0.54-0.77 (they were 0.8-0.95 with interiors lit 0.4-0.65 x): an interior nearly as bright as
#: the face leaves the opening's outline too faint for the contour stage.  A floor, not the goal.
MIN_RATE = {4.5: 0.6, 3.5: 0.7, 2.5: 0.6, 1.6: 0.55, 1.3: 0.45}


@pytest.fixture(scope="module")
def sitl_sample():
    scs = random_scenarios(50, 1)
    chosen = [scs[i] for i in RANDOM_IDX] + [s for s in builtin("paper") if s.name in PAPER]
    frames = []
    for k, sc in enumerate(chosen):
        offs = (-25.0,) if k % 2 else (25.0,)
        frames += pose_frames(sc, DISTANCES, yaw_blend=(0.0, 1.0), yaw_offsets_deg=offs)
    return [f for f in frames if f.inside(3.0)]


def test_sample_covers_distances_and_yaw(sitl_sample):
    assert len(sitl_sample) >= 120
    assert {f.distance_m for f in sitl_sample} == set(DISTANCES)
    assert max(abs(f.yaw_off_deg) for f in sitl_sample) >= 20.0


def test_detects_the_entrance_on_sitl_frames_with_no_wrong_detection(sitl_sample):
    found, wrong, n, rows = score(WindowDetector(), sitl_sample)
    per = collections.defaultdict(lambda: [0, 0])
    for f, _obs, err in rows:
        per[f.distance_m][0] += 1
        per[f.distance_m][1] += err is not None and err <= 3.0
    bad = [(f.scenario, f.distance_m, round(f.yaw_off_deg), None if e is None else round(e, 1))
           for f, _o, e in rows if e is not None and e > 5.0]
    assert wrong == 0, bad
    rates = {d: ok / m for d, (m, ok) in per.items()}
    assert all(rates[d] >= MIN_RATE[d] for d in DISTANCES), rates
