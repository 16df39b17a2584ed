"""Part 2 as the mission runs it: the exit found from inside, with or without a reference, with or without
a prediction from the vehicle's motion.

:class:`ExitFinder` holds the reference (given, or captured in flight) and answers each frame with, in
this order:

1. the homography locator (:class:`~companion.vision.homography.HomographyLocator`), which, given a
   prior (:class:`~companion.vision.track.OpeningPrior`), refines the predicted opening on its edges when
   the homography fails;
2. with a prior and no reference yet: the predicted opening refined on its edges alone;
3. the whole opening in view found as a contour (:meth:`ExitFinder.whole_opening`): the bright opening
   (``WindowDetector(polarity="bright")``); when there is none and a prior is given, either polarity (a
   room beyond darker than the box's lit inside shows no bright quad), only where the prior puts it.

With a prior, the answers that locate the exit with confidence (a validated homography of the locator's
``min_inliers`` or more, or the opening on all four of its edges) re-anchor the prior for the frames that
follow (:class:`~companion.vision.anchor.PriorAnchor`): the odometry's error they measured is taken off the
later predictions, which are then declared tight, so that the edges' search around them no longer holds
the rival edges (a print on the wall, the floor seen through the opening) that a loose prediction cannot
tell from the opening's sides.

The reference is captured in flight from the first frame in which the whole opening is in view and
located: by its contour (:meth:`ExitFinder.whole_opening`), or, when the opening is no clean quad (the
room's floor across it, a dim room beyond), by the predicted opening refined on all four of its edges, each
found by the prediction's search (not only on a second look where the other three put it).  A
wall too plain for a reference (too few features) is retried every ``capture_retry_s``; the edges and the
contour go on guiding meanwhile.

:class:`OpeningMemory` keeps where the entrance is in the odometry frame (from Part 1's poses before
ENTER) and predicts it as the camera should see it from inside, facing out
(:func:`~companion.vision.track.prior_from_odometry`).  Both are pure: frames, poses and times are passed
in.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import cv2
import numpy as np

from companion.config import CameraModel, Window
from companion.errors import InvalidArgument, VisionInputError
from companion.vision import quad as Q
from companion.vision.observation import WindowObservation, WindowPose
from companion.geometry import LEVEL_MOUNT, CameraMount
from companion.vision.anchor import AnchorSettings, PriorAnchor
from companion.vision.exposure import ExposureFloor, brightened, exposure_gain
from companion.vision.track import OpeningPrior, prior_from_odometry, refine_on_edges

log = logging.getLogger(__name__)


class OpeningMemory:
    """The entrance in the odometry frame (world NED), from Part 1's metric poses.

    :meth:`update` with each Part 1 pose and the vehicle's pose at that frame keeps the latest (the
    closest: the last before ENTER); :meth:`exit_prior` predicts the opening seen from inside, facing out.
    ``mount``: where the camera sits on the body.
    """

    def __init__(self, sigma_t_m: float = 0.04, sigma_r_rad: float = math.radians(3.0),
                 mount: CameraMount = LEVEL_MOUNT) -> None:
        self.sigma_t_m, self.sigma_r_rad = float(sigma_t_m), float(sigma_r_rad)
        self.mount = mount
        self.center_ned_m: np.ndarray | None = None
        self.through_yaw_rad: float | None = None  # heading that flies in through it
        self.time_s: float | None = None

    def update(self, pose: WindowPose, time_s: float, position_ned_m, roll_rad: float, pitch_rad: float,
               yaw_rad: float) -> None:
        r_nc, cam_ned = self.mount.camera_pose_ned(position_ned_m, roll_rad, pitch_rad, yaw_rad)
        c = cam_ned + r_nc @ np.asarray(pose.center_cam_m, np.float64)
        rot, _ = cv2.Rodrigues(np.asarray(pose.rvec, np.float64))
        z_ned = r_nc @ rot[:, 2]  # the opening's z: through it, away from the camera
        if not (np.all(np.isfinite(c)) and math.hypot(z_ned[0], z_ned[1]) > 0.5):
            return
        self.center_ned_m = c
        self.through_yaw_rad = math.atan2(z_ned[1], z_ned[0])
        self.time_s = float(time_s)

    def exit_prior(self, position_ned_m, roll_rad: float, pitch_rad: float, yaw_rad: float) -> OpeningPrior | None:
        """The opening as the camera sees it from inside, facing out; None when unknown or not ahead."""
        return self._prior(math.pi, position_ned_m, roll_rad, pitch_rad, yaw_rad)

    def entrance_corners_px(self, camera: CameraModel, window: Window, position_ned_m, roll_rad: float,
                            pitch_rad: float, yaw_rad: float) -> np.ndarray | None:
        """The entrance's corners (TL, TR, BR, BL, px) as the camera sees it from outside now, facing in;
        None when unknown or not ahead."""
        prior = self._prior(0.0, position_ned_m, roll_rad, pitch_rad, yaw_rad)
        return None if prior is None else prior.corners_px(camera, window)

    def _prior(self, turn_rad: float, position_ned_m, roll_rad: float, pitch_rad: float,
               yaw_rad: float) -> OpeningPrior | None:
        if self.center_ned_m is None or self.through_yaw_rad is None:
            return None
        try:
            prior = prior_from_odometry(self.center_ned_m, self.through_yaw_rad + turn_rad, position_ned_m, roll_rad,
                                        pitch_rad, yaw_rad, sigma_t_m=self.sigma_t_m, sigma_r_rad=self.sigma_r_rad,
                                        mount=self.mount)
        except InvalidArgument:  # behind the camera
            return None
        return prior if prior.tvec_m[2] > 0.15 else None


class ExitFinder:
    """Part 2 over a flight's frames: reference (given or captured), locator, prior, the opening's contour."""

    #: A captured reference needs the whole opening at least this far inside the frame (pixels).
    capture_margin_px = 6.0
    capture_min_confidence = 0.5
    #: A reference from the edges needs the face beyond every side (:func:`~companion.vision.edge_sides.
    #: beyond_face_ratio` at most this; an answer may have up to ``refine_on_edges``' 8): a development
    #: flight, 8900014, captured one whose top was a print's edge above the opening, its bottom the horizon,
    #: a ratio of 13, and followed it for 17 frames.
    capture_max_face_ratio = 2.0
    #: ... and its four sides on one opening to this RMS (px): of the capturable fits on 60 development
    #: flights, 99 % fitted to 0.92 px, the one wrong (7900003, 14 px off, a dark frame brightened) to 1.11.
    capture_max_rms_px = 1.0
    #: After a frame that could not become a reference (a plain wall: too few features), wait this long.
    capture_retry_s = 0.5

    def __init__(self, camera: CameraModel, window: Window, reference_image: np.ndarray | None = None,
                 reference_corners_px: np.ndarray | None = None, anchor: AnchorSettings | None = AnchorSettings()) -> None:
        from companion.vision.detector import WindowDetector

        self.camera, self.window = camera, window
        self.bright = WindowDetector(camera, window, polarity="bright")
        self.either = WindowDetector(camera, window, polarity="either")
        self.locator = None
        self.reference_captured_at: float | None = None
        self.capture_failures = 0
        self._capture_failed_at: float | None = None
        self.anchor = PriorAnchor(anchor) if anchor is not None else None  # None: the prior as it is given
        if reference_image is not None:
            self._make_locator(reference_image, reference_corners_px)

    def _make_locator(self, image: np.ndarray, corners: np.ndarray) -> None:
        from companion.vision.homography import HomographyLocator

        self.locator = HomographyLocator.from_frame(image, corners, self.camera, self.window)

    def observe(self, image: np.ndarray, time_s: float, prior: OpeningPrior | None = None) -> WindowObservation | None:
        """The exit in ``image`` at ``time_s``; with a prior, ``extra["prior_offset_px"]`` says how far the
        prediction's centre was from the answer's (the odometry's error as the image sees it) and
        ``extra["prior_anchored"]`` whether the prediction was corrected by an earlier fix (1.0) or not."""
        if prior is None or self.anchor is None:
            used = prior
        else:
            used = self.anchor.apply(prior, time_s)
        obs = self._observe(image, time_s, used, None if used is prior else prior)
        if obs is not None and prior is not None:
            if self.anchor is not None and self._confident(obs):
                self.anchor.update(obs.corners_px, prior, time_s, self.camera, self.window)
            u, v = Q.diagonal_center(prior.corners_px(self.camera, self.window))
            off = math.hypot(u - obs.center_px[0], v - obs.center_px[1])
            obs = dataclasses.replace(obs, extra={**obs.extra, "prior_offset_px": off,
                                                  "prior_anchored": 0.0 if used is prior else 1.0})
        return obs

    def _confident(self, obs: WindowObservation) -> bool:
        """A fix to anchor the prior on: a validated homography of the locator's ``min_inliers`` or more, or
        the opening on all four of its edges (fewer sides, or a contour, left later frames wrong on the
        tuning flights when anchored on).  A homography whose own spread (the 1-sigma of its range and of
        its centre, from the fit's covariance, in metres at its range) is wider than the anchor declares its
        fixes (``AnchorSettings.sigma_t_m``) is not anchored on: a 10-inlier homography at 2 % (4.5 % long,
        a development flight, 5800014) made the prediction tighter than it was, and the three-sided fits
        that followed it were 10 px off."""
        if obs.source == "homography":
            spread_m = obs.depth_m * max(float(obs.extra.get("depth_sigma", 0.0)),
                                         float(obs.extra.get("center_sigma_px", 0.0)) / self.camera.fx)
            return self.locator is not None and (obs.inliers or 0) >= self.locator.min_inliers and (
                self.anchor is None or spread_m <= self.anchor.settings.sigma_t_m)
        return obs.source == "edges" and float(obs.extra.get("edge_sides", 0.0)) >= 4

    def _observe(self, image: np.ndarray, time_s: float, prior: OpeningPrior | None,
                 fallback: OpeningPrior | None = None) -> WindowObservation | None:
        """``fallback``: the raw prediction behind a corrected ``prior``: the edges are refined from it when
        they fail from ``prior``, and the contour is held to it."""
        if self.locator is not None:
            obs = self.locator.locate(image, prior=prior, fallback_prior=fallback)
            if obs is not None:
                return obs
        edges = None
        if self.locator is None and prior is not None:
            gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
            fit, why = refine_on_edges(gray, prior, self.camera, self.window, color=image)
            if fit is None and fallback is not None:
                fit, why = refine_on_edges(gray, fallback, self.camera, self.window, color=image)
            if fit is not None:
                edges = Q.make_observation(fit.corners_px, self.camera, self.window, source="edges",
                                           confidence=math.exp(-0.5 * (fit.center_sigma_px / 2.5) ** 2),
                                           extra={"edge_sides": float(sum(fit.sides)), "edge_rms_px": fit.rms_px,
                                                  "center_sigma_px": fit.center_sigma_px,
                                                  "edge_second_looks": float(fit.second_looks),
                                                  "edge_face_ratio": fit.face_ratio})
        if edges is not None and float(edges.extra["edge_sides"]) == 4:
            obs = edges  # all four sides: preferred to the contour, which is then not looked for
        else:  # the opening seen from inside as a contour, when all of it is in view
            obs = self.whole_opening(image, prior if fallback is None else fallback)
            obs = obs if obs is not None else edges
        if obs is None:
            return None
        if self.locator is None and self._capturable(obs) and (
                self._capture_failed_at is None or time_s - self._capture_failed_at >= self.capture_retry_s):
            try:
                self._make_locator(image, obs.corners_px)
            except VisionInputError as exc:
                # too plain a wall for a homography: the opening's contour or the edges alone guide the exit
                # and the capture is tried again on a later frame
                self.capture_failures += 1
                self._capture_failed_at = time_s
                log.info("Part 2 reference not captured at t=%.2f s: %s", time_s, exc)
                return obs
            self.reference_captured_at = time_s
            log.info("Part 2 reference captured in flight at t=%.2f s (from the %s)", time_s,
                     "opening's edges" if obs.source == "edges" else "opening's contour")
        return obs

    #: A contour answer with a prior must lie within this many of the prior's sigmas of it: its centre (px,
    #: the prior's 1-sigma in pixels at its range) and its depth (the prior's translation sigma).
    whole_opening_sigmas = (2.5, 3.0)
    #: With a prior, the bright opening's range must lie within this factor of the predicted range (only a
    #: gross error is refused: the prediction may have drifted beyond its sigmas, see :meth:`whole_opening`).
    bright_depth_ratio = 1.6
    #: A contour of either polarity must have this fraction of the profiles across each of its sides on its
    #: edge (the detector's own floor is 0.55): a dark room and a band of dark wall above it, closed by a
    #: print's edge, make a quad of the opening's shape whose top is on an edge along part of it only, and a
    #: reference captured from it was followed the rest of the flight (a development flight, 7900013).
    either_min_support = 0.8
    #: The exposure floor of the contour search: a contour's edges are taken pixel by pixel, so it brightens
    #: less and to less noise than ``refine_on_edges``' own (``exposure.EDGE_FLOOR``).
    exposure = ExposureFloor()

    def whole_opening(self, image: np.ndarray, prior: OpeningPrior | None = None) -> WindowObservation | None:
        """The whole opening in view found as a contour: the bright opening (the room beyond brighter than
        the box's inside, as the paper has it; with a prior, at a range within :attr:`bright_depth_ratio` of
        the predicted one); when there is none and a prior is given, either polarity (a
        room beyond darker than the box's lit inside, its lit floor across the opening, shows no bright
        quad), held to where the prior puts the opening (:attr:`whole_opening_sigmas`), so that a dark print
        on the box's wall is not taken for it, and with every side on its edge (:attr:`either_min_support`).
        A dark frame is searched brightened, as the edges are (:mod:`companion.vision.exposure`)."""
        image = brightened(image, exposure_gain(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), self.exposure))
        obs = self.bright.detect(image)
        # the bright opening, as the paper has it, stands without the prior's sigmas: a long search in place
        # leaves the odometry's prediction further off than them (hard-11-40, a tuning world: held to the
        # prediction, the bright opening was refused after 20 s and the flight retraced); only a range the
        # box cannot hold refuses it (a light print on the wall, 4 m away by its size)
        if obs is not None and (prior is None or prior.depth_m / self.bright_depth_ratio <= obs.depth_m
                                <= prior.depth_m * self.bright_depth_ratio):
            return obs
        if prior is None:
            return None
        obs = self.either.detect(image)
        if obs is None:
            return None
        u, v = Q.diagonal_center(prior.corners_px(self.camera, self.window))
        k_c, k_d = self.whole_opening_sigmas
        if math.hypot(obs.center_px[0] - u, obs.center_px[1] - v) > k_c * prior.sigma_px(self.camera) \
                or abs(obs.depth_m - prior.depth_m) > k_d * prior.sigma_t_m:
            return None
        if float(obs.extra.get("support_min", 1.0)) < self.either_min_support:
            return None
        return obs

    def _capturable(self, obs: WindowObservation) -> bool:
        """Whether ``obs`` may become the reference: the whole opening in view, confident, and, from the
        edges, all four sides found by the prediction's search (a side found only where the others put it
        confirms an answer, but a reference captured from a wrong one is followed the rest of the flight),
        the face beyond every side (``edge_face_ratio`` at most :attr:`capture_max_face_ratio`) and the four
        sides on one opening to :attr:`capture_max_rms_px`."""
        if obs.source == "edges" and (float(obs.extra.get("edge_sides", 0)) < 4
                                      or float(obs.extra.get("edge_second_looks", 0)) > 0
                                      or float(obs.extra.get("edge_face_ratio", 0)) > self.capture_max_face_ratio
                                      or float(obs.extra.get("edge_rms_px", 0)) > self.capture_max_rms_px):
            return False
        m = self.capture_margin_px
        return bool(Q.corners_inside(np.asarray(obs.corners_px), self.camera, m).all() and not obs.partial
                    and obs.confidence >= self.capture_min_confidence)
