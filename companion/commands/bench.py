"""``companion bench [--json]``: per-frame latency of Part 1 and Part 2 at 480 x 360 on one core.

The frames come from :mod:`sitl.synthetic` (test scenes with known ground truth), so the same
run also reports accuracy.  OpenCV runs single-threaded (``cv2.setNumThreads(1)``) as it would beside the
control loop on a small companion computer.  Reported for each method: median, mean and p90 ms per
frame, and the centre error in pixels against the ground truth.

* Part 1: :class:`~companion.vision.detector.WindowDetector` on ``--frames`` random outside views
  (0.8-3 m, yaw +-20 deg, roll/pitch +-5 deg, lighting, noise, blur, JPEG, distractors), each frame
  ``--repeats`` times.
* Part 1 on cluttered frames: ``--frames`` views of :mod:`sitl.broad` (entrance-aspect decoys around the
  box face, dim or plain interiors, JPEG 50-70, noise up to 8, blur), and apart from them as many frames
  with decoys and no entrance (false positives counted there).  Timed apart: a frame with no entrance runs
  every stage to the last resort and costs several times one with it, so one median over both said little
  of either.
* Part 2: a ``--frames``-long flight inside the box toward the exit (some frames partial), through
  :class:`~companion.vision.homography.HomographyLocator` as configured by default (SIFT key frames and
  Lucas-Kanade tracking in between), through the same locator with SIFT on every frame
  (``track=False``), with the fast features on every frame (``features="dog"``: DoG keypoints without
  OpenCV's 2x upsampling, upright SIFT descriptors, :mod:`companion.vision.features`), and through "the
  paper's plain way" (:func:`~companion.vision.homography.plain_locate`:
  SIFT on the reference and on the frame every frame, BF kNN + ratio test, RANSAC) on the same frames.
  The same locator with SIFT on every frame and the prediction from the vehicle's motion a mission has
  inside (``sift_prior``: the true pose with odometry's error, 3 cm and 1.5 deg per axis; guided matching,
  the edges when the homography fails), and with ``features="auto"`` (``auto_prior``: the DoG features
  with a prior).  The speed-up is plain median / fast median.

Timings on a shared 2-core machine are noisy: run it several times.
"""

from __future__ import annotations

import argparse
import json
import time

from companion.errors import ConfigError

#: The issue's targets (median ms per frame at 480 x 360, one core).
TARGETS = {"part1_ms": 1.5, "part2_ms": 10.0, "part2_speedup": 5.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--frames", type=int, default=40, help="frames per part (default 40)")
    parser.add_argument("--repeats", type=int, default=3, help="timed passes over the Part 1 frames and the "
                                                               "Part 2 flight (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")


def _stats(ms: list[float]) -> dict[str, float]:
    import numpy as np

    a = np.asarray(ms, dtype=np.float64)
    return {"median_ms": round(float(np.median(a)), 3), "mean_ms": round(float(a.mean()), 3),
            "p90_ms": round(float(np.percentile(a, 90)), 3)}


def _err_stats(errs: list[float], total: int) -> dict[str, float | int | None]:
    import numpy as np

    if not errs:
        return {"found": 0, "frames": total, "center_error_px_median": None, "center_error_px_p95": None}
    a = np.asarray(errs)
    return {"found": len(errs), "frames": total, "center_error_px_median": round(float(np.median(a)), 3),
            "center_error_px_p95": round(float(np.percentile(a, 95)), 3)}


def measure(frames: int = 40, repeats: int = 3, seed: int = 0) -> dict:
    """Run the benchmark and return the results as plain data."""
    import cv2
    import numpy as np

    from companion.config import PAPER_CAMERA, Window
    from companion.vision import quad as Q
    from sitl import synthetic as S
    from companion.vision.detector import WindowDetector
    from companion.vision.homography import HomographyLocator, plain_locate
    from companion.vision.track import simulated_prior

    if frames < 2 or repeats < 1:
        raise ConfigError(f"need --frames >= 2 and --repeats >= 1, got --frames {frames} --repeats {repeats}")
    threads_before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        camera, window = PAPER_CAMERA, Window()
        # CPU time of this thread: with one OpenCV thread that is the compute on one core, and it does not
        # count the time other processes hold the core (a loaded machine made wall-clock medians swing 3x)
        clock = time.thread_time

        def cerr(c, truth):
            return float(np.hypot(c[0] - truth[0], c[1] - truth[1]))

        # ---- Part 1
        scenes = [S.random_outside_scene(seed * 7919 + i, camera, window) for i in range(frames)]
        det = WindowDetector(camera, window)
        det.detect(scenes[0].image)  # warm-up
        t1, errs1, wrong1 = [], [], 0
        for r in range(repeats):
            for sc in scenes:
                t0 = clock()
                obs = det.detect(sc.image)
                t1.append((clock() - t0) * 1e3)
                if r == 0 and obs is not None:
                    e = cerr(obs.center_px, sc.center_px)
                    if e > 10:
                        wrong1 += 1
                    else:
                        errs1.append(e)
        part1 = {**_stats(t1), **_err_stats(errs1, frames), "wrong": wrong1}
        # cluttered, textured frames (issue 9): entrance-aspect decoys around the box face, dim or plain
        # interiors, JPEG 50-70, noise <= 8, blur; and frames with decoys but no entrance at all
        from sitl import broad as B

        clutter = [B.part1_item(seed * 7919 + i).scene for i in range(frames)]
        empties = [B.empty_item(seed * 7919 + i).scene for i in range(frames)]
        tc, te, errs_c, wrong_c, fp = [], [], [], 0, 0
        for r in range(repeats):
            for sc in clutter + empties:
                t0 = clock()
                obs = det.detect(sc.image)
                (tc if sc.has_entrance else te).append((clock() - t0) * 1e3)
                if r == 0 and obs is not None:
                    if not sc.has_entrance:
                        fp += 1
                    elif (e := cerr(obs.center_px, sc.center_px)) > 5:
                        wrong_c += 1
                    else:
                        errs_c.append(e)
        part1_cluttered = {**_stats(tc), **_err_stats(errs_c, frames), "wrong": wrong_c,
                           "false_positives": fp, "empty_frames": frames}
        part1_no_entrance = {**_stats(te), "frames": frames, "false_positives": fp}

        # ---- Part 2
        world = S.inside_world(seed + 1000, window)
        ref = world.render(S.REFERENCE_POSE, camera=camera)
        seq = S.inside_sequence(world, frames, seed=seed, camera=camera)
        part2: dict[str, object] = {"partial_frames": sum(not s.fully_visible for s in seq)}
        # the prediction from the vehicle's motion a mission has inside (the true pose with odometry's error)
        prng = np.random.default_rng([seed, 0x9A1])
        priors = [simulated_prior(sc.corners_px, camera, window, prng) for sc in seq]
        for name, kw in (("tracked", {}), ("sift_only", {"track": False}),
                         ("dog_only", {"track": False, "features": "dog"}), ("sift_prior", {"track": False}),
                         ("auto_prior", {"track": False, "features": "auto"})):
            loc = HomographyLocator(ref.image, ref.corners_px, camera, window, **kw)
            loc.locate(seq[0].image)  # warm-up
            times, errs = [], []
            for r in range(repeats if name == "tracked" else max(1, repeats // 2)):
                loc.reset()
                for sc, prior in zip(seq, priors):
                    t0 = clock()
                    obs = loc.locate(sc.image, prior=prior if name.endswith("_prior") else None)
                    times.append((clock() - t0) * 1e3)
                    if r == 0 and obs is not None:
                        errs.append(cerr(obs.center_px, sc.center_px))
            part2[name] = {**_stats(times), **_err_stats(errs, frames)}
            if name == "tracked":
                part2[name]["matcher"] = loc.matcher_name
                part2[name]["reference_features"] = int(len(loc.ref_points))
        ref_gray = cv2.cvtColor(ref.image, cv2.COLOR_BGR2GRAY)
        times, errs = [], []
        for sc in seq:
            t0 = clock()
            gray = cv2.cvtColor(sc.image, cv2.COLOR_BGR2GRAY)
            corners = plain_locate(ref_gray, ref.corners_px, gray)
            times.append((clock() - t0) * 1e3)
            if corners is not None and np.all(np.isfinite(corners)):
                errs.append(cerr(Q.diagonal_center(corners), sc.center_px))
        part2["plain"] = {**_stats(times), **_err_stats(errs, frames)}
        plain_ms = part2["plain"]["median_ms"]
        part2["speedup"] = round(plain_ms / max(part2["tracked"]["median_ms"], 1e-6), 1)
        part2["speedup_mean"] = round(part2["plain"]["mean_ms"] / max(part2["tracked"]["mean_ms"], 1e-6), 1)
        part2["speedup_sift_only"] = round(plain_ms / max(part2["sift_only"]["median_ms"], 1e-6), 1)
        part2["speedup_dog_only"] = round(plain_ms / max(part2["dog_only"]["median_ms"], 1e-6), 1)
    finally:
        cv2.setNumThreads(threads_before)
    meets = {"part1_ms": part1["median_ms"] <= TARGETS["part1_ms"],
             "part1_cluttered_ms": part1_cluttered["median_ms"] <= TARGETS["part1_ms"],
             "part2_ms": part2["tracked"]["median_ms"] <= TARGETS["part2_ms"],
             "part2_speedup": part2["speedup"] >= TARGETS["part2_speedup"]}
    return {"image_size": [camera.width, camera.height], "threads": 1, "frames": frames, "repeats": repeats,
            "seed": seed, "opencv": cv2.__version__, "part1": part1, "part1_cluttered": part1_cluttered,
            "part1_no_entrance": part1_no_entrance, "part2": part2,
            "targets": TARGETS, "meets_targets": meets}


def run(args) -> int:
    if args.frames < 2 or args.repeats < 1:
        raise ConfigError(f"need --frames >= 2 and --repeats >= 1, got --frames {args.frames} "
                          f"--repeats {args.repeats}")
    res = measure(frames=args.frames, repeats=args.repeats, seed=args.seed)
    if args.json:
        print(json.dumps(res))
        return 0
    p1, p2 = res["part1"], res["part2"]

    def acc(d):
        if d["center_error_px_median"] is None:
            return f"found {d['found']}/{d['frames']}"
        return (f"found {d['found']}/{d['frames']}, centre error median {d['center_error_px_median']:.2f} px, "
                f"p95 {d['center_error_px_p95']:.2f} px")

    print(f"companion bench: {res['image_size'][0]}x{res['image_size'][1]}, 1 thread (its CPU time), OpenCV {res['opencv']}, "
          f"{res['frames']} frames x {res['repeats']}")
    print(f"  Part 1 detector      median {p1['median_ms']:7.2f} ms  mean {p1['mean_ms']:7.2f}  p90 "
          f"{p1['p90_ms']:7.2f}   {acc(p1)}, wrong {p1['wrong']}   (target <= {TARGETS['part1_ms']} ms)")
    pc = res["part1_cluttered"]
    print(f"  Part 1 cluttered     median {pc['median_ms']:7.2f} ms  mean {pc['mean_ms']:7.2f}  p90 "
          f"{pc['p90_ms']:7.2f}   {acc(pc)}, wrong {pc['wrong']}")
    pn = res["part1_no_entrance"]
    print(f"  Part 1 no entrance   median {pn['median_ms']:7.2f} ms  mean {pn['mean_ms']:7.2f}  p90 "
          f"{pn['p90_ms']:7.2f}   false positives {pn['false_positives']}/{pn['frames']} (decoys, no entrance)")
    for name, label in (("tracked", "Part 2 (SIFT + LK)  "), ("sift_only", "Part 2 (SIFT only)  "),
                        ("dog_only", "Part 2 (DoG + SIFT) "), ("sift_prior", "Part 2 SIFT, prior  "),
                        ("auto_prior", "Part 2 auto, prior  "), ("plain", "Part 2 plain way    ")):
        d = p2[name]
        print(f"  {label} median {d['median_ms']:7.2f} ms  mean {d['mean_ms']:7.2f}  p90 {d['p90_ms']:7.2f}   "
              f"{acc(d)}")
    print(f"  speed-up vs plain: {p2['speedup']}x (median), {p2['speedup_mean']}x (mean), SIFT only "
          f"{p2['speedup_sift_only']}x   (target <= {TARGETS['part2_ms']} ms and >= {TARGETS['part2_speedup']}x); "
          f"{p2['partial_frames']} of {res['frames']} frames partial")
    return 0
