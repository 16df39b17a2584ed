"""The vision on broadened image sets with exact ground truth (issue 9), held-out seeds, figures as floors.

Small samples of the sets of :mod:`tests.vision_sets` (the full figures, >= 300 frames each, come from
``python -m tests.vision_eval``): synthetic frames from :mod:`sitl.broad` (entrance-aspect decoys around
the box face, interiors lit 0.3-1 x the room and plainly textured, JPEG 50-70, gain 0.6-1.3, noise <= 8,
blur) and frames of the broadened SITL world.  Scored as the issue scores them: Part 1 found = centre
<= 5 px and depth <= 5 %; Part 2 found = centre <= 8 px and depth <= 10 %; wrong = an answer outside
that; false positive = any answer on a frame without the entrance.  Each floor sits a little below what
the vision achieves on the sample, and each is set beside the paper's plain pipeline on the same frames.
"""

from __future__ import annotations

import pytest

from sitl.broad import HELDOUT_BASE
from tests import vision_eval as E
from tests import vision_sets as V

BASE = HELDOUT_BASE + 500_000  # held out, and apart from the seeds vision_eval reports on


@pytest.fixture(scope="module")
def synthetic_part1():
    return E.eval_part1(V.synthetic_set("part1", 50, BASE))


@pytest.fixture(scope="module")
def synthetic_empty():
    return E.eval_part1(V.synthetic_set("empty", 50, BASE + 1000))


@pytest.fixture(scope="module")
def synthetic_part2():
    return E.eval_part2(V.synthetic_set("part2", 30, BASE + 2000), plain=False)


def test_part1_found_and_never_wrong_on_broadened_synthetic_frames(synthetic_part1):
    ours, plain = synthetic_part1["ours"], synthetic_part1["plain"]
    assert ours["frames"] == 50
    # 41 of 50 (48 while sitl.broad.draw_face left a texel of the world's own panel outlining the face's top
    # and left sides in another shade)
    assert ours["found_rate"] >= 0.8
    assert ours["wrong"] <= 1
    assert ours["found_rate"] > plain["found_rate"] and ours["wrong"] < plain["wrong"]
    # hinted where the mission would expect it (the truth moved by odometry's error): nothing lost, no wrong
    hinted = synthetic_part1["ours_hint"]
    assert hinted["found"] >= ours["found"] and hinted["wrong"] <= ours["wrong"]


def test_decoys_rarely_taken_for_the_entrance(synthetic_empty):
    ours, plain = synthetic_empty["ours"], synthetic_empty["plain"]
    assert ours["fp_rate"] <= 0.06  # 2 of 50
    assert plain["fp_rate"] >= 0.5  # the decoys do look like the entrance
    assert ours["fp_rate"] < plain["fp_rate"] / 5
    # a hint of the entrance's shape at a random place on each (2 of 50, the same frames' decoys)
    assert synthetic_empty["ours_hint"]["fp"] <= ours["fp"] + 1


def test_part2_on_dim_plain_interiors_with_partial_views(synthetic_part2):
    ours, loc = synthetic_part2["ours"], synthetic_part2["locator"]
    assert synthetic_part2["partial_frames"] >= 10
    assert loc["found_rate"] >= 0.3 and loc["wrong"] == 0
    assert ours["found_rate"] >= 0.55 and ours["wrong"] == 0
    # with the exit predicted from the vehicle's motion (true pose + 3 cm, 1.5 deg per axis): 10 -> 16 of 30
    lp = synthetic_part2["locator_prior"]
    assert lp["found"] >= loc["found"] + 4 and lp["wrong"] == 0
    assert synthetic_part2["ours_prior"]["found"] >= ours["found"] and synthetic_part2["ours_prior"]["wrong"] == 0


pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def sitl_frames():
    return {k: V.sitl_set(k, 2, 6, BASE + off) for k, off in (("part1", 0), ("empty", 100), ("part2", 200))}


def test_sitl_sets_hold_the_truth(sitl_frames):
    assert all(len(v) == 12 for v in sitl_frames.values())
    assert sum(f.partial for f in sitl_frames["part2"]) == 6
    for f in sitl_frames["part1"]:
        assert f.corners_px[:, 0].min() >= 3 and 1.0 * 0.9 <= f.depth_m <= 2.6 * 1.1


def test_part1_and_part2_on_broadened_sitl_frames(sitl_frames):
    p1 = E.eval_part1(sitl_frames["part1"])["ours"]
    empty = E.eval_part1(sitl_frames["empty"])["ours"]
    p2all = E.eval_part2(sitl_frames["part2"], plain=False)
    p2 = p2all["ours"]
    assert p1["wrong"] == 0 and p1["found"] >= 10  # 12 of 12
    assert empty["fp"] == 0
    assert p2["found"] >= 8 and p2["wrong"] == 0
    # the locator alone 6 of 12, with the prior 9 of 12
    assert p2all["locator_prior"]["found"] >= p2all["locator"]["found"] + 2 and p2all["locator_prior"]["wrong"] == 0


def test_low_contrast_opening_found_by_the_last_resort_pass():
    """An opening whose inside is lit about as its face (broadened SITL world 7, a tuning world: a few grey
    levels across the outline) is found by the low-threshold Canny pass, and without it mostly not."""
    from companion.vision.detector import WindowDetector

    frames = V.sitl_set("part1", 1, 10, 7)

    def found(det):
        obs = [det.detect(f.image) for f in frames]
        return sum(E._judge("part1", f, None if o is None else o.center_px, None if o is None else o.depth_m)
                   == "found" for f, o in zip(frames, obs))

    with_pass, without = found(WindowDetector()), found(WindowDetector(weak_canny=(25.0, 70.0), face_first=False))
    assert with_pass >= 7 and without <= 4, (with_pass, without)  # 8 and 3 when written


def test_face_first_fit_moves_the_prediction_onto_faint_edges():
    """Broadened SITL world 21 (a tuning world): the openings' edges are faint and the face-predicted
    opening lands 4-5 px off; the shift-and-scale fit puts it on them, and the narrow refinement then
    finds 4 of 10 to tolerance (1 without the fit: the face outline from the plain Canny contours puts
    that one close enough), with no wrong answer either way."""
    from companion.vision.detector import WindowDetector

    frames = V.sitl_set("part1", 1, 10, 21)

    def judged(det):
        obs = [det.detect(f.image) for f in frames]
        return [E._judge("part1", f, None if o is None else o.center_px, None if o is None else o.depth_m)
                for f, o in zip(frames, obs)]

    on, off = judged(WindowDetector()), judged(WindowDetector(face_first_fit=False))
    assert on.count("found") >= 4 and off.count("found") <= 1, (on, off)
    assert "wrong" not in on and "wrong" not in off


def test_exit_found_in_flight_through_a_dark_room_by_its_contour_where_the_prior_puts_it():
    """Tuning flights 300003 and 300008 of :func:`tests.vision_sets.flight_part2_set`, the room beyond darker
    than the box's lit inside: no bright quad, and the edges cannot tell the horizon from the bottom side;
    the contour of either polarity where the odometry puts the opening
    (:meth:`companion.vision.exit.ExitFinder.whole_opening`) finds 28 of 60 when written, none without it,
    with no wrong answer, and captures both references from it."""
    res = E.eval_part2_flight([f for g in (300_003, 300_008) for f in V.flight_part2_set(1, 30, g, "darker")])
    assert res["ours"]["found"] >= 24 and res["ours"]["wrong"] == 0 and res["captured"] == 2, res


def test_part2_flights_on_held_out_dark_and_lighter_rooms():
    """Held-out flights (30 frames after the half turn, no reference given, the reference captured in
    flight, :func:`tests.vision_eval.eval_part2_flight`): the room beyond lighter than the box's inside, and
    darker with its lit floor across the opening.  When written: 85 / 90 found, no wrong answer, every
    reference captured; dark rooms 32 / 90, one wrong answer, 1 of 3 references captured (the same with and
    without the contour of either polarity: these three flights' openings give no clean quad).  The dark room
    is where Part 2 is weakest (issue 9): no bright quad, and a horizon that the edges take for a side."""
    lighter = E.eval_part2_flight(V.flight_part2_set(3, 30, BASE + 3000, "lighter"))
    darker = E.eval_part2_flight(V.flight_part2_set(3, 30, BASE + 3000, "darker"))
    assert lighter["ours"]["found"] >= 80 and lighter["ours"]["wrong"] == 0 and lighter["captured"] == 3, lighter
    assert darker["ours"]["found"] >= 28 and darker["ours"]["wrong"] <= 1 and darker["captured"] >= 1, darker


def test_the_report_draws_only_the_sets_asked_for_from_the_seeds_given():
    """``python -m tests.vision_eval --base SEED --only SET``: a report on seeds never drawn before, only the
    sets named, the same frames as the sets drawn on their own from those seeds."""
    sets = E.build("heldout", 3, sitl=False, base=7_000_000, only=("synthetic/part1", "synthetic/empty"))
    assert sorted(sets) == ["synthetic/empty", "synthetic/part1"]
    assert [f.seed for f in sets["synthetic/part1"]] == [7_000_000, 7_000_001, 7_000_002]
    assert [f.seed for f in sets["synthetic/empty"]] == [7_100_000, 7_100_001, 7_100_002]
    alone = V.synthetic_set("part1", 3, 7_000_000)
    assert all((a.image == b.image).all() for a, b in zip(alone, sets["synthetic/part1"]))
    with pytest.raises(SystemExit):
        E.main(["--base", "-1", "--only", "synthetic/part1"])
