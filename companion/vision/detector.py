"""Part 1: the entrance detector (the paper's Segmentation, Navigation and Control sections).

The paper's pipeline, made to hold up on real frames:

1. grey, downscaled by ``scale`` (0.5: 240 x 180 for the paper's camera) with area averaging, which
   also averages sensor noise and JPEG blocks away, then a 3 x 3 Gaussian;
2. Canny (L2 gradient) and a 3 x 3 dilation that closes one-pixel gaps in the entrance outline;
3. border following (``cv2.findContours``, ``RETR_LIST`` so that the inner side of the entrance's edge
   loop is a contour of its own, free of the wall texture outside it);
4. every contour long enough to be the entrance between ``min_range_m`` and ``max_range_m``, whose
   minimum-area rectangle has about its aspect (0.55-1.5 x), is turned into
   a quad (convex hull, then ``approxPolyDP``, else the circumscribed ``approxPolyN`` quad, else the
   minimum-area rectangle: a far entrance is only ~25 x 14 px here and its rounded or bumped outline
   defeats approxPolyDP), and kept only if it is convex with sane angles, of a plausible size, and
   roughly the image of a W x H rectangle through this camera (the perspective-aware aspect test
   :func:`~companion.vision.quad.rectangle_error`, with a coarse gate that widens as
   ``coarse_slack_px`` / height: whole downscaled pixels are several per cent of a small quad's aspect);
5. each surviving quad is refined at full resolution: along each side, intensity profiles across the
   edge are sampled, the gradient peak of the expected polarity (inside darker than the frame by default,
   ``polarity="bright"`` from inside the box, ``"either"``) is located to sub-pixel precision, a line is
   fitted to each side with outlier rejection, and the corners are the intersections of adjacent lines;
   the fraction of profiles that support each side is the edge evidence;
   a rejected refinement that moved far from its coarse quad gets a second, narrower pass;
6. the consistency score (edge support of the weakest side, line residuals, rectangle error against
   :meth:`WindowDetector.rect_tolerance` = ``max_rect_error + rect_slack_px / height_px``, since refined
   corners are good to a fraction of a pixel, which on a far entrance is several per cent of aspect) is
   the ``confidence``; a candidate whose middle is light (``fill``, the centre median between the inside
   and frame levels, above ``max_fill``: a framed poster, dark frame and light middle) is rejected; the
   best candidate above ``min_confidence`` wins (the search stops at the first one above
   ``good_confidence``), otherwise ``None``: a false detection is worse than none;
7. the box face's outline (:mod:`companion.vision.face`), the dearest check, runs last: at once on a
   candidate above ``good_confidence`` (which ends the search), else on the rest in order of merit;
8. unless the Canny contours gave a candidate above ``good_confidence`` (texture or marks touching the
   outline break the edge loop; a weak candidate may be a look-alike such as a dark poster half hidden by
   the box), the same filter runs on the contours of an adaptive-threshold segmentation (regions darker,
   or brighter, than their neighbourhood) and the best of both wins (``fallback=True``); a coarse quad
   already refined is not refined again; from inside, also one global (Otsu) threshold; from outside,
   when nothing passed, Canny once more at low thresholds (``weak_canny``: an opening whose inside is lit
   about as the face shows 5-18 grey levels across its outline);
9. last, face-first (``face_first``): the box face's outline is a strong edge loop even when the opening's
   is faint, so the Canny edges closed over 5 x 5 gaps, and the plain Canny contours (where the opening's
   own edges touch the face's loop and split its inside under the wider closing), give quads of the face's
   shape; only those whose predicted opening is darker in its middle than the face around it by
   ``face_first_contrast`` (:func:`~companion.vision.face.face_ring_contrast`, two masked means: a
   face-shaped panel or print on a wall has none) go on, refined on their own edges where those hold; the face
   plane's homography puts the opening in each, and that prediction is refined on the opening's edges with
   up to two faint sides (support down to ``face_first_support``, ``face_first_contrast`` grey levels),
   then held to the prediction (``face_first_dev``, 7 % of the width), to a middle up to 0.8 of the way to
   the frame's level, and to the face outline (three sides in view at least, all of them but one found);
   when that refinement fails (the face outline seen at an angle takes in the box's side wall and puts the
   prediction 4-9 px off), the prediction is first moved onto the opening's edges by a shift and scale
   fitted on its four sides at once (:func:`~companion.vision.refine.fit_shift_scale`) and refined again,
   narrowly, under the same checks; such an answer has ``extra["face_first"]``.  A face whose edge loop
   is broken or merged is found from three straight sides (:mod:`companion.vision.face_lines`); the
   opening it predicts is refined without the fit, one faint side at most, confidence 0.6 or more.
   A faint prediction (its middle less than 16 grey levels darker than the face, or not darker at all: the
   inside lit about as the face, of another colour) is refined on the frame projected on the colour step
   from the face to its middle, scaled and blurred, each side with its own step's sign; when no face found
   by its lines has a darker middle, those whose middle differs from the face in colour are taken.  This
   stage lives in :mod:`companion.vision.face_first`;
10. the caller's hint (``detect(bgr, hint_px=...)``: in flight, the last detection carried over by the
   vehicle's motion) is refined as a face-first prediction (its face where the box geometry puts it),
   under the same checks but a rectangle test ``_HINT_RECT`` times wider, with a colour projection of its
   own beyond the frame's ``_MAX_PROJECTED``; such an answer has ``extra["hinted"]``.  It is tried in the
   last-resort stage just before the face's own predictions (9): one prediction costs less than the
   face search (on the tuning frames that only the hint finds, 14.9 ms a frame against 18.2 ms after it).

A flat printed rectangle of exactly the entrance's shape and polarity cannot be told from the opening in
one frame; everything else (other aspect ratios, sizes outside ``min_range_m``..``max_range_m``, the
other polarity, a partly visible entrance) is rejected.

Corners come back TL, TR, BR, BL; the centre is the intersection of the diagonals (the paper's moments
centre is in ``moments_center_px``); ``depth_m`` is the PnP distance (see
:func:`~companion.vision.quad.make_observation`), with Eq. 7 in ``extra["depth_width_m"]``; the yaw error
is Eq. 8 (right edge height minus left edge height, positive: yaw right).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from companion.config import PAPER_CAMERA, Box, CameraModel, Window
from companion.vision import quad as Q
from companion.vision.checks import check_bgr
from companion.vision.face import face_evidence
from companion.vision.face_first import FaceFirst
from companion.vision.observation import WindowObservation
from companion.vision.refine import Candidate, rect_tolerance, refine_quad
from companion.vision.segment import global_contours, hull_quads, threshold_contours
from companion.errors import InvalidArgument

_POLARITIES = ("dark", "bright", "either")
#: The least confidence of an answer predicted from a face found by its lines (its fourth side a guess).
_LINE_FACE_CONFIDENCE = 0.6
#: How much wider the rectangle test is for an answer refined from the caller's hint (the entrance was
#: just seen there): a far, faint opening's sides found on the colour-projected frame are 1-3 px off.
_HINT_RECT = 2.5
#: How close (a fraction of the hint's width, per corner) a candidate must be to the caller's hint to count
#: as the entrance seen before: about the odometry's error over a frame or two at the ranges of Part 1.
_HINT_NEAR = 0.3


class WindowDetector(FaceFirst):
    """Find the known rectangular entrance in a BGR frame (Part 1).

    Tuning keywords (all optional): ``polarity`` ("dark" | "bright" | "either"), ``scale`` (contour
    stage downscale, 0.5), ``canny_low``/``canny_high`` (on the downscaled, blurred image),
    ``min_range_m``/``max_range_m`` (plausible distances), ``max_rect_error`` (tolerance of the
    rectangle test, 0.12 ~ 12 % aspect error), ``min_support`` (per side), ``min_confidence``,
    ``min_contrast`` (grey levels across the outline), ``max_candidates`` (refined per segmentation),
    ``border_px`` (the whole entrance must be this far inside the image), ``refine_passes`` (1; 2 adds a
    narrower pass on the winner), ``fallback`` (adaptive-threshold segmentation when Canny finds
    nothing), ``good_confidence`` (stop searching at the first candidate this good), ``coarse_slack_px``
    (coarse rectangle gate widening, px of height), ``rect_slack_px`` (refined rectangle tolerance
    widening, px of height), ``max_fill`` (light-middle rejection), ``face_check`` / ``min_face_sides``
    / ``face_band_frac`` (the box face's outline around the opening: all sides of it in view but one, at
    least ``min_face_sides``, found in colour within ``face_band_frac`` of the face's diagonal of where
    the opening puts it), ``face_min_step`` (grey levels between the face and what lies beyond a side of
    it, over a few pixels each side of the line, for the side to count: stripes of a wall's grain or
    clutter's edges have a gradient at the line but the same surface both sides; not asked where the
    caller's hint puts the entrance), ``weak_canny`` (the last-resort Canny thresholds), ``face_first`` /
    ``face_first_contrast`` / ``face_first_support`` (the opening predicted from the face's outline when
    nothing else passed; its faint sides' least support and contrast), ``face_first_fit`` (a prediction
    whose refinement failed is moved onto the opening's edges by a fitted shift and scale and refined
    again, narrowly), ``face_first_dev`` (how far, as a fraction of its width, a face-first answer may lie
    from its prediction; the fit's shift range too), ``face_first_colour`` (the least colour step, grey
    levels, between the face and a faint face-first prediction's middle for that prediction to be refined
    on the frame projected on it; None: grey only).  Far limit: the width must fit ``max_range_m``, or
    the height (which yaw does not shrink) ``1.1 * max_range_m``.
    """

    def __init__(self, camera: CameraModel = PAPER_CAMERA, window: Window = Window(), *,
                 polarity: str = "dark", scale: float = 0.5, canny_low: float = 25.0, canny_high: float = 70.0,
                 min_range_m: float = 0.5, max_range_m: float = 4.5, max_rect_error: float = 0.06,
                 min_support: float = 0.55, min_confidence: float = 0.45, min_contrast: float = 12.0,
                 max_candidates: int | None = None, border_px: float = 1.0, refine_passes: int = 1,
                 fallback: bool = True, good_confidence: float = 0.85,
                 coarse_slack_px: float = 8.0, rect_slack_px: float = 1.5, max_fill: float = 0.5,
                 box: Box | None = Box(), face_check: bool | None = None, min_face_sides: int = 2,
                 face_band_frac: float = 0.02, face_min_step: float = 5.0,
                 weak_canny: tuple[float, float] = (10.0, 30.0),
                 face_first: bool = True, face_first_contrast: float = 4.0,
                 face_first_support: float = 0.2, face_first_fit: bool = True,
                 face_first_dev: float = 0.07, face_lines: bool = True,
                 face_first_colour: float | None = 5.0) -> None:
        if polarity not in _POLARITIES:
            raise InvalidArgument(f"polarity must be one of {_POLARITIES}, got {polarity!r}")
        if not 0.1 <= scale <= 1.0:
            raise InvalidArgument(f"scale must be in 0.1..1, got {scale!r}")
        if not 0 < min_range_m < max_range_m:
            raise InvalidArgument("need 0 < min_range_m < max_range_m")
        self.camera, self.window = camera, window
        self.polarity = polarity
        self.scale = float(scale)
        self.canny_low, self.canny_high = float(canny_low), float(canny_high)
        self.min_range_m, self.max_range_m = float(min_range_m), float(max_range_m)
        self.max_rect_error = float(max_rect_error)
        self.min_support = float(min_support)
        self.min_confidence = float(min_confidence)
        self.min_contrast = float(min_contrast)
        # refined per segmentation, best coarse fit first: from outside 4 (3 lost nothing on the tuning
        # sets; the rest are decoys that cost a refinement each), from inside 6
        self.max_candidates = int(max_candidates if max_candidates is not None
                                  else 4 if polarity == "dark" else 6)
        self.border_px = float(border_px)
        self.refine_passes = int(refine_passes)
        self.fallback = bool(fallback)
        self.good_confidence = float(good_confidence)
        self.coarse_slack_px = float(coarse_slack_px)
        self.rect_slack_px = float(rect_slack_px)
        self.max_fill = float(max_fill)
        # a hole in a box face: the face's outline where the box geometry puts it (outside views only by
        # default; from inside, the face's edges are the box's inner corners, mostly out of frame)
        self.box = box
        self.face_check = (polarity == "dark") if face_check is None else bool(face_check)
        if self.face_check and box is None:
            raise InvalidArgument("face_check needs the box geometry (box=Box(...))")
        self.min_face_sides = int(min_face_sides)
        self.face_band_frac = float(face_band_frac)
        self.face_min_step = float(face_min_step)
        self.weak_canny = (float(weak_canny[0]), float(weak_canny[1]))
        self._bgr: np.ndarray | None = None
        # the segmentations tried in turn; the global threshold is for an opening seen from inside, split by
        # the horizon through it (from outside it found nothing the others did not)
        self._methods = ("canny", "threshold") if polarity == "dark" else ("canny", "threshold", "global")
        # when nothing passed: Canny at low thresholds (an opening whose inside is about as bright as the
        # face, lit like the room, has 5-18 grey levels of contrast; the usual thresholds see none of it)
        # and then face-first: the box face's outline (a strong edge loop of the face's shape) predicts the
        # opening, refined on its own faint edges and held to the prediction and to the whole face outline
        self._last_resort: tuple[str, ...] = ("weak",) if polarity == "dark" else ()
        if polarity == "dark" and self.face_check and face_first:
            self._last_resort += ("face",)
        self._face_detector: WindowDetector | None = None
        self._cache: dict | None = None
        self._line_priors: list[np.ndarray] = []  # face-first predictions from a face's lines, this frame
        self.face_first_contrast = float(face_first_contrast)
        self.face_first_support = float(face_first_support)
        self.face_first_fit = bool(face_first_fit)
        self.face_first_dev = float(face_first_dev)
        self.face_lines = bool(face_lines)
        if face_first_colour is not None and not face_first_colour > 0:
            raise InvalidArgument(f"face_first_colour must be None or > 0, got {face_first_colour!r}")
        self.face_first_colour = None if face_first_colour is None else float(face_first_colour)
        # faint face-first predictions: (prediction, its face outline, whether its grey step allows the grey
        # refinement), refined on the colour-projected frame when that fails (:meth:`_refine_prior`)
        self._faint_priors: list[tuple[np.ndarray, np.ndarray, bool]] = []
        self._grayf: np.ndarray | None = None
        self._hint: np.ndarray | None = None  # this frame's expected entrance (detect's hint_px)
        self._kernel = np.ones((3, 3), np.uint8)
        self._kernel5 = np.ones((5, 5), np.uint8)
        # shortest outline (in downscaled px) of an entrance at max range, with a margin for tilt
        w_min = camera.fx * window.width_m / self.max_range_m * self.scale
        h_min = camera.fy * window.height_m / self.max_range_m * self.scale
        self._min_len = int(1.4 * (w_min + h_min))
        w_max = camera.fx * window.width_m / self.min_range_m * self.scale
        h_max = camera.fy * window.height_m / self.min_range_m * self.scale
        self._max_len = int(2.6 * (w_max + h_max)) + 16
        self._min_area = 0.6 * w_min * h_min
        # adaptive-threshold block: about the height of the entrance at 1.5 m (downscaled px)
        self._block = max(15, int(camera.fy * window.height_m / 1.5 * self.scale))
        self._blocks = [int(2 * (self._block // 2) + 1)]
        if polarity != "dark":
            # from inside the box the opening is close (0.5-1 m) and big: a block about twice its height
            # there takes it in whole (the smaller one sees only its rim)
            near = int(2 * camera.fy * window.height_m / 0.8 * self.scale)
            self._blocks.append(int(2 * (near // 2) + 1))
        self._max_area = 1.3 * w_max * h_max
        self._aspect_lo, self._aspect_hi = 0.55 * window.aspect, 1.5 * window.aspect

    # ------------------------------------------------------------------------------------------
    def detect(self, bgr: np.ndarray, hint_px: np.ndarray | None = None) -> WindowObservation | None:
        """The entrance in ``bgr`` (H x W x 3 uint8, the camera's size), or None if it is not in view.

        ``hint_px``: where the entrance is expected (4 x 2 corners TL, TR, BR, BL, px; e.g. the last
        detection carried over by the vehicle's motion, :meth:`companion.vision.exit.OpeningMemory.
        entrance_corners_px`); when the contour stages found nothing, it is refined as a face-first
        prediction, before the face's own, under the same checks (an answer from it has ``extra["hinted"]``)."""
        img = check_bgr(bgr, self.camera)
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        grayf = gray.astype(np.float32)
        self._bgr = img
        self._hint = None if hint_px is None else self._check_hint(hint_px)
        try:
            found = self._search(gray, grayf, 1, best_only=True)
        finally:
            self._bgr = None
            self._hint = None
        if not found:
            return None
        best = found[0]
        if self.refine_passes > 1:  # a final, narrower pass on the winner only
            fine = self._refine(grayf, best.corners, radius=2)
            if fine is not None and self._accept(fine):
                best = fine
        return Q.make_observation(
            best.corners, self.camera, self.window, source="contour", confidence=best.confidence,
            partial=False,
            extra={"support_min": float(best.support.min()), "edge_residual_px": best.residual_px,
                   "rect_error": best.rect_error, "contrast": best.contrast,
                   **({"face_first": 1.0} if best.prior is not None else {}),
                   **({"colour": 1.0} if best.colour else {}),
                   **({"hinted": 1.0} if best.hinted else {}),
                   **({"face_sides": float(best.face.supported), "face_sides_visible": float(best.face.visible)}
                      if best.face is not None else {})})

    # ------------------------------------------------------------------------------------------
    def coarse_quads(self, gray: np.ndarray, method: str = "canny") -> list[np.ndarray]:
        """Quads (full-resolution pixels, TL, TR, BR, BL) before refinement.

        ``method="canny"``: the paper's Canny + border following.  ``method="threshold"``: the fallback
        segmentation, contours of the regions darker (or brighter, by polarity) than their
        neighbourhood (adaptive mean threshold), which survives texture that breaks the edge loop.
        ``method="weak"``: Canny at ``weak_canny`` thresholds, the last resort from outside when nothing
        else passed (a low-contrast opening, its inside lit about as the face).  ``method="global"``: the
        last fallback from inside, one Otsu threshold over the frame, for an opening whose
        inside is split in two by a strong edge (the horizon seen through it).
        """
        if method == "face":
            return self._face_quads(gray)
        if method == "hint":
            return self._hint_quads()
        return self._quads_from(self._contours(gray, method))

    def _contours(self, gray: np.ndarray, method: str) -> list[np.ndarray]:
        """The outlines of one segmentation of ``gray`` (downscaled px); cached for the frame being
        searched (the face-first last resort reuses the Canny ones)."""
        cache = self._cache
        if cache is not None and method in cache:
            return cache[method]
        s = self.scale
        small = cache.get("small") if cache is not None else None
        if small is None:
            small = gray if s == 1.0 else cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
            small = cv2.GaussianBlur(small, (3, 3), 0)
            if cache is not None:
                cache["small"] = small
        if method in ("canny", "weak"):
            lo_t, hi_t = (self.canny_low, self.canny_high) if method == "canny" else self.weak_canny
            edges = cv2.Canny(small, lo_t, hi_t, L2gradient=True)
            if cache is not None:
                cache[method + "_edges"] = edges
            edges = cv2.dilate(edges, self._kernel)
            contours = list(cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)[0])
        elif method == "face":
            # the box face's outline: the Canny edges closed over wider gaps (where the stand or a print
            # on the wall meets the face, the face's edge loop breaks and its inside leaks into the room)
            edges = cache.get("canny_edges") if cache is not None else None
            if edges is None:
                edges = cv2.Canny(small, self.canny_low, self.canny_high, L2gradient=True)
            edges = cv2.dilate(edges, self._kernel5)
            contours = list(cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)[0])
        elif method == "global":
            contours = global_contours(small, self.polarity, self._kernel)
        else:
            contours = threshold_contours(small, self.polarity, self._blocks, self.min_contrast, self._kernel)
        if cache is not None:
            cache[method] = contours
        return contours

    def _quads_from(self, contours: list[np.ndarray]) -> list[np.ndarray]:
        """The coarse quads (full-resolution px, TL, TR, BR, BL) of the outlines that may be the window:
        length, area and aspect in range, at most ``max_candidates``, best rectangle fit first."""
        s = self.scale
        lo, hi = self._min_len, self._max_len
        quads: list[tuple[float, np.ndarray]] = []
        bw_lo = self._min_len / 3.0
        for c in contours:
            n = len(c)
            if n < lo or n > hi:
                continue
            _, _, bw, bh = cv2.boundingRect(c)
            if bw < bw_lo or bh < 3:
                continue
            hull = cv2.convexHull(c)
            area = cv2.contourArea(hull)
            if area < self._min_area or area > self._max_area:
                continue
            # the outline's own aspect (minimum-area rectangle): the entrance's under any plausible view
            # (1.5-1.8 at +-15 deg; wider bounds for steeper views and small, dilated outlines)
            _, (rw, rh), _ = cv2.minAreaRect(hull)
            if not self._aspect_lo * min(rw, rh) <= max(rw, rh) <= self._aspect_hi * min(rw, rh):
                continue
            # up to three quads per outline (see segment.hull_quads), until one passes the coarse gate well
            for approx in hull_quads(hull, area):
                # in plain floats: numpy's per-call cost on four points was most of this loop's time
                quad = Q.order_corner_list([((x + 0.5) / s - 0.5, (y + 0.5) / s - 0.5) for x, y in approx.tolist()])
                if not Q.plausible_size(quad, self.camera, self.window, 0.8 * self.min_range_m,
                                        1.25 * self.max_range_m):
                    continue
                if not Q.quad_shape_ok(quad, 40.0, 140.0, 4.0):
                    continue
                err = Q.rectangle_error(quad, self.camera, self.window)
                # the coarse corners are whole pixels of the downscaled image: on a small (far) entrance
                # one pixel is several per cent of aspect, so the coarse gate widens with 1 / size (the
                # refined corners are held to :meth:`rect_tolerance` in :meth:`_accept`)
                if err > 2.0 * self.max_rect_error + self.coarse_slack_px / max(3.0, bh):
                    continue
                quads.append((err, np.array(quad)))
                if err <= 2.0 * self.max_rect_error:
                    break  # good enough: no need for the second quad of this outline
        quads.sort(key=lambda q: q[0])
        kept: list[np.ndarray] = []
        for _, q in quads:  # drop near-duplicates (the refinement converges from either)
            if any(np.abs(k - q).max() < 5.0 for k in kept):
                continue
            kept.append(q)
            if len(kept) >= self.max_candidates:
                break
        return kept

    def candidates(self, gray: np.ndarray, grayf: np.ndarray | None = None,
                   passes: int | None = None) -> list[Candidate]:
        """Refined candidates that pass every check in a grey frame (the camera's size)."""
        return self._search(gray, grayf, passes, best_only=False)

    def _search(self, gray: np.ndarray, grayf: np.ndarray | None, passes: int | None,
                best_only: bool) -> list[Candidate]:
        """The candidates that pass every check; with ``best_only`` only the best of them (highest
        confidence, then widest), found with as few face checks as possible.

        The face check is the dearest, so it runs last: on a candidate good enough to end the search at
        once, else on the others in order of merit when the segmentations are done.  A coarse quad that an
        earlier segmentation already gave (the same outline) is not refined again."""
        grayf = gray.astype(np.float32) if grayf is None else grayf
        self._grayf = grayf
        self._cache = {}
        self._line_priors = []
        self._faint_priors = []
        try:
            return self._search_stages(gray, grayf, self.refine_passes if passes is None else passes, best_only)
        finally:
            self._cache = None

    def _search_stages(self, gray: np.ndarray, grayf: np.ndarray, passes: int,
                       best_only: bool) -> list[Candidate]:
        pending: list[Candidate] = []
        tried: list[np.ndarray] = []
        last = self._last_resort
        if self._hint is not None and "face" in last:
            # the caller's hint before the face's own predictions: one prediction where the entrance was,
            # against the face search's colour projections (about 20 ms a frame on a colour-only entrance)
            k = last.index("face")
            last = last[:k] + ("hint",) + last[k:]
        for stage in (self._methods, last):
            for method in stage:
                prior = method in ("face", "hint")
                faced: list[np.ndarray] = []
                for q in self.coarse_quads(gray, method):
                    # a prediction from the face is held to other checks: refined even where a contour was
                    seen = faced if prior else tried
                    if any(np.abs(t - q).max() < 3.0 for t in seen):
                        continue
                    seen.append(q)
                    radius = max(4, int(math.ceil(3.0 / self.scale)))
                    cand = self._refine_prior(grayf, q, radius) if prior else self._refine(grayf, q, radius)
                    ok = None  # _accept(cand, face=False), once asked (it has no side effects)
                    if cand is not None and not prior and (passes > 1 or not (ok := self._accept(cand, face=False))
                                                           and self._worth_again(cand, q)):
                        # a second, narrower pass from the refined corners (which may have moved by a few
                        # pixels from a coarse quad that a mark or a rounded corner pulled off)
                        again = self._refine(grayf, cand.corners, radius=3 if passes == 1 else 2)
                        if again is not None:
                            cand, ok = again, None
                    if cand is None or not (self._accept(cand, face=False) if ok is None else ok):
                        continue
                    if cand.confidence >= self.good_confidence and self._face_ok(cand):
                        return [cand] if best_only else [*self._faced(pending), cand]
                    pending.append(cand)
                # the segmentation runs too unless the edges already gave a good candidate: a weak one may
                # be a look-alike (say a dark poster half hidden by the box) while the opening's own edge
                # loop was broken by the marks inside it
                if not self.fallback:
                    return self._ranked(pending, best_only)
            if best_only:
                out = self._ranked(pending, True)
                if out:
                    return out
                pending = []  # every one failed its face check: the last resort only when nothing passed
        return self._ranked(pending, best_only)

    def _ranked(self, pending: list[Candidate], best_only: bool) -> list[Candidate]:
        """The face-checked candidates, best (highest confidence, then widest) first."""
        pending.sort(key=lambda c: (c.confidence, Q.width_px(c.corners)), reverse=True)
        out = []
        for cand in self._faced(pending):
            out.append(cand)
            if best_only:
                break
        return out

    def _faced(self, cands: list[Candidate]):
        """Those of ``cands`` whose box face checks out (one check per distinct quad)."""
        failed: list[np.ndarray] = []
        for c in cands:
            if any(np.abs(f - c.corners).max() < 1.5 for f in failed):
                continue
            if self._face_ok(c):
                yield c
            else:
                failed.append(c.corners)

    # ------------------------------------------------------------------------------------------
    def rect_tolerance(self, corners: np.ndarray, hinted: bool = False) -> float:
        """Allowed rectangle error for a quad (:func:`~companion.vision.refine.rect_tolerance`); for one
        refined from the caller's hint ``_HINT_RECT`` times wider."""
        return rect_tolerance(corners, self._max_rect_error(hinted), self.rect_slack_px)

    def _max_rect_error(self, hinted: bool) -> float:
        return self.max_rect_error * (_HINT_RECT if hinted else 1.0)

    def _worth_again(self, c: Candidate, q: np.ndarray) -> bool:
        """A rejected first refinement that moved well away from its coarse quad and came close to the
        rectangle: a second pass from its corners may settle it."""
        return (np.abs(c.corners - q).max() > 2.0 and c.support.min() >= 0.5 * self.min_support
                and c.rect_error <= 3.0 * self.rect_tolerance(c.corners))

    def _plausible_size(self, corners: np.ndarray) -> bool:
        """:func:`~companion.vision.quad.plausible_size_or_height` within this detector's range."""
        return Q.plausible_size_or_height(corners, self.camera, self.window, self.min_range_m, self.max_range_m)

    def _accept(self, c: Candidate, face: bool = True) -> bool:
        """Every check on a refined candidate; the box face's last, and only with ``face``.

        A face-first candidate (``c.prior``: predicted from the face's outline) may have one faint side
        (support down to ``face_first_support``) and ``face_first_contrast`` grey levels, but must lie
        where the face put it and have the whole face outline around it (:meth:`_face_ok`)."""
        if c.prior is not None:
            sup = np.sort(c.support)
            if sup[0] < self.face_first_support or sup[2] < self.min_support:
                return False
            if np.abs(c.corners - c.prior).max() > max(4.0, self.face_first_dev * Q.width_px(c.prior)):
                return False
            # from a face found by its lines (its fourth side a guess): one faint side at most, and sure
            if c.line_face and (sup[1] < self.min_support or c.confidence < _LINE_FACE_CONFIDENCE):
                return False
        elif c.support.min() < self.min_support:
            return False
        if c.rect_error > self.rect_tolerance(c.corners, c.hinted):
            return False
        if not c.fill <= (self.max_fill if c.prior is None else 0.8):  # light middle: a framed poster
            return False
        if abs(c.contrast) < (self.min_contrast if c.prior is None else self.face_first_contrast):
            return False
        if self.polarity == "dark" and c.contrast <= 0 or self.polarity == "bright" and c.contrast >= 0:
            return False
        if not Q.quad_shape_ok(c.corners, 45.0, 135.0, 6.0):
            return False
        if not self._plausible_size(c.corners):
            return False
        if not Q.corners_inside(c.corners, self.camera, self.border_px).all():
            return False
        if c.confidence < self.min_confidence:
            return False
        return not face or self._face_ok(c)

    def _face_ok(self, c: Candidate) -> bool:
        """The box face around the candidate checks out (or is not checked); its evidence in ``c.face``."""
        if not self.face_check or self._grayf is None:
            return True
        if c.face is None:
            # a face-first answer's face outline is an edge loop or three straight sides already: its sides
            # may be checked half by half (what lies beyond a side may change along it)
            c.face = face_evidence(self._grayf if self._bgr is None else self._bgr, c.corners, self.window,
                                   self.box, band_frac=self.face_band_frac, halves=c.prior is not None,
                                   min_step=self.face_min_step)
        # where the caller's hint puts the entrance (seen in the frames before), a face is held by its
        # outline's edges alone: the region test guards the first sight of the entrance against a decoy
        by_edges = self._near_hint(c.corners)  # a hinted candidate too: _accept held it near the hint
        if c.prior is not None:  # face-first: every side of the face in view, at least three
            found = c.face.edges if by_edges else c.face.supported
            return c.face.visible >= 3 and found >= c.face.visible - 1
        return c.face.ok(self.min_face_sides, edges=by_edges)

    def _near_hint(self, corners: np.ndarray) -> bool:
        """``corners`` lie where this frame's hint puts the entrance (within ``_HINT_NEAR`` of its width)."""
        q = self._hint
        return q is not None and float(np.abs(corners - q).max()) <= _HINT_NEAR * Q.width_px(q)

    def _refine(self, grayf: np.ndarray, quad: np.ndarray, radius: int, lenient: bool = False,
                polarity: str | None = None, hinted: bool = False) -> Candidate | None:
        """:func:`~companion.vision.refine.refine_quad` with this detector's settings; ``lenient`` (a quad
        predicted from the box face): two sides may be as faint as ``face_first_support``; ``hinted`` (the
        caller's hint): the rectangle test ``_HINT_RECT`` times wider."""
        cand = refine_quad(grayf, quad, radius, camera=self.camera, window=self.window,
                           polarity=self.polarity if polarity is None else polarity,
                           min_contrast=self.min_contrast, min_support=self.min_support,
                           max_rect_error=self._max_rect_error(hinted),
                           rect_slack_px=self.rect_slack_px,
                           weak_support=self.face_first_support if lenient else None)
        if cand is not None:
            cand.hinted = hinted
        return cand
