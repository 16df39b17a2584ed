"""The vision's acceptance figures (issue 9) on broadened image sets, beside the paper's plain pipeline.

    PYTHONPATH=. MUJOCO_GL=egl python -m tests.vision_eval [--split heldout|tuning] [--n 300] [--json]
        [--base SEED] [--only SET ...]

Sets (:mod:`tests.vision_sets`): synthetic (broadened warper) and SITL (broadened MuJoCo world), each
with ``part1`` frames (whole entrance in view, 1.0-2.6 m, +-15 deg), ``empty`` frames (no entrance) and
``part2`` frames (from inside, 0.55-1.0 m, partial views included).  Figures:

* Part 1 found: centre <= 5 px and depth <= 5 % of the truth; wrong: an answer outside that;
* false positives: any answer on an ``empty`` frame;
* Part 1 also hinted (``ours_hint``) where the mission would expect the entrance (see :func:`eval_part1`);
* Part 2 found: centre <= 8 px and depth <= 10 %; wrong: an answer outside that (SIFT on every frame,
  ``track=False``, each frame on its own), without and with a prior from the vehicle's motion
  (``*_prior``: the true pose with odometry's error, see :func:`eval_part2`);
* Part 2 over flights (``synthetic/flight``, ``synthetic/flight_dark_room``: 30 consecutive frames after
  the half turn, no reference given, the room beyond lighter or darker than the box's inside; see
  :func:`eval_part2_flight`): as the mission runs it, the reference captured in flight;
* median ms per frame on one core (``cv2.setNumThreads(1)``; the thread's CPU time, so other load on the
  machine does not count), Part 2 also the mean.

``--split heldout`` (default) uses seeds from :data:`sitl.broad.HELDOUT_BASE`, never used in tuning;
``--split tuning`` the seeds below it; ``--base SEED`` sets drawn from seeds never drawn before (a report on
frames nothing was tuned on), ``--only SET`` (repeatable) just those sets.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import cv2
import numpy as np

from companion.config import PAPER_CAMERA, Window
from sitl import broad as B
from companion.vision import quad as Q
from companion.vision.detector import WindowDetector
from companion.vision.homography import HomographyLocator, plain_locate
from companion.vision.plain import plain_detect

TOL = {"part1": (5.0, 0.05), "part2": (8.0, 0.10)}


def _judge(kind: str, frame, centre, depth) -> str:
    """'none' | 'found' | 'wrong' (| 'fp' on an empty frame)."""
    if centre is None:
        return "none"
    if frame.kind == "empty":
        return "fp"
    c_tol, d_tol = TOL[kind]
    err = math.hypot(centre[0] - frame.center_px[0], centre[1] - frame.center_px[1])
    ok = err <= c_tol and depth is not None and abs(depth - frame.depth_m) <= d_tol * frame.depth_m
    return "found" if ok else "wrong"


def _tally(rows: list[str], times: list[float]) -> dict:
    n = len(rows)
    out = {"frames": n}
    for k in ("found", "wrong", "fp"):
        c = rows.count(k)
        out[k] = c
        out[f"{k}_rate"] = round(c / n, 4) if n else None
    if times:
        out["median_ms"] = round(float(np.median(times)), 3)
        out["mean_ms"] = round(float(np.mean(times)), 3)
    return out


def eval_part1(frames, hint: bool = True, hint_seed: int = 0) -> dict:
    """``ours``: Part 1 on each frame on its own; ``plain``: the paper's plain pipeline; with ``hint``,
    ``ours_hint`` too: Part 1 hinted where the entrance is expected, as the mission hints it with the last
    detection carried over by the vehicle's motion: the true corners as odometry's error moves them
    (:func:`companion.vision.track.simulated_prior`, 3 cm and 1.5 deg per axis: 2-7 px at 1-2.6 m, as the
    in-flight hints were off the detections); on a frame with no entrance, a quad of the entrance's
    shape and a plausible size placed at random in the frame (a hint from a look-alike elsewhere)."""
    from companion.vision.track import simulated_prior

    det = WindowDetector(PAPER_CAMERA, Window())
    res = {"ours": ([], []), "plain": ([], [])} | ({"ours_hint": ([], [])} if hint else {})
    rng = np.random.default_rng([hint_seed, 0x41E7])

    def run(key, f, hint_px=None):
        t0 = time.thread_time()
        obs = det.detect(f.image, hint_px=hint_px)
        res[key][1].append((time.thread_time() - t0) * 1e3)
        res[key][0].append(_judge("part1", f, None if obs is None else obs.center_px,
                                  None if obs is None else obs.depth_m))

    for f in frames:
        run("ours", f)
        if hint:
            if f.kind == "empty":
                w_px = rng.uniform(40.0, 160.0)
                x, y = rng.uniform(4.0, 476.0 - w_px), rng.uniform(4.0, 356.0 - 0.6 * w_px)
                h = np.array([[x, y], [x + w_px, y], [x + w_px, y + 0.58 * w_px], [x, y + 0.58 * w_px]])
            else:
                h = simulated_prior(f.corners_px, PAPER_CAMERA, Window(), rng).corners_px(PAPER_CAMERA, Window())
            run("ours_hint", f, h)
        t0 = time.thread_time()
        p = plain_detect(cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY))
        res["plain"][1].append((time.thread_time() - t0) * 1e3)
        res["plain"][0].append(_judge("part1", f, None if p is None else p[1], None if p is None else p[2]))
    return {k: _tally(*v) for k, v in res.items()}


def eval_part2(frames, plain: bool = True, prior: bool = True, prior_seed: int = 0) -> dict:
    """``locator``: the homography locator alone (SIFT every frame); ``ours``: Part 2 as the mission runs
    it, the locator and, when it has no answer, the opening's contour
    (:meth:`~companion.vision.exit.ExitFinder.whole_opening`: the bright opening; whole opening in view
    only); ``plain``: the paper's plain way.  With ``prior``, ``locator_prior`` and ``ours_prior`` too: the
    same with a prediction of the opening from the vehicle's motion (the contour then of either polarity,
    where the prediction puts the opening), the true pose
    with the error odometry makes (:func:`companion.vision.track.simulated_prior`: 3 cm and 1.5 deg per
    axis, declared as 4 cm and 3 deg); a world whose reference is too plain for a locator is then located
    on the edges alone."""
    from companion.vision.exit import ExitFinder
    from companion.vision.track import refine_on_edges, simulated_prior

    keys = ("ours", "locator", "plain") + (("locator_prior", "ours_prior") if prior else ())
    res = {k: ([], []) for k in keys}
    contour = ExitFinder(PAPER_CAMERA, Window())  # its whole_opening: the mission's contour fallback
    rng = np.random.default_rng([prior_seed, 0x9A1])
    loc = None
    group = None

    def put(key, f, obs, ms):
        res[key][1].append(ms)
        res[key][0].append(_judge("part2", f, None if obs is None else obs.center_px,
                                  None if obs is None else obs.depth_m))

    for f in frames:
        if f.group != group:
            group = f.group
            ref_img, ref_c = f.ref
            try:
                loc = HomographyLocator(ref_img, ref_c, PAPER_CAMERA, Window(), track=False)
            except Exception:  # noqa: BLE001 - a reference with too little texture: every frame unanswered
                loc = None
            ref_gray = cv2.cvtColor(ref_img, cv2.COLOR_BGR2GRAY)
        t0 = time.thread_time()
        obs = loc.locate(f.image) if loc is not None else None
        t_loc = (time.thread_time() - t0) * 1e3
        put("locator", f, obs, t_loc)
        if obs is None:
            obs = contour.whole_opening(f.image)
        put("ours", f, obs, (time.thread_time() - t0) * 1e3)
        if prior:
            pr = simulated_prior(f.corners_px, PAPER_CAMERA, Window(), rng)
            t0 = time.thread_time()
            if loc is not None:
                obs = loc.locate(f.image, prior=pr)
            else:
                fit, _why = refine_on_edges(cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY), pr, PAPER_CAMERA, Window())
                obs = None if fit is None else Q.make_observation(fit.corners_px, PAPER_CAMERA, Window(),
                                                                  source="edges", confidence=1.0)
            put("locator_prior", f, obs, (time.thread_time() - t0) * 1e3)
            if obs is None:
                obs = contour.whole_opening(f.image, pr)
            put("ours_prior", f, obs, (time.thread_time() - t0) * 1e3)
        if plain:
            t0 = time.thread_time()
            c = plain_locate(ref_gray, ref_c, cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY))
            res["plain"][1].append((time.thread_time() - t0) * 1e3)
            j = "none"
            if c is not None and np.all(np.isfinite(c)) and Q.is_convex_clockwise(c):
                j = _judge("part2", f, Q.diagonal_center(c), Q.width_depth_m(c, PAPER_CAMERA, Window()))
            res["plain"][0].append(j)
    out = {k: _tally(*v) for k, v in res.items() if v[0]}
    out["partial_frames"] = sum(f.partial for f in frames)
    return out


def eval_part2_flight(frames, frame_rate_hz: float = 10.0, prior_seed: int = 0) -> dict:
    """Part 2 as the mission runs it from no reference (:class:`~companion.vision.exit.ExitFinder`: the
    reference captured in flight, the odometry's prediction every frame) over each flight of
    :func:`tests.vision_sets.flight_part2_set`.  The prediction's error is one draw per flight (the
    odometry's offset does not change from frame to frame; :func:`~companion.vision.track.simulated_prior`).
    Per frame as :func:`eval_part2` (``ours``); ``captured``: flights that captured a reference."""
    from companion.vision.exit import ExitFinder
    from companion.vision.track import simulated_prior

    by_flight: dict[int, list] = {}
    for f in frames:
        by_flight.setdefault(f.group, []).append(f)
    rows, times, captured = [], [], 0
    for flight, seq in by_flight.items():
        finder = ExitFinder(PAPER_CAMERA, Window())
        for k, f in enumerate(seq):
            pr = simulated_prior(f.corners_px, PAPER_CAMERA, Window(), np.random.default_rng([prior_seed, flight]))
            t0 = time.thread_time()
            obs = finder.observe(f.image, k / frame_rate_hz, prior=pr)
            times.append((time.thread_time() - t0) * 1e3)
            rows.append(_judge("part2", f, None if obs is None else obs.center_px,
                               None if obs is None else obs.depth_m))
        captured += finder.reference_captured_at is not None
    return {"ours": _tally(rows, times), "flights": len(by_flight), "captured": captured,
            "partial_frames": sum(f.partial for f in frames)}


#: The sets :func:`build` draws: synthetic and SITL frames (kind, seed offset), synthetic flights (name, the
#: room beyond the opening).
_SYNTHETIC = (("part1", 0), ("empty", 100_000), ("part2", 200_000))
_SITL = (("part1", 0), ("empty", 5000), ("part2", 10_000))
_FLIGHTS = (("flight", "lighter"), ("flight_dark_room", "darker"))
#: Their names, as :func:`build` keys them.
SET_NAMES = (tuple(f"synthetic/{k}" for k, _ in _SYNTHETIC) + tuple(f"sitl/{k}" for k, _ in _SITL)
             + tuple(f"synthetic/{name}" for name, _ in _FLIGHTS))


def build(split: str, n: int, sitl: bool = True, base: int | None = None,
          only: tuple[str, ...] = ()) -> dict[str, list]:
    """The sets of ``split`` (or from seeds ``base`` ... when given), ``n`` frames each; ``only``: just the
    sets so named (e.g. ``sitl/part2``), the others not drawn."""
    from tests import vision_sets as V

    if base is None:
        base = B.HELDOUT_BASE if split == "heldout" else 0

    def want(name: str) -> bool:
        return not only or name in only

    sets = {f"synthetic/{k}": V.synthetic_set(k, n, base + off) for k, off in _SYNTHETIC if want(f"synthetic/{k}")}
    if sitl:
        per = 10
        worlds = max(1, (n + per - 1) // per)
        for k, off in _SITL:
            if want(f"sitl/{k}"):
                sets[f"sitl/{k}"] = V.sitl_set(k, worlds, per, base + off)[:n]
    flights = max(1, n // 30)
    for name, beyond in _FLIGHTS:
        if want(f"synthetic/{name}"):
            sets[f"synthetic/{name}"] = V.flight_part2_set(flights, 30, base + 300_000, beyond)
    return sets


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.vision_eval", description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", choices=("heldout", "tuning"), default="heldout")
    ap.add_argument("--n", type=int, default=300, help="frames per set (default 300)")
    ap.add_argument("--no-sitl", action="store_true", help="synthetic sets only")
    ap.add_argument("--base", type=int, default=None,
                    help="draw the sets from these seeds on instead of the split's (fresh seeds for a report)")
    ap.add_argument("--only", action="append", default=[], choices=SET_NAMES, metavar="SET",
                    help=f"evaluate only this set (repeatable): {', '.join(SET_NAMES)}")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.base is not None and args.base < 0:
        ap.error("--base must be >= 0")
    cv2.setNumThreads(1)
    sets = build(args.split, args.n, sitl=not args.no_sitl, base=args.base, only=tuple(args.only))
    report: dict[str, dict] = {}
    for name, frames in sets.items():
        src, kind = name.split("/")
        if kind == "part2":
            report[name] = eval_part2(frames)
        elif kind.startswith("flight"):
            report[name] = eval_part2_flight(frames)
        else:
            report[name] = eval_part1(frames)
    if args.json:
        print(json.dumps({"split": args.split, "base": args.base, "n": args.n, "sets": report}))
        return 0
    seeds = f"seeds from {args.base}" if args.base is not None else f"split {args.split}"
    print(f"vision eval, {seeds}, up to {args.n} frames per set, 1 thread")
    for name, r in report.items():
        for who in ("ours", "ours_hint", "locator", "ours_prior", "locator_prior", "plain"):
            if who not in r:
                continue
            d = r[who]
            keys = ("fp",) if name.endswith("empty") else ("found", "wrong")
            rate = " ".join(f"{k} {d[k]}/{d['frames']} ({100 * d[k + '_rate']:.1f} %)" for k in keys)
            print(f"  {name:18s} {who:13s} {rate}  median {d.get('median_ms', float('nan')):.2f} ms"
                  f"  mean {d.get('mean_ms', float('nan')):.2f} ms")
        if "partial_frames" in r:
            print(f"  {'':18s} partial frames {r['partial_frames']}")
        if "captured" in r:
            print(f"  {'':18s} references captured in flight: {r['captured']} of {r['flights']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
