"""Part 2: the exit locator (the paper's Homography section), made fast and careful.

The paper: SIFT on a reference image of the exit and on the live frame, kNN matching, the closest pairs
kept, a RANSAC homography, the reference contour of the opening transformed into the live frame, its
centre.  Here:

* the reference is described **once**: SIFT on the grey reference downscaled by ``scale``, with the
  opening itself masked out (what is seen through it is not on the wall's plane and would break the
  homography) and a margin around it; keypoints are scaled back to full-resolution pixels;
* live frames are downscaled by the same ``scale`` (area averaging), SIFT-described (``nfeatures``
  strongest), matched with kNN k=2 (brute force L2 for small sets, FLANN KD-tree for large ones) and the
  Lowe ratio test, and the homography is fitted with ``cv2.USAC_MAGSAC`` (or RANSAC);
* ``features="dog"`` describes the reference and the frames with :mod:`companion.vision.features`
  instead of OpenCV's SIFT detector: DoG keypoints from the image's own resolution (no 2x upsampling,
  which is most of SIFT's time), a grid-bucketed budget, upright SIFT descriptors; about 40 % less time
  per frame for 2-3 % fewer frames found on the tuning sets when a frame is located alone.
  ``features="auto"`` uses OpenCV's SIFT on a frame located alone and the DoG features on a frame with a
  prior, whose guided matches make up for their fewer points (as many found on the tuning sets, a third
  less time) but not always for their distinctiveness (one confident wrong answer on a held-out test
  frame): the option, not the default;
* optionally (``guided=True``), given a prior, matches are guided by it (:mod:`companion.vision.guided`:
  each frame feature matched among the reference features the prediction puts near it, beside the plain
  ratio test's): +3 found of 400 tuning frames, none of 600 more, and 2 more wrong answers there, so off;
* the inliers must pin the answer (:func:`projection_spread`: the 1-sigma of the projected centre and
  of the opening's scale from the fit's covariance, reported as ``extra["center_sigma_px"]`` /
  ``extra["depth_sigma"]``): a fit to matches bunched in one corner of the wall is refused;
* optionally (``roi=True``) SIFT runs on a crop around the last projected quad, with a fallback to the
  full frame when that fails;
* optionally (``track=True``, the default) the inlier points are tracked with pyramidal Lucas-Kanade
  between SIFT key frames (every ``keyframe_interval`` frames, or sooner when tracking weakens); each
  tracked point keeps its reference position, so every homography is still reference -> live frame and
  no error accumulates from frame to frame;
* every image SIFT sees is contrast-normalised (CLAHE), so a dim, plainly textured wall keeps its few
  blotches and shapes above SIFT's contrast threshold; a reference short of features
  (fewer than ``min_ref_features``, default 6) is described at full resolution with a lower threshold (the
  live frames follow; on the tuning sets a higher bar cost 40 % more time for no more found frames);
  the opening is masked out of the reference *shrunk* by ``-mask_margin_px``, so the features on the
  opening's own corners and edges (on the wall's plane, the best a plain wall has) are kept;
* **every homography is validated** before it is trusted (:func:`check_homography`): enough inliers and
  inlier ratio, median reprojection error, orientation-preserving ``det(H[:2,:2])`` within bounds, the
  condition number of H in normalised coordinates, and a convex, clockwise, non-degenerate projected
  quad of plausible size and angles that is the image of the W x H entrance through this camera, whose
  sides in view lie on edges of the frame (``edge_check``: gradient profiles across each side, see
  :func:`~companion.vision.face.side_support`; at least half of the sides in view).  Between
  ``min_inliers_strong`` and ``min_inliers`` inliers an answer needs strong geometry as well (rectangle
  error <= 0.1, median residual <= 1.2 px, a side in view on an edge).  On any failure the answer is
  ``None``, never a guess;
* the reference corners projected into the frame give the centre (diagonal intersection), the depth
  (PnP, and Eq. 7 in ``extra``) and Eq. 8, also when part of the opening is outside the frame
  (``partial=True``).

:func:`plain_locate` is the paper's plain way (SIFT on both images every frame), kept for the benchmark.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from companion.config import PAPER_CAMERA, CameraModel, Window
from companion.errors import InvalidArgument, VisionInputError
from companion.vision import quad as Q
from companion.vision.checks import check_bgr, check_corners, check_quad
from companion.vision.face import side_support
from companion.vision.features import DOG_SETTINGS, FeatureSettings, describe
from companion.vision.guided import guided_matches, predicted_homography
from companion.vision.homography_checks import HomographyCheck, check_homography, projected_quad_ok, projection_spread
from companion.vision.observation import WindowObservation
from companion.vision.track import OpeningPrior, refine_on_edges, wall_points

_METHODS = {"magsac": cv2.USAC_MAGSAC, "ransac": cv2.RANSAC, "usac": cv2.USAC_DEFAULT}


def _to_gray(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


def _down(gray: np.ndarray, scale: float) -> np.ndarray:
    if scale == 1.0:
        return gray
    return cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)


def _kp_full(kps, scale: float, offset=(0.0, 0.0)) -> np.ndarray:
    """Keypoint coordinates of a downscaled (and cropped) image back in full-resolution pixels."""
    if not kps:
        return np.zeros((0, 2), np.float64)
    p = np.array([k.pt for k in kps], dtype=np.float64)
    p[:, 0] += offset[0]
    p[:, 1] += offset[1]
    return (p + 0.5) / scale - 0.5


class HomographyLocator:
    """Locate the exit in live frames from a reference image of it (Part 2).

    ``reference_corners_px``: 4 x 2, TL, TR, BR, BL of the opening in ``reference_bgr``.

    Tuning keywords: ``scale`` (0.5: SIFT on 240 x 180), ``nfeatures`` (live frame), ``ref_nfeatures``,
    ``contrast_threshold``, ``n_octave_layers``, ``features`` ("auto" | "sift" | "dog") and ``dog`` (the budget
    and layers of the DoG features), ``max_center_sigma_px`` / ``max_depth_sigma`` (the spread gate;
    None: 5 px and 5 % for "dog", 2.8 px for "sift"), ``ratio`` (Lowe, 0.75), ``method`` ("magsac" | "ransac" |
    "usac"), ``reproj_threshold_px`` (full-res px), ``min_inliers``, ``min_inlier_ratio``,
    ``max_median_error_px``, ``det_range``, ``max_condition``, ``max_rect_error``, ``mask_margin_px``
    (around the opening in the reference), ``matcher`` ("auto" | "bf" | "flann"; auto = BF up to
    ``flann_above`` reference descriptors), ``roi`` / ``roi_margin`` (crop around the last quad, as a
    fraction of its size), ``track`` / ``keyframe_interval`` / ``min_track_points`` (Lucas-Kanade between
    SIFT frames), ``guided`` / ``guided_sigmas`` / ``guided_max_px`` / ``guided_ratio`` / ``guided_refine_px``
    (matching guided by a prior: gate radius in the prior's sigmas and at most so many px, the ratio
    test's ratio there, the gate around the matches' common shift).
    """

    def __init__(self, reference_bgr: np.ndarray, reference_corners_px: np.ndarray,
                 camera: CameraModel = PAPER_CAMERA, window: Window = Window(), *, scale: float = 0.5,
                 nfeatures: int = 400, ref_nfeatures: int = 600, contrast_threshold: float = 0.03,
                 n_octave_layers: int = 3, ratio: float = 0.75, method: str = "magsac",
                 reproj_threshold_px: float = 3.0, min_inliers: int = 10, min_inlier_ratio: float = 0.3,
                 max_median_error_px: float = 2.0, det_range: tuple[float, float] = (0.1, 10.0),
                 max_condition: float = 1e4, max_rect_error: float = 0.3, mask_margin_px: float = -2.0,
                 matcher: str = "auto", flann_above: int = 1500, roi: bool = False, roi_margin: float = 0.6,
                 track: bool = True, keyframe_interval: int = 6, min_track_points: int = 30,
                 max_track_points: int = 120, normalise: bool = True, min_ref_features: int = 6,
                 min_inliers_strong: int = 6, edge_check: bool = True, verify_below: int = 20,
                 verify_px: float = 4.0, features: str = "sift", dog: FeatureSettings = DOG_SETTINGS,
                 max_center_sigma_px: float | None = None, max_depth_sigma: float | None = None,
                 guided: bool = False, guided_sigmas: float = 2.5, guided_max_px: float = 120.0,
                 guided_ratio: float = 0.8, guided_refine_px: float = 15.0) -> None:
        ref = check_bgr(reference_bgr, camera, what="reference image")
        corners = check_corners(reference_corners_px, what="reference_corners_px")
        if not 0.1 <= scale <= 1.0:
            raise InvalidArgument(f"scale must be in 0.1..1, got {scale!r}")
        if method not in _METHODS:
            raise InvalidArgument(f"method must be one of {sorted(_METHODS)}, got {method!r}")
        if features not in ("auto", "dog", "sift"):
            raise InvalidArgument(f"features must be 'auto', 'dog' or 'sift', got {features!r}")
        self.features = features
        # "auto": OpenCV's SIFT on a frame located alone, the DoG features on a frame with a prior (the
        # guided matches make up for their fewer points: as many frames found on the tuning sets, 0 wrong,
        # a third less time per frame)
        kinds = {"alone": "sift" if features == "auto" else features,
                 "prior": "dog" if features == "auto" else features}
        self._compute_sift = cv2.SIFT_create(nOctaveLayers=int(dog.n_octave_layers))
        if matcher not in ("auto", "bf", "flann"):
            raise InvalidArgument(f"matcher must be 'auto', 'bf' or 'flann', got {matcher!r}")
        self.camera, self.window = camera, window
        self.reference_corners = Q.order_corners(corners)  # TL, TR, BR, BL whatever order was given
        check_quad(self.reference_corners, ref.shape[1], ref.shape[0], what="reference_corners_px")
        self.scale = float(scale)
        self.ratio = float(ratio)
        self.method = _METHODS[method]
        self.reproj_threshold_px = float(reproj_threshold_px)
        self.min_inliers, self.min_inlier_ratio = int(min_inliers), float(min_inlier_ratio)
        self.max_median_error_px = float(max_median_error_px)
        self.det_range = (float(det_range[0]), float(det_range[1]))
        self.max_condition = float(max_condition)
        self.max_rect_error = float(max_rect_error)
        self.roi, self.roi_margin = bool(roi), float(roi_margin)
        self.track, self.keyframe_interval = bool(track), max(1, int(keyframe_interval))
        self.min_track_points, self.max_track_points = int(min_track_points), int(max_track_points)
        self.min_inliers_strong = min(int(min_inliers_strong), self.min_inliers)
        self.edge_check = bool(edge_check)
        self.verify_below, self.verify_px = int(verify_below), float(verify_px)
        self.guided, self.guided_sigmas, self.guided_max_px = bool(guided), float(guided_sigmas), float(guided_max_px)
        self.guided_ratio, self.guided_refine_px = float(guided_ratio), float(guided_refine_px)
        self._guide: tuple[np.ndarray, float] | None = None
        # contrast normalisation (CLAHE) of every image SIFT sees: a dim, plain interior keeps its few
        # blotches and shapes at a contrast SIFT's threshold lets through
        self._clahe = cv2.createCLAHE(clipLimit=2.5, tileGridSize=(4, 4)) if normalise else None
        gray_ref = _to_gray(ref)
        self._refs: dict[str, _Features] = {}
        for kind in dict.fromkeys(kinds.values()):  # the DoG features: their own budget and scale sampling
            n_live, layers = (dog.nfeatures, dog.n_octave_layers) if kind == "dog" else (nfeatures, n_octave_layers)
            try:
                self._refs[kind] = self._reference_features(kind, gray_ref, float(scale), mask_margin_px, int(n_live),
                                                            int(ref_nfeatures), int(layers), float(contrast_threshold),
                                                            int(min_ref_features), matcher, int(flann_above))
            except VisionInputError:
                if kind == kinds["alone"]:
                    raise
        if kinds["prior"] not in self._refs:  # a reference too plain for the DoG features: SIFT with a prior too
            kinds["prior"] = kinds["alone"]
        self._ref_for = {use: self._refs[kind] for use, kind in kinds.items()}
        # the spread gate (projection_spread), tuned per kind on the tuning sets: the DoG features, whose
        # fewer inliers let a homography extrapolate, 5 px and 5 % (4 of 6 wrong answers removed for 5 right
        # ones), with a prior 3.5 px (their one wrong answer of 400 tuning frames sat at 4.7 px; no right one
        # lost); OpenCV's SIFT 2.8 px, no depth gate (its one wrong answer there, 25 inliers, sat at 2.9 px;
        # with the motion prior the edges recover the frames it rejects: no frame lost)
        self._gates = {}
        for use, kind in kinds.items():
            c_gate = (5.0 if use == "alone" else 3.5) if kind == "dog" else 2.8
            self._gates[use] = (float(max_center_sigma_px if max_center_sigma_px is not None else c_gate),
                                float(max_depth_sigma if max_depth_sigma is not None
                                      else (0.05 if kind == "dog" else math.inf)))
        self.max_center_sigma_px, self.max_depth_sigma = self._gates["alone"]
        self._ref = self._ref_for["alone"]
        self.scale = self._ref.scale
        self.ref_points, self.ref_desc, self.matcher_name = self._ref.points, self._ref.desc, self._ref.matcher_name
        self._gray: np.ndarray | None = None
        self.reset()

    def _reference_features(self, kind: str, gray_ref: np.ndarray, scale: float, margin_px: float, nfeatures: int,
                            ref_nfeatures: int, layers: int, contrast: float, min_ref_features: int, matcher: str,
                            flann_above: int) -> "_Features":
        kps, desc = self._describe_reference(kind, gray_ref, scale, margin_px, ref_nfeatures, layers, contrast)
        n_feat = 0 if desc is None else len(kps)
        if n_feat < min_ref_features and scale < 1.0:
            # short of texture at this scale: the full resolution and a lower contrast threshold (the live
            # frames follow: same scale, same budget per pixel)
            k2, d2 = self._describe_reference(kind, gray_ref, 1.0, margin_px, 2 * ref_nfeatures, layers, contrast / 2)
            if d2 is not None and len(k2) > n_feat:
                kps, desc, n_feat = k2, d2, len(k2)
                scale, nfeatures, contrast = 1.0, 2 * nfeatures, contrast / 2
        if desc is None or n_feat < self.min_inliers_strong:
            raise VisionInputError(
                f"the reference image has only {n_feat} usable SIFT features on the wall around the opening; "
                f"at least {self.min_inliers_strong} are needed (more texture or light)")
        use_flann = matcher == "flann" or (matcher == "auto" and n_feat > flann_above)
        d = desc.astype(np.float32)
        m = None  # exact: brute force by one matrix product (ratio_pairs)
        if use_flann:
            m = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 32})
            m.add([d])
            m.train()
        if kind == "dog":
            live = FeatureSettings(nfeatures=nfeatures, contrast_threshold=contrast, n_octave_layers=layers)
        else:
            live = cv2.SIFT_create(nfeatures=nfeatures, nOctaveLayers=layers, contrastThreshold=contrast)
        return _Features(kind, scale, _kp_full(kps, scale), d, m, "flann" if use_flann else "bf", live)

    @classmethod
    def from_frame(cls, bgr: np.ndarray, corners_px: np.ndarray, camera: CameraModel = PAPER_CAMERA,
                   window: Window = Window(), **tuning) -> "HomographyLocator":
        """Build the reference from a live frame in which the whole opening is in view.

        ``corners_px`` (any order) are the opening's corners in ``bgr``, e.g. from
        ``WindowDetector(camera, window, polarity="bright").detect(bgr).corners_px`` (from inside the box
        the opening is a bright quad).  Refuses a frame where a corner is outside the image.
        """
        c = Q.order_corners(check_corners(corners_px, what="corners_px"))
        if not Q.corners_inside(c, camera, 2.0).all():
            raise VisionInputError("the whole opening must be in view to capture the reference "
                                   f"(corners {np.round(c, 1).tolist()} in a {camera.width} x {camera.height} frame)")
        return cls(bgr, c, camera, window, **tuning)

    def _prep(self, small: np.ndarray) -> np.ndarray:
        return self._clahe.apply(small) if self._clahe is not None else small

    def _describe_reference(self, kind: str, gray: np.ndarray, scale: float, margin_px: float, nfeatures: int,
                            n_octave_layers: int, contrast_threshold: float):
        """SIFT of the reference at ``scale`` with the opening masked out: grown by ``margin_px``, or, when
        negative, shrunk by it, which keeps the features on the opening's own corners and edges (on the
        wall's plane; on a plain wall the best there are)."""
        small = self._prep(_down(gray, scale))
        mask = np.full(small.shape, 255, np.uint8)
        c_small = (self.reference_corners + 0.5) * scale - 0.5
        centre = c_small.mean(axis=0)
        grow = c_small + (c_small - centre) / (np.linalg.norm(c_small - centre, axis=1)[:, None] + 1e-9) \
            * margin_px * scale * math.sqrt(2)
        cv2.fillPoly(mask, [np.round(grow).astype(np.int32)], 0)
        if kind == "dog":
            return describe(small, FeatureSettings(nfeatures=nfeatures, contrast_threshold=contrast_threshold,
                                                   n_octave_layers=n_octave_layers), mask, self._compute_sift)
        sift = cv2.SIFT_create(nfeatures=nfeatures, nOctaveLayers=n_octave_layers,
                               contrastThreshold=contrast_threshold)
        return sift.detectAndCompute(small, mask)

    def reset(self) -> None:
        """Forget the last quad and the tracked points (e.g. after a jump or a long gap)."""
        self._last_quad: np.ndarray | None = None
        self._prev_gray: np.ndarray | None = None
        self._trk_cur: np.ndarray | None = None
        self._trk_ref: np.ndarray | None = None
        self._since_key = 0
        self.last_check: HomographyCheck | None = None

    # ------------------------------------------------------------------------------------------
    def locate(self, bgr: np.ndarray, prior: OpeningPrior | None = None,
               fallback_prior: OpeningPrior | None = None) -> WindowObservation | None:
        """The exit in ``bgr`` (H x W x 3 uint8, the camera's size), or None when it cannot be trusted.

        ``prior``: where the opening should be (from the vehicle's motion, :mod:`companion.vision.track`);
        when the homography fails, the opening is refined on its edges from it (with the frame's few
        matches) and answered only when that is validated (``source="edges"``).  ``fallback_prior``: a
        second, looser prediction the edges are refined from when they fail from ``prior`` (the raw motion
        prediction behind a tight, corrected one: :class:`~companion.vision.anchor.PriorAnchor`)."""
        img = check_bgr(bgr, self.camera)
        gray = _to_gray(img)
        self._gray = gray.astype(np.float32) if self.edge_check or self.min_inliers_strong < self.min_inliers else None
        self._matches = None
        self._guide = predicted_homography(prior, self.reference_corners, self.camera, self.window,
                                           self.guided_sigmas, self.guided_max_px) if (prior is not None and self.guided) else None
        use = "alone" if prior is None else "prior"
        self._active = self._ref_for[use]
        self.max_center_sigma_px, self.max_depth_sigma = self._gates[use]
        result = None
        if self.track and self._trk_cur is not None and self._since_key < self.keyframe_interval:
            result = self._from_tracks(gray)
        if result is None:
            result = self._from_sift(gray)
        if result is not None and result[1].inliers < self.verify_below and not self._edges_confirm(gray, result[0]):
            result = None
        if result is None and prior is not None:
            obs = self._from_edges(gray, prior, img)
            if obs is None and fallback_prior is not None:
                obs = self._from_edges(gray, fallback_prior, img)
            return obs
        if result is None:
            self._last_quad, self._trk_cur, self._trk_ref, self._prev_gray = None, None, None, None
            return None
        corners, chk, mode, cur_in, ref_in = result
        self._last_quad = corners
        if self.track:
            if len(cur_in) > self.max_track_points:  # keep a spread-out subset
                idx = np.linspace(0, len(cur_in) - 1, self.max_track_points).astype(int)
                cur_in, ref_in = cur_in[idx], ref_in[idx]
            self._trk_cur, self._trk_ref = cur_in.astype(np.float32), ref_in
            self._prev_gray = gray
        conf = min(1.0, chk.inlier_ratio) * math.exp(-((chk.median_error_px / self.max_median_error_px) ** 2) / 2)
        return Q.make_observation(
            corners, self.camera, self.window, source="homography", confidence=conf, inliers=chk.inliers,
            extra={"inlier_ratio": chk.inlier_ratio, "median_error_px": chk.median_error_px,
                   "center_sigma_px": self._spread[0], "depth_sigma": self._spread[1],
                   "h_det": chk.det, "h_condition": chk.condition, "tracked": 1.0 if mode == "track" else 0.0})

    def _edges_confirm(self, gray: np.ndarray, corners: np.ndarray) -> bool:
        """A homography of few inliers, checked on the opening's edges: the opening refined on them from
        the answer itself (1 cm, 1 deg) must stay where the homography put it, when the edges decide."""
        try:
            prior = OpeningPrior.from_corners(corners, self.camera, self.window, sigma_t_m=0.01,
                                              sigma_r_rad=math.radians(1.0))
        except InvalidArgument:
            return False
        fit, _why = refine_on_edges(self._gray if self._gray is not None else gray, prior, self.camera, self.window,
                                    max_prior_sigmas=10.0)  # the edges may say it is elsewhere
        if fit is None:
            return True  # the edges cannot tell: the homography's own checks stand
        a, b = Q.diagonal_center(fit.corners_px), Q.diagonal_center(corners)
        moved = math.hypot(a[0] - b[0], a[1] - b[1])
        if moved > self.verify_px:
            self.last_check = HomographyCheck(False, f"the opening's edges put it {moved:.1f} px from the homography's")
            return False
        return True

    def _from_edges(self, gray: np.ndarray, prior: OpeningPrior, bgr: np.ndarray) -> WindowObservation | None:
        self._last_quad, self._trk_cur, self._trk_ref, self._prev_gray = None, None, None, None
        p3 = pp = None
        if self._matches is not None:
            p3, pp = wall_points(self.reference_corners, self._matches[0], self.window), self._matches[1]
        fit, why = refine_on_edges(self._gray if self._gray is not None else gray, prior, self.camera, self.window,
                                   points3=p3, points_px=pp, color=bgr)
        if fit is None:
            self.last_check = HomographyCheck(False, why)
            return None
        self._last_quad = fit.corners_px
        conf = math.exp(-0.5 * (fit.rms_px / 1.2) ** 2) * math.exp(-0.5 * (fit.center_sigma_px / 2.5) ** 2)
        return Q.make_observation(
            fit.corners_px, self.camera, self.window, source="edges", confidence=conf,
            extra={"edge_sides": float(sum(fit.sides)), "edge_rms_px": fit.rms_px, "matches": float(fit.matches),
                   "center_sigma_px": fit.center_sigma_px, "prior_sigmas": fit.prior_sigmas, "tracked": 0.0})

    # ------------------------------------------------------------------------------------------
    def _finish(self, src: np.ndarray, dst: np.ndarray, threshold: float, mode: str):
        """Fit + validate + project; returns (corners, check, mode, dst_inliers, src_inliers) or None."""
        if len(src) < 4:
            self.last_check = HomographyCheck(False, f"{len(src)} matches")
            return None
        h, inl = cv2.findHomography(src, dst, self.method, threshold, maxIters=2000, confidence=0.995)
        chk = check_homography(h, src, dst, inl, self.camera, min_inliers=self.min_inliers_strong,
                               min_inlier_ratio=self.min_inlier_ratio if mode == "sift" else 0.6,
                               max_median_error_px=self.max_median_error_px, det_range=self.det_range,
                               max_condition=self.max_condition)
        self.last_check = chk
        if not chk.ok:
            return None
        h = h / h[2, 2]
        corners = cv2.perspectiveTransform(self.reference_corners.reshape(-1, 1, 2), h).reshape(4, 2)
        why = projected_quad_ok(corners, self.camera, self.window, max_rect_error=self.max_rect_error)
        m = inl.reshape(-1).astype(bool)
        self._spread = projection_spread(h, src[m], dst[m], self.reference_corners)
        if not why and (self._spread[0] > self.max_center_sigma_px or self._spread[1] > self.max_depth_sigma):
            why = (f"the inliers do not pin the opening (centre 1-sigma {self._spread[0]:.1f} px, depth "
                   f"{100 * self._spread[1]:.1f} %)")
        if not why:
            why = self._edges_agree(corners, chk)
        if why:
            self.last_check = HomographyCheck(False, why, chk.inliers, chk.inlier_ratio, chk.median_error_px,
                                              chk.det, chk.condition)
            return None
        m = inl.reshape(-1).astype(bool)
        return corners, chk, mode, dst[m], src[m]

    def _edges_agree(self, corners: np.ndarray, chk: HomographyCheck) -> str:
        """'' when the projected opening's sides in view lie on edges of the frame (at least half of them),
        else why not.  Below ``min_inliers`` (down to ``min_inliers_strong``) the geometry must be strong
        too: a near-exact rectangle, sub-pixel residuals and at least one side in view on an edge."""
        weak = chk.inliers < self.min_inliers
        if weak:
            err = Q.rectangle_error(corners, self.camera, self.window)
            if err > 0.1 or chk.median_error_px > 1.2:
                return f"{chk.inliers} inliers < {self.min_inliers} and weak geometry"
        if not (self.edge_check or weak) or self._gray is None:
            return ""
        size = float(np.hypot(*(corners[2] - corners[0])))
        res = side_support(self._gray, corners, band=2.5 + 0.01 * size, min_grad=3.0, min_visible=0.5)
        seen = [x.supported for x in res if x is not None]
        if not seen:
            return f"{chk.inliers} inliers < {self.min_inliers} and no side in view" if weak else ""
        if 2 * sum(seen) < len(seen) or (weak and not any(seen)):
            return f"the projected opening is not on the frame's edges ({sum(seen)} of {len(seen)} sides)"
        return ""

    def _from_tracks(self, gray: np.ndarray):
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(self._prev_gray, gray, self._trk_cur.reshape(-1, 1, 2), None,
                                              winSize=(11, 11), maxLevel=2,
                                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03))
        self._since_key += 1
        if nxt is None:
            return None
        ok = st.reshape(-1).astype(bool)
        cur = nxt.reshape(-1, 2).astype(np.float64)
        h, w = gray.shape
        ok &= (cur[:, 0] >= 0) & (cur[:, 0] <= w - 1) & (cur[:, 1] >= 0) & (cur[:, 1] <= h - 1)
        if ok.sum() < self.min_track_points:
            return None
        return self._finish(self._trk_ref[ok], cur[ok], 2.0, "track")

    def _from_sift(self, gray: np.ndarray):
        self._since_key = 0
        if self.roi and self._last_quad is not None:
            res = self._sift_in(gray, self._roi_box(gray.shape))
            if res is not None:
                return res
        return self._sift_in(gray, None)

    def _roi_box(self, shape) -> tuple[int, int, int, int]:
        q = self._last_quad
        x0, y0 = q.min(axis=0)
        x1, y1 = q.max(axis=0)
        mx, my = self.roi_margin * (x1 - x0), self.roi_margin * (y1 - y0)
        h, w = shape
        return (int(max(0, x0 - mx)), int(max(0, y0 - my)), int(min(w, x1 + mx + 1)), int(min(h, y1 + my + 1)))

    def _sift_in(self, gray: np.ndarray, box):
        """The homography from the features of ``gray`` (or of its ``box`` crop) matched to the reference's."""
        if box is not None:
            x0, y0, x1, y1 = box
            if (x1 - x0) * (y1 - y0) > 0.8 * gray.size:  # the crop would not save anything
                return None
        else:
            x0, y0, x1, y1 = 0, 0, gray.shape[1], gray.shape[0]
        return self._match_in(gray[y0:y1, x0:x1], (x0, y0), self._active)

    def _match_in(self, crop: np.ndarray, origin: tuple[int, int], feat: "_Features"):
        small = self._prep(_down(crop, feat.scale))
        off = (origin[0] * feat.scale, origin[1] * feat.scale)
        if feat.kind == "dog":
            kps, desc = describe(small, feat.live, None, self._compute_sift)
        else:
            kps, desc = feat.live.detectAndCompute(small, None)
        if desc is None or len(kps) < self.min_inliers_strong:
            self.last_check = HomographyCheck(False, f"{0 if desc is None else len(kps)} features in the frame")
            return None
        pts = _kp_full(kps, feat.scale, off)
        self._plain_matches = None
        if self._guide is not None:
            src, dst, self._plain_matches = guided_matches(desc.astype(np.float32), pts, feat.points, feat.desc, feat.sq,
                                                           feat.same_place, *self._guide, self.guided_ratio,
                                                           self.guided_refine_px)
        else:
            query, train = feat.ratio_pairs(desc.astype(np.float32), self.ratio)
            src, dst = feat.points[train], pts[query]
        if len(src):
            # the edges' fit gets the plain ratio test's matches: two guided ones agreeing by chance with a
            # wrong range would pin it there (a wrong answer on the tuning sets)
            self._matches = (src, dst) if self._plain_matches is None else self._plain_matches
        if len(src) < self.min_inliers_strong:
            self.last_check = HomographyCheck(False, f"{len(src)} matches pass the ratio test")
            return None
        return self._finish(src, dst, self.reproj_threshold_px, "sift")


@dataclass(frozen=True)
class _Features:
    """One kind of features of the reference: its points (full-res px), descriptors and matcher, and how
    live frames are described to match them (the scale, and the settings or the OpenCV SIFT object)."""

    kind: str
    scale: float
    points: np.ndarray
    desc: np.ndarray
    matcher: cv2.DescriptorMatcher | None  # FLANN, or None: exact
    matcher_name: str
    live: object

    def ratio_pairs(self, desc: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
        """kNN (k=2) matching of the frame's descriptors ``desc`` (N x 128 float32) to the reference's and
        Lowe's ratio test: (frame indices, reference indices) of the pairs whose nearest is closer than
        ``ratio`` times the second nearest, frame indices ascending.  Exact (the squared distances by one
        matrix product: ``cv2.BFMatcher(NORM_L2)``'s pairs, 4.8 -> 1.3 ms on frames of 350+ descriptors), or FLANN's
        approximate neighbours when the reference is large."""
        if self.matcher is not None:
            pairs = self.matcher.knnMatch(desc, k=2)
            good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < ratio * p[1].distance]
            return (np.array([m.queryIdx for m in good], np.intp), np.array([m.trainIdx for m in good], np.intp))
        if len(desc) == 0 or len(self.desc) < 2:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        dd = desc @ self.desc_t
        dd *= -2.0
        dd += self.sq[None, :]
        rows = np.arange(len(dd))
        nearest = np.argmin(dd, axis=1)
        first = dd[rows, nearest]
        dd[rows, nearest] = np.inf
        second = dd.min(axis=1)
        q_sq = np.einsum("ij,ij->i", desc, desc)
        d1 = np.sqrt(np.maximum(first + q_sq, 0.0))
        d2 = np.sqrt(np.maximum(second + q_sq, 0.0))
        query = np.nonzero(d1 < ratio * d2)[0]
        return query, nearest[query]

    @cached_property
    def desc_t(self) -> np.ndarray:
        """The descriptors transposed, contiguous (128 x M), for the exact matcher's product."""
        return np.ascontiguousarray(self.desc.T)

    # built on their first use
    @cached_property
    def sq(self) -> np.ndarray:
        """Squared norms of the descriptors (distances by one matrix product)."""
        return np.einsum("ij,ij->i", self.desc, self.desc)

    @cached_property
    def same_place(self) -> np.ndarray:
        """M x M: features within 2 px of each other (SIFT's orientation duplicates)."""
        p = self.points
        return np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1)) <= 2.0


def plain_locate(reference_gray: np.ndarray, reference_corners_px: np.ndarray, frame_gray: np.ndarray,
                 ratio: float = 0.75) -> np.ndarray | None:
    """The paper's plain way, for comparison: default SIFT on the full reference and the full frame
    every frame, brute-force kNN + ratio test, RANSAC (3 px); the projected corners or None."""
    sift = cv2.SIFT_create()
    k1, d1 = sift.detectAndCompute(reference_gray, None)
    k2, d2 = sift.detectAndCompute(frame_gray, None)
    if d1 is None or d2 is None or len(k1) < 4 or len(k2) < 4:
        return None
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d1, d2, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < ratio * p[1].distance]
    if len(good) < 4:
        return None
    src = np.array([k1[m.queryIdx].pt for m in good], np.float64)
    dst = np.array([k2[m.trainIdx].pt for m in good], np.float64)
    h, _ = cv2.findHomography(src, dst, cv2.RANSAC, 3.0)
    if h is None:
        return None
    return cv2.perspectiveTransform(np.asarray(reference_corners_px, np.float64).reshape(-1, 1, 2), h).reshape(4, 2)
