"""Part 1's face-first stage: the opening predicted from the box face's outline and refined on its own edges.

A mixin of :class:`~companion.vision.detector.WindowDetector` (its settings and per-frame cache; see that
module's step 9): :meth:`FaceFirst._face_quads` maps each face-shaped outline to the opening by the face
plane's homography, behind a cheap region gate (:func:`~companion.vision.face.face_ring_contrast`);
:meth:`FaceFirst._refine_prior` refines a prediction on the opening's edges, and a faint one (its middle
less than ``_FAINT_STEP`` grey levels darker than the face, or not darker at all) also on the frame
projected on the colour step from the face to its middle (:func:`~companion.vision.face.colour_projection`),
each side with its own sign, its corners then polished on the frame itself.  The caller's hint (where the
entrance is expected, :meth:`FaceFirst._hint_quads`) is one more such prediction.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from companion.config import Window
from companion.errors import InvalidArgument
from companion.vision import quad as Q
from companion.vision.face import colour_projection, face_ring_contrast, face_ring_step
from companion.vision.face_lines import best_line_faces
from companion.vision.refine import Candidate, fit_shift_scale

#: The step (grey levels) a colour-projected face-first frame is scaled to, blurred (7 x 7): one colour step
#: of 5-10 levels under sensor noise of 4-6 is found by the edge search only once averaged and scaled up.
_COLOUR_STEP = 32.0
#: A face-first prediction whose middle is less darker than the face than this (grey levels) is faint: when
#: its grey refinement fails it is refined on the colour-projected frame, side by side, at most
#: ``_MAX_PROJECTED`` projections per frame.
_FAINT_STEP = 16.0
_MAX_PROJECTED = 3
#: How far (px) the grey polish of a colour-projected answer may move its corners.
_POLISH_PX = 6.0


class FaceFirst:
    """The face-first methods of :class:`~companion.vision.detector.WindowDetector`."""

    def _face_quads(self, gray: np.ndarray) -> list[np.ndarray]:
        """Openings predicted from the box face: the Canny outlines of the face's shape (the edge loop of
        the face against the room is strong even when the opening's is faint), each mapped to the opening
        by the face plane's homography (the entrance centred on the face)."""
        if self.box is None:
            return []
        fd = self._face_detector
        if fd is None:
            fd = self._face_detector = type(self)(
                self.camera, Window(self.box.width_m, self.box.height_m), polarity="either", scale=self.scale,
                min_range_m=self.min_range_m, max_range_m=self.max_range_m, max_rect_error=self.max_rect_error,
                max_candidates=8, box=None, face_check=False, fallback=False, coarse_slack_px=self.coarse_slack_px)
        face_m = self.box.face_corners_m().astype(np.float32)
        win_m = self.window.corners_m().reshape(-1, 1, 2)
        out = []
        small = self._cache.get("small") if self._cache is not None else None
        loops = fd._quads_from(self._contours(gray, "face") + self._contours(gray, "canny"))
        lines = [] if not self.face_lines or small is None else best_line_faces(  # a broken or merged loop
            self._cache["canny"], small, self.camera, self.box, self.window, scale=self.scale, known=loops,
            ranges_m=(self.min_range_m, self.max_range_m), min_contrast=self.face_first_contrast,
            small_bgr=self._small_bgr(), min_colour=self.face_first_colour)
        for k, fq in enumerate(loops + lines):
            # cheap first: an opening darker in the middle than the face around it (a panel or print of
            # the face's shape on a wall has none), before any edge search; a faint one (or none darker)
            # that differs from the face in colour is refined on the frame projected on that colour step,
            # side by side (:meth:`_colour_image`)
            step = face_ring_contrast(small, fq, self.window, self.box, scale=self.scale) if small is not None else 99.0
            grey_ok = step >= self.face_first_contrast
            if not grey_ok and ((small_bgr := self._small_bgr()) is None or np.linalg.norm(
                    face_ring_step(small_bgr, fq, self.window, self.box, scale=self.scale)) < self.face_first_colour):
                continue
            if self._grayf is not None:  # the face's own edges, to a fraction of a pixel where they hold
                fit = fd._refine(self._grayf, fq, radius=max(4, int(math.ceil(3.0 / self.scale))))
                if fit is not None and fit.support.min() >= 0.5 and np.abs(fit.corners - fq).max() <= 8.0:
                    fq = fit.corners
            hgr = cv2.getPerspectiveTransform(face_m, fq.astype(np.float32))
            q = cv2.perspectiveTransform(win_m, hgr).reshape(4, 2)
            if np.all(np.isfinite(q)) and Q.is_convex_clockwise(q):
                out.append(q)
                if k >= len(loops):
                    self._line_priors.append(q)
                if step < _FAINT_STEP:
                    self._faint_priors.append((q, fq, grey_ok))
        return out

    def _hint_quads(self) -> list[np.ndarray]:
        """The caller's hint (:meth:`~companion.vision.detector.WindowDetector.detect`'s ``hint_px``) as a
        face-first prediction, its face outline where the box geometry puts it (faint, as the face's own
        predictions, when its middle is less than ``_FAINT_STEP`` darker than that face ring)."""
        q, small = self._hint, self._cache.get("small") if self._cache is not None else None
        if q is None or self.box is None or small is None:
            return []
        hwf = cv2.getPerspectiveTransform(self.window.corners_m().astype(np.float32), q.astype(np.float32))
        fq = cv2.perspectiveTransform(self.box.face_corners_m().reshape(-1, 1, 2), hwf).reshape(4, 2)
        step = face_ring_contrast(small, fq, self.window, self.box, scale=self.scale)
        if step < _FAINT_STEP:
            self._faint_priors.append((q, fq, step >= self.face_first_contrast))
        return [q]

    def _check_hint(self, hint_px: np.ndarray) -> np.ndarray | None:
        """``hint_px`` as 4 x 2 float64 corners, or None when it cannot be the entrance in full view here
        (outside the frame, not a convex clockwise quad, of an implausible size); a malformed one is an
        error."""
        q = np.asarray(hint_px, np.float64)
        if q.shape != (4, 2) or not np.all(np.isfinite(q)):
            raise InvalidArgument(f"hint_px must be 4 x 2 finite corners (TL, TR, BR, BL), got shape {q.shape}")
        if not (Q.corners_inside(q, self.camera, self.border_px).all() and Q.is_convex_clockwise(q)
                and self._plausible_size(q)):
            return None
        return q

    def _colour_image(self, face_quad: np.ndarray, hinted: bool = False) -> np.ndarray | None:
        """The frame projected on the colour step from the face ring to the opening's middle, the opening
        the darker (:func:`~companion.vision.face.colour_projection`), or None when that step is shorter
        than ``face_first_colour``, colour is off or this frame had its ``_MAX_PROJECTED`` (the caller's hint,
        ``hinted``, has one of its own, beyond those): an opening lit
        about as the face, of another colour, has no grey contrast (a tan face, a grey-green interior) but a
        colour step of 5-10 levels.  The projection is scaled so that the step is at least ``_COLOUR_STEP``
        levels and blurred (7 x 7): under sensor noise of 4-6 levels a step of 5-10 passes the edge search's
        per-profile thresholds only so.
        A face seen at a slant shows the box's inner side wall through the opening, darker or lighter than
        its back wall, so the sides' steps may differ in sign: the refinement takes each side's own."""
        cache = self._cache if self._cache is not None else {}
        if self.face_first_colour is None or self._bgr is None or (
                not hinted and cache.get("projected", 0) >= _MAX_PROJECTED):
            return None
        cache["projected"] = cache.get("projected", 0) + (not hinted)
        return colour_projection(self._bgr, self._small_bgr(), face_quad, self.window, self.box, scale=self.scale,
                                 min_step=self.face_first_colour, step_to=_COLOUR_STEP)

    def _small_bgr(self) -> np.ndarray | None:
        """The colour frame downscaled as the grey one (cached for the frame), or None without one or
        with colour off."""
        if self._bgr is None or self.face_first_colour is None:
            return None
        cache = self._cache if self._cache is not None else {}
        small = cache.get("small_bgr")
        if small is None:
            small = cache["small_bgr"] = cv2.resize(self._bgr, None, fx=self.scale, fy=self.scale,
                                                    interpolation=cv2.INTER_AREA)
        return small

    def _refine_prior(self, grayf: np.ndarray, q: np.ndarray, radius: int) -> Candidate | None:
        """A face-first prediction ``q`` refined on the opening's edges (two sides may be faint); when that
        fails, the prediction is first moved onto them by a shift and scale fitted on all four sides at once
        (:func:`~companion.vision.refine.fit_shift_scale`, within the ``face_first_dev`` of the width it is
        held to: the face outline seen at an angle takes in the box's side wall, so the prediction lands
        4-9 px off and the faint sides' own peaks are lost in texture), then refined again, narrowly.

        Cheap first: unless three of the prediction's four sides have a mean gradient of half
        ``face_first_contrast`` somewhere within the fit's reach (a panel or print of the face's shape has
        no opening's outline in it), nothing is refined.  A faint prediction (``_FAINT_STEP``) whose grey
        refinement fails, or that has no darker middle at all, is refined on the frame projected on the
        colour step from the face to its middle (:meth:`_colour_image`), each side with its own sign."""
        faint = next((e for e in self._faint_priors if e[0] is q), None)
        cand = None
        if faint is None or faint[2]:
            cand = self._refine_prior_on(grayf, self.polarity, q, radius)
            if faint is None or cand is not None and self._accept(cand, face=False):
                return cand
        projected = self._colour_image(faint[1], hinted=q is self._hint)
        if projected is None:
            return cand
        again = self._refine_prior_on(projected, "sides", q, radius)
        if again is None:
            return cand
        again.colour = True
        if not self._accept(again, face=False):
            return again
        # the projection is blurred: its corners polished on the frame itself, each side with its own sign
        # (yaw's trapezoid is a pixel or two of edge height), kept where that passes and stays close
        polish = self._refine(grayf, again.corners, 4, lenient=True, polarity="sides", hinted=again.hinted)
        if polish is not None:
            polish.prior, polish.line_face, polish.colour = again.prior, again.line_face, True
            if self._accept(polish, face=False) and np.abs(polish.corners - again.corners).max() <= _POLISH_PX:
                return polish
        return again

    def _refine_prior_on(self, grayf: np.ndarray, polarity: str, q: np.ndarray, radius: int) -> Candidate | None:
        """:meth:`_refine_prior` on one image (grey, or colour-projected) with one polarity."""
        fit = fit_shift_scale(grayf, q, max_shift_px=max(4.0, self.face_first_dev * Q.width_px(q)), max_scale=0.07,
                              polarity=polarity, min_edge=0.5 * self.face_first_contrast)
        if fit is None:
            return None
        line_face = any(q is p for p in self._line_priors)
        hinted = q is self._hint
        cand = self._refine(grayf, q, radius, lenient=True, polarity=polarity, hinted=hinted)
        if cand is not None:
            cand.prior, cand.line_face = q, line_face
            if self._accept(cand, face=False):
                return cand
        if not self.face_first_fit or line_face:
            return cand
        again = self._refine(grayf, fit[0], radius=2, lenient=True, polarity=polarity, hinted=hinted)
        if again is None:
            return cand
        again.prior, again.line_face = q, line_face
        return again
