"""Part 2 from the vehicle's own motion: the opening predicted from odometry, refined on its edges.

After ENTER and the half turn the vehicle knows, from Part 1 and its odometry, where the opening is to a
few centimetres and degrees.  :class:`OpeningPrior` holds that prediction: the opening's pose in the
camera frame (OpenCV: x right, y down, z forward; the opening's own frame x right, y down as the camera
sees it, z through it) and its 1-sigma uncertainty.  :func:`prior_from_odometry` makes one from the
opening's place in the odometry frame (world NED) and the vehicle's pose.

:func:`refine_on_edges` is model-based tracking (RAPiD-style): each side of the predicted opening is
searched for along its normals (:mod:`companion.vision.edge_sides`; first as a whole: the offset at which
the mean gradient across all of its profiles peaks, weighted by the prior; then profile by profile near
that offset), a line is fitted to the edge points of each side found, and the opening's 6-DoF pose is
fitted to those points (point-to-line distances, Huber-weighted) with the prior as a regulariser, so that
sides out of view are held by the prediction and sides in view by the image.  An answer is given only
when it is validated:

* at least one near-horizontal and one near-vertical side found, each a straight edge along most of its
  visible length (RMS distance to its line <= ``max_side_rms_px``), all of one polarity;
* the fit's residuals small, the correction from the prior plausible (Mahalanobis per parameter
  <= ``max_prior_sigmas``), and the centre and depth well constrained by the measurements (their
  posterior 1-sigma <= ``max_center_sigma_px`` and ``max_depth_sigma``);
* with no point matches, no side's edge running on past the fitted corners (with four sides: the left and
  right sides, at their full strength);
* with all four sides found, their free lines meet in a quad that is the image of the W x H rectangle
  (:func:`~companion.vision.quad.rectangle_error` <= 0.1) within a few pixels of the fitted one.

Everything here is a pure function of (image, camera, window, prior): no state, no clock.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.config import CameraModel, Window
from companion.errors import InvalidArgument
from companion.geometry import LEVEL_MOUNT, CameraMount
from companion.vision import quad as Q
from companion.vision.edge_sides import (Side, beyond_face_ratio, corners3, find_side, project, region_step,
                                         runs_past, side_means)
from companion.vision.exposure import EDGE_FLOOR, ExposureFloor, brightened, exposure_gain


@dataclass(frozen=True)
class OpeningPrior:
    """The opening's predicted pose in the camera frame and its 1-sigma uncertainty.

    ``rvec`` / ``tvec_m``: opening frame -> camera frame (as ``cv2.solvePnP`` gives them for the corners
    TL, TR, BR, BL of :meth:`companion.config.Window.corners_m`); ``sigma_t_m`` per axis of the
    translation, ``sigma_r_rad`` per axis of the rotation.
    """

    rvec: tuple[float, float, float]
    tvec_m: tuple[float, float, float]
    sigma_t_m: float = 0.04
    sigma_r_rad: float = math.radians(3.0)

    def __post_init__(self) -> None:
        vals = [*self.rvec, *self.tvec_m, self.sigma_t_m, self.sigma_r_rad]
        if len(self.rvec) != 3 or len(self.tvec_m) != 3 or not all(math.isfinite(v) for v in vals):
            raise InvalidArgument(f"an opening prior needs finite 3-vectors rvec, tvec_m, got {self.rvec}, {self.tvec_m}")
        if not (self.sigma_t_m > 0 and self.sigma_r_rad > 0):
            raise InvalidArgument("the prior's sigma_t_m and sigma_r_rad must be > 0")
        if self.tvec_m[2] <= 0.05:
            raise InvalidArgument(f"the predicted opening must be in front of the camera (z = {self.tvec_m[2]:.3f} m)")

    @property
    def params(self) -> np.ndarray:
        return np.array([*self.rvec, *self.tvec_m], np.float64)

    @property
    def depth_m(self) -> float:
        """The predicted range along the optical axis (z of the opening's centre), at least 0.1 m."""
        return max(0.1, float(self.tvec_m[2]))

    def sigma_px(self, camera: CameraModel) -> float:
        """The prediction's 1-sigma in pixels at its range: ``fx (sigma_t / z + sigma_r)``."""
        return camera.fx * (self.sigma_t_m / self.depth_m + self.sigma_r_rad)

    def corners_px(self, camera: CameraModel, window: Window) -> np.ndarray:
        """The predicted corners TL, TR, BR, BL in the image (4 x 2; may lie outside it)."""
        return project(self.params, corners3(window), camera)

    @staticmethod
    def from_corners(corners_px: np.ndarray, camera: CameraModel, window: Window, *,
                     sigma_t_m: float = 0.04, sigma_r_rad: float = math.radians(3.0)) -> "OpeningPrior":
        """The pose of the opening seen at ``corners_px`` (e.g. the last located frame's) as a prior."""
        pose = Q.solve_pose(np.asarray(corners_px, np.float64).reshape(4, 2), camera, window)
        if pose is None:
            raise InvalidArgument("no pose fits these corners")
        return OpeningPrior(tuple(pose.rvec), tuple(pose.center_cam_m), sigma_t_m, sigma_r_rad)


def prior_from_odometry(center_ned_m, through_yaw_rad: float, position_ned_m, roll_rad: float, pitch_rad: float,
                        yaw_rad: float, *, sigma_t_m: float = 0.04, sigma_r_rad: float = math.radians(3.0),
                        mount: CameraMount = LEVEL_MOUNT) -> OpeningPrior:
    """The opening as the camera should see it, from the odometry frame (world NED).

    ``center_ned_m``: the opening's centre; ``through_yaw_rad``: the heading of a vehicle that looks
    straight through it from this side (for the exit: the heading that flies out); the vehicle's position
    and attitude as the odometry has them; ``mount``: where the camera sits on the body (by default at the
    body origin, looking along body x).
    """
    c, s = math.cos(through_yaw_rad), math.sin(through_yaw_rad)
    r_nw = np.array([[-s, 0.0, c], [c, 0.0, s], [0.0, 1.0, 0.0]])  # columns: window x (right), y (down), z
    r_nc, cam_ned = mount.camera_pose_ned(position_ned_m, roll_rad, pitch_rad, yaw_rad)
    r_cn = r_nc.T
    r_cw = r_cn @ r_nw
    t = r_cn @ (np.asarray(center_ned_m, np.float64).reshape(3) - cam_ned)
    rvec, _ = cv2.Rodrigues(r_cw)
    return OpeningPrior(tuple(float(v) for v in rvec.reshape(3)), tuple(float(v) for v in t), sigma_t_m, sigma_r_rad)


@dataclass(frozen=True)
class EdgeFit:
    """A validated opening from its edges: ``corners_px`` (TL, TR, BR, BL), the sides found (top, right,
    bottom, left), the RMS edge residual, the posterior 1-sigma of the centre (px) and of the depth
    (fraction), the correction from the prior in its sigmas (largest parameter)."""

    corners_px: np.ndarray
    sides: tuple[bool, bool, bool, bool]
    rms_px: float
    center_sigma_px: float
    depth_sigma: float
    prior_sigmas: float
    points: int
    matches: int = 0
    pose: tuple[float, ...] = ()  # the fitted (rvec, tvec_m)
    second_looks: int = 0  # sides found only where the others put them (see refine_on_edges)
    face_ratio: float = 0.0  # how little beyond its sides looks like the face (see refine_on_edges)

    @property
    def params(self) -> np.ndarray:
        return np.asarray(self.pose, np.float64)


@dataclass(frozen=True)
class _FitData:
    """What the pose fit's residuals are made of, the same at every iteration: every 3-D point (the sides'
    samples, then the matches'), each side's first and last sample (``first``, ``end`` = last + 1), the
    side of each edge point, the edge points and the matches' image points."""

    pts3: np.ndarray      # N x 1 x 3
    first: np.ndarray
    end: np.ndarray
    side_of: np.ndarray
    edge_px: np.ndarray   # n_side x 2
    pts_px: np.ndarray | None

    @staticmethod
    def of(sides: list[Side], pts3: np.ndarray | None, pts_px: np.ndarray | None) -> "_FitData":
        blocks = [s.pts3 for s in sides]
        with_matches = pts3 is not None and len(pts3) > 0
        if with_matches:
            blocks.append(pts3)
        counts = np.array([len(s.pts3) for s in sides])
        end = np.cumsum(counts)
        return _FitData(np.concatenate(blocks).reshape(-1, 1, 3), end - counts, end,
                        np.repeat(np.arange(len(sides)), counts), np.concatenate([s.edge_px for s in sides]),
                        pts_px if with_matches else None)


def _residuals(x: np.ndarray, data: _FitData, camera: CameraModel,
               point_sigma_px: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """The fit's residuals at pose ``x`` and their Jacobian (N x 6), from one projection of every point:
    per side, its edge points' signed distances to the projected side (whose normal moves with ``x`` too),
    then the point matches' (u, v) errors in ``point_sigma_px``."""
    p, jac = cv2.projectPoints(data.pts3, x[:3], x[3:], camera.K, camera.dist_coeffs)
    p = p.reshape(-1, 2)
    jx = jac[:, :6].reshape(-1, 2, 6)  # d(u, v) / d(rvec, tvec) per point
    # per side (all at once): the projected side's unit direction t, its outward normal and the normal's
    # derivative, from its first and last sample points
    a, b = data.first, data.end
    n_side = len(data.edge_px)
    d = p[b - 1] - p[a]
    ln = np.maximum(1e-9, np.hypot(d[:, 0], d[:, 1]))
    t = d / ln[:, None]
    nrm = np.column_stack([t[:, 1], -t[:, 0]])
    proj = (np.eye(2)[None] - t[:, :, None] * t[:, None, :]) / ln[:, None, None]  # S x 2 x 2
    dt = proj @ (jx[b - 1] - jx[a])                                               # S x 2 x 6
    dn = np.stack([dt[:, 1], -dt[:, 0]], axis=1)
    nr, dnr, js = nrm[data.side_of], dn[data.side_of], jx[:n_side]
    diff = data.edge_px - p[:n_side]
    out = [diff[:, 0] * nr[:, 0] + diff[:, 1] * nr[:, 1]]
    jout = [diff[:, :1] * dnr[:, 0] + diff[:, 1:] * dnr[:, 1] - (nr[:, :1] * js[:, 0] + nr[:, 1:] * js[:, 1])]
    if data.pts_px is not None:
        out.append(((data.pts_px - p[n_side:]) / point_sigma_px).reshape(-1))
        jout.append(-jx[n_side:].reshape(-1, 6) / point_sigma_px)
    return np.concatenate(out), np.concatenate(jout)


def wall_points(reference_corners_px: np.ndarray, reference_px: np.ndarray, window: Window) -> np.ndarray:
    """Reference-image points on the wall's plane -> the opening's frame (metres, z = 0), N x 3."""
    h = np.linalg.inv(Q.plane_homography(reference_corners_px, window))
    p = cv2.perspectiveTransform(np.asarray(reference_px, np.float64).reshape(-1, 1, 2), h).reshape(-1, 2)
    return np.column_stack([p, np.zeros(len(p))])


def refine_on_edges(gray: np.ndarray, prior: OpeningPrior, camera: CameraModel, window: Window, *,
                    search_sigmas: float = 2.5, max_search_px: float = 60.0, min_grad: float = 2.5,
                    max_side_rms_px: float = 1.2, min_fraction: float = 0.5, max_prior_sigmas: float = 4.0,
                    max_center_sigma_px: float = 2.5, max_depth_sigma: float = 0.04,
                    max_rms_px: float = 1.2, points3: np.ndarray | None = None,
                    points_px: np.ndarray | None = None, min_matches: int = 2, rival_ratio: float = 0.2,
                    rival_px: float = 3.0, rival_depth: float = 0.03, color: np.ndarray | None = None,
                    min_region_step: float = 5.0, exposure: ExposureFloor | None = EDGE_FLOOR,
                    max_face_ratio: float = 8.0) -> tuple[EdgeFit | None, str]:
    """The opening refined on the edges of ``gray`` (H x W, uint8 or float32) from ``prior``; (fit, '') or
    (None, why not).  ``color``: the same frame in BGR (optional), for the region step below.

    Four sides whose fit leaves too large a residual hold a wrong edge (the room's floor seen through the
    opening makes a horizon of the sides' polarity, often stronger than the floor's own edge against the
    wall): each side is left out in turn, and searched again where the other three put it.  Fits with all
    four sides so found are preferred; fits of three whose left-out side separates nothing (the mean colour
    either side of it differs by less than ``min_region_step`` grey levels: the same wall on both sides,
    where an opening cannot end) are dropped; what remains must agree (``rival_px``, ``rival_depth``).
    Three sides and no matches: a fit a side of which runs on past its corners (:func:`runs_past`) is
    refused, and the top or the bottom taken at its next edge out instead (the horizon taken for it puts a
    smaller opening farther away, past whose corners the true sides go on).  Three sides that fit have their
    fourth searched again where they put it (in ``color``'s colour, when given: the lit floor seen through
    the opening meets a brown wall at about its grey level), and kept when the four agree.

    ``points3`` / ``points_px``: optional point matches (wall points in the opening's frame, see
    :func:`wall_points`, and where they were matched in ``gray``), e.g. the few SIFT matches of a frame
    too plain for a homography: those the prediction puts within the search range take part in the fit
    (1.5 px, Huber) and pin what two sides leave free (the range); at least ``min_matches`` of them
    must agree with the fit, else none is used.

    A side with a rival, another edge of its polarity beyond it (outward) at least ``rival_ratio`` as strong
    (a horizon seen through the opening near a side makes one, inside it, of the same polarity), is tried
    there as well: when the opening fitted on the rival is validated too and puts the centre more than
    ``rival_px`` or the depth more than ``rival_depth`` elsewhere, the image does not decide which is the
    opening and no answer is given.  With no matches, a fit whose fourth side was found only on the second
    look stands against a rival only when the rival's fit validates and its own fourth side is not where it
    puts it (no fit, or two fits each with its fourth side: no answer).

    ``exposure``: a dark frame is searched brightened (:mod:`companion.vision.exposure`, ``EDGE_FLOOR``: a
    median under 50 grey levels brought to 100, at most 8 x, its noise kept under 15 levels, which the mean
    over a side's profiles averages down), so that the thresholds above, in grey levels, mean what they mean
    on a frame exposed about mid-grey; None: as given.  Last, the band beyond every side must look like the
    face around the opening: a fit whose :func:`~companion.vision.edge_sides.beyond_face_ratio` exceeds
    ``max_face_ratio`` has a side at another edge out, the face within it (``EdgeFit.face_ratio``)."""
    gain = 1.0 if exposure is None else exposure_gain(gray, exposure)
    gray = brightened(gray, gain)
    color = None if color is None else brightened(color, gain)
    grayf = gray.astype(np.float32) if gray.dtype != np.float32 else gray
    grayf = cv2.GaussianBlur(grayf, (0, 0), 1.0)
    settings = dict(search_sigmas=search_sigmas, max_search_px=max_search_px, min_grad=min_grad,
                    max_side_rms_px=max_side_rms_px, min_fraction=min_fraction, max_prior_sigmas=max_prior_sigmas,
                    max_center_sigma_px=max_center_sigma_px, max_depth_sigma=max_depth_sigma, max_rms_px=max_rms_px,
                    points3=points3, points_px=points_px, min_matches=min_matches, rival_px=rival_px,
                    rival_depth=rival_depth, min_region_step=min_region_step,
                    region=color if color is not None else gray)
    fit, why, sides = _refine(grayf, prior, camera, window, None, **settings)
    if fit is None:
        return fit, why
    # a side found only where the others put it (a second look) confirms them; it does not pin them
    unpinned = fit.matches == 0 and sum(not s.second_look for s in sides) < 4
    # ... but of a fit of three so confirmed and a rival's fit of three, the one whose fourth side is not
    # found where it puts it is not the opening
    looked = next((s.index for s in sides if s.second_look), None) if (
        unpinned and len(sides) == 4 and sum(s.second_look for s in sides) == 1) else None
    for s in sides:
        if s.rival_out < rival_ratio:
            continue
        name = _SIDE_NAMES[s.index]
        undecided = (f"edges: the {name} side has a rival edge {s.rival_out_px:.0f} px out, and no match or "
                     f"fourth side decides")
        if unpinned and (looked is None or s.index == looked):
            # no match and no fourth side to tell which of the two edges is the opening's (the looser rule of
            # 599e1c0, which let a fit stand when beyond the rival looked less like the wall than between the
            # two edges, steered hard-7-5 along a wrong exit into the box's front wall)
            return None, undecided
        alt, _why, alt_sides = _refine(grayf, prior, camera, window, {s.index: s.rival_out_px}, fourth=looked,
                                       **settings)
        if alt is not None and _agree([fit, alt], camera, window, rival_px, rival_depth):
            continue
        if looked is not None:
            if all(o.index != s.index for o in alt_sides):
                continue  # the rival's edge is no side (weak, short or not straight where the search put it)
            if alt is not None and len(alt_sides) == 3:
                continue  # the rival fits as well, but its fourth side is not where it puts it, the fit's is
            return None, undecided
        if alt is None:
            continue
        (u0, v0), (u1, v1) = Q.diagonal_center(fit.corners_px), Q.diagonal_center(alt.corners_px)
        d0, d1 = Q.width_depth_m(fit.corners_px, camera, window), Q.width_depth_m(alt.corners_px, camera, window)
        moved = math.hypot(u1 - u0, v1 - v0)
        return None, (f"edges: the {name} side has a rival edge {s.rival_out_px:.0f} px out that fits as well "
                      f"(centre {moved:.1f} px, depth {100 * abs(d1 - d0) / d0:.1f} % apart)")
    ratio = beyond_face_ratio(settings["region"], fit.corners_px)
    if ratio > max_face_ratio:
        return None, (f"edges: beyond a side is not the face around the opening (ratio {ratio:.1f} > "
                      f"{max_face_ratio:g}): a side at another edge out")
    return dataclasses.replace(fit, second_looks=sum(s.second_look for s in sides), face_ratio=ratio), ""


def _refine(grayf: np.ndarray, prior: OpeningPrior, camera: CameraModel, window: Window,
            forced: dict[int, float] | None, *, search_sigmas: float, max_search_px: float, min_grad: float,
            max_side_rms_px: float, min_fraction: float, max_prior_sigmas: float, max_center_sigma_px: float,
            max_depth_sigma: float, max_rms_px: float, points3: np.ndarray | None, points_px: np.ndarray | None,
            min_matches: int, rival_px: float, rival_depth: float, min_region_step: float,
            region: np.ndarray, fourth: int | None = None) -> tuple[EdgeFit | None, str, list[Side]]:
    """:func:`refine_on_edges` on the blurred image, without the rivals' check; ``forced``: side index ->
    the offset (px from the prediction) at which its edge is taken.  (fit, why, the sides used).  Without
    ``forced``, the second looks at the sides that :func:`refine_on_edges` describes (``region``: the image
    whose colour steps judge a left-out side, and in which the second looks search in colour); with
    ``forced``, only side ``fourth``, when it is the one not found, gets its second look."""
    x0 = prior.params
    sigma_px = prior.sigma_px(camera)
    search = min(max_search_px, search_sigmas * sigma_px)
    sides, why = [], []
    for i in range(4):
        s, reason = find_side(grayf, x0, i, window, camera, search, sigma_px, min_grad, max_side_rms_px,
                               min_fraction, None if forced is None else forced.get(i))
        if s is None:
            why.append(f"{_SIDE_NAMES[i]}: {reason}")
        else:
            sides.append(s)
    if len(sides) >= 3:
        # a side of the opposite polarity to all the others, each of one polarity along its length, is another
        # edge (a horizon across the opening flips the bottom side against the top one, and the sides it
        # crosses change polarity along their length)
        sides = [s for s in sides if not all(o.sign != s.sign and o.purity >= 0.8 for o in sides if o is not s)]
    horizontal = any(s.index in (0, 2) for s in sides)
    vertical = any(s.index in (1, 3) for s in sides)
    if not (horizontal and vertical):
        return None, "edges: need a horizontal and a vertical side (" + "; ".join(why) + ")", sides
    prior_sig = np.array([prior.sigma_r_rad] * 3 + [prior.sigma_t_m] * 3)
    p3 = pp = None
    if points3 is not None and points_px is not None and len(points3):
        p3, pp = np.asarray(points3, np.float64).reshape(-1, 3), np.asarray(points_px, np.float64).reshape(-1, 2)
        gate = np.hypot(*(project(x0, p3, camera) - pp).T) <= search
        p3, pp = (p3[gate], pp[gate]) if gate.any() else (None, None)  # none near: no matches at all
    checks = dict(grayf=grayf, max_prior_sigmas=max_prior_sigmas, max_center_sigma_px=max_center_sigma_px,
                  max_depth_sigma=max_depth_sigma, max_rms_px=max_rms_px, min_matches=min_matches)
    # the second looks: in colour where there is one (the lit floor seen through the opening against a brown
    # wall: one grey level, two colours)
    relook = dict(min_grad=min_grad, max_side_rms_px=max_side_rms_px, min_fraction=min_fraction,
                  color=region if region.ndim == 3 else None)
    if forced is not None:  # a rival's fit, held to the checks the first fit was held to before the second looks
        if fourth is not None:  # side ``fourth`` only where the other three put it, as in the fit it rivals
            sides = [s for s in sides if s.index != fourth]
        fit, why_not = _fit_sides(x0, prior_sig, sides, camera, window, p3, pp, ends=False, **checks)
        if fit is not None and fourth is not None and len(sides) == 3:
            fit, sides = _with_fourth(grayf, x0, prior_sig, sides, fit, fourth, camera, window, p3, pp, relook,
                                      checks, rival_px, rival_depth)
        return fit, why_not, sides
    ran_past: list[int] = []
    fit, why_not = _fit_sides(x0, prior_sig, sides, camera, window, p3, pp, ran_past=ran_past, **checks)
    if fit is None and len(sides) == 4 and why_not.startswith("edges: residual"):
        found: list[tuple[EdgeFit, list[Side]]] = []
        for left_out in range(4):
            three = [s for s in sides if s.index != left_out]
            fit3, _ = _fit_sides(x0, prior_sig, three, camera, window, p3, pp, **checks)
            if fit3 is not None:
                found.append(_with_fourth(grayf, x0, prior_sig, three, fit3, left_out, camera, window, p3, pp,
                                          relook, checks, rival_px, rival_depth))
        best = [c for c in found if len(c[1]) == 4]
        if not best:  # three sides each: the opening cannot end where nothing changes across the side left out
            best = [c for c in found if region_step(region, c[0].params, _left_out(c[1]), window, camera)
                    >= min_region_step]
        if not best:
            return None, (f"{why_not} with all four sides, and no side left out leaves a fit whose fourth side "
                          f"is found or separates two regions"), sides
        if not _agree([c[0] for c in best], camera, window, rival_px, rival_depth):
            return None, (f"edges: residual too large with all four sides, and leaving one out gives "
                          f"{len(best)} fits that disagree"), sides
        fit, sides = min(best, key=lambda c: c[0].rms_px)
        return fit, "", sides
    if fit is None and len(sides) == 3 and ran_past:
        # three sides, one of them another edge (the horizon seen through the opening for its top or bottom),
        # and a side runs on past the corners so fitted: the top or the bottom (not the side that ran on)
        # taken at its next edge out instead; only a single answer, or answers that agree, stand
        found = []
        for k, s in enumerate(sides):
            if s.alt_px is None or s.index in (1, 3) or s.index in ran_past:
                continue
            alt, _ = find_side(grayf, x0, s.index, window, camera, search, sigma_px, min_grad, max_side_rms_px,
                                min_fraction, s.alt_px)
            if alt is None:
                continue
            trial = sides[:k] + [alt] + sides[k + 1:]
            fit2, _ = _fit_sides(x0, prior_sig, trial, camera, window, p3, pp, **checks)
            if fit2 is not None:
                found.append((fit2, trial))
        if found and _agree([c[0] for c in found], camera, window, rival_px, rival_depth):
            (fit, sides), why_not = found[0], ""
    if fit is not None and len(sides) == 3:
        missing = _left_out(sides)
        fit, sides = _with_fourth(grayf, x0, prior_sig, sides, fit, missing, camera, window, p3, pp, relook,
                                  checks, rival_px, rival_depth)
        if (len(sides) == 3 and fit.matches == 0
                and region_step(region, fit.params, missing, window, camera) < min_region_step):
            # the side not found lies where nothing changes: the same wall on both sides of it, where the
            # opening cannot end (its sides fitted with the horizon seen through it for its top or bottom)
            return None, f"edges: the {_SIDE_NAMES[missing]} side, not found, would lie where nothing changes", sides
    return fit, why_not, sides


_SIDE_NAMES = ("top", "right", "bottom", "left")
#: How far (px) a side left out of a fit, or not found at first, is searched for where the other sides put it.
_RELOOK_PX = 4.0
#: Of the edge points of a side so found, at least this fraction must be of its polarity: an edge between two
#: surfaces steps one way all along (the 444 such sides of right answers on 120 dark-room development flights:
#: 0.96 or more in 95 %), a line through a wall's grain both ways (4 of the 5 such sides of wrong ones: 0.52-0.68).
_RELOOK_PURITY = 0.9
#: With four sides, only a left or right side at least this strong (mean gradient, grey levels per px) is held
#: to end at its corners: a faint side (the opening about the wall's grey) is matched in strength by any
#: print's edge near a corner (SITL hard-7-64: a barcode's bars above the top-left corner, side gradient 6).
_FOUR_MIN_GRAD = 9.0


def _left_out(three: list[Side]) -> int:
    return next(i for i in range(4) if all(s.index != i for s in three))


def _with_fourth(grayf: np.ndarray, x0: np.ndarray, prior_sig: np.ndarray, three: list[Side], fit3: EdgeFit,
                 missing: int, camera: CameraModel, window: Window, p3, pp, relook: dict, checks: dict,
                 rival_px: float, rival_depth: float) -> tuple[EdgeFit, list[Side]]:
    """The fit of three sides with side ``missing`` searched for where they put it: the four sides' fit when
    that side is found and the four validate and agree with the three, else the three's."""
    s, _ = find_side(grayf, fit3.params, missing, window, camera, _RELOOK_PX, _RELOOK_PX, **relook)
    if s is None or s.purity < _RELOOK_PURITY or not _steps_alike(relook.get("color"), grayf, fit3.params, missing,
                                                                   camera, window):
        return fit3, three
    s = dataclasses.replace(s, second_look=True)
    four = sorted([*three, s], key=lambda o: o.index)
    fit4, _ = _fit_sides(x0, prior_sig, four, camera, window, p3, pp, **checks)
    if fit4 is None or not _agree([fit3, fit4], camera, window, rival_px, rival_depth):
        return fit3, three
    return fit4, four


def _steps_alike(color: np.ndarray | None, grayf: np.ndarray, x: np.ndarray, i: int, camera: CameraModel,
                 window: Window) -> bool:
    """Whether the step across side ``i`` of the opening at ``x`` (the mean colour beyond it minus within)
    goes the way of the steps across the ends of its two neighbours nearest it (their fifths there: the lit
    floor seen through the opening may take no more of a side): from the wall to what is seen through the
    opening on both.  A print's edge on the wall, where a fit of three sides with the horizon for the bottom
    puts the top, steps from wall to wall, often the other way.
    True when the side or both neighbours are too little in view to tell."""
    image = grayf if color is None else color
    m = side_means(image, x, i, window, camera)
    if m is None:  # near the frame's border: the 5 px either side of it
        m = side_means(image, x, i, window, camera, far_px=5.0)
    near = [side_means(image, x, (i + 1) % 4, window, camera, (0.0, 0.2)),
            side_means(image, x, (i - 1) % 4, window, camera, (0.8, 1.0))]
    steps = [u[0] - u[1] for u in near if u is not None]
    if m is None or not steps:
        return True
    return float(np.dot(m[0] - m[1], np.mean(steps, axis=0))) > 0.0


def _agree(fits: list[EdgeFit], camera: CameraModel, window: Window, rival_px: float, rival_depth: float) -> bool:
    """Whether the fits put the opening's centre within ``rival_px`` and its depth within ``rival_depth`` of
    the first's."""
    c0 = Q.diagonal_center(fits[0].corners_px)
    d0 = Q.width_depth_m(fits[0].corners_px, camera, window)
    for f in fits[1:]:
        c = Q.diagonal_center(f.corners_px)
        if math.hypot(c[0] - c0[0], c[1] - c0[1]) > rival_px \
                or abs(Q.width_depth_m(f.corners_px, camera, window) - d0) > rival_depth * d0:
            return False
    return True


def _fit_sides(x0: np.ndarray, prior_sig: np.ndarray, sides: list[Side], camera: CameraModel, window: Window,
               p3: np.ndarray | None, pp: np.ndarray | None, *, grayf: np.ndarray, max_prior_sigmas: float,
               max_center_sigma_px: float, max_depth_sigma: float, max_rms_px: float,
               min_matches: int, ran_past: list[int] | None = None, ends: bool = True) -> tuple[EdgeFit | None, str]:
    """The pose fitted to ``sides`` (and the point matches the fit explains) and validated: (fit, '') or
    (None, why not).  Fitted with no matches (which would pin the pose on the wall), a side whose edge runs
    on past a corner of the fitted opening (:func:`runs_past`) fails it: an opening's side ends at its
    corners, the wall beyond on both sides of its line, and a side that goes on belongs to a larger or
    shifted opening (this one's sides, fitted with the horizon seen through it taken for its top or
    bottom).  With four sides only the left and right sides are so checked, at their full strength: the
    horizon and an edge on the wall as far beyond the top make a W x H rectangle shifted up, past whose
    bottom corners the true sides go on.  ``ran_past`` gets that side's index; ``ends=False``: without the
    check."""
    fit = _fit_pose(x0, prior_sig, sides, camera, p3, pp)
    if fit is None:
        return None, "edges: pose fit failed"
    x, info, res = fit
    n_edge = sum(len(s.edge_px) for s in sides)
    if p3 is not None and len(p3):  # matches the fit does not explain are dropped, and the fit redone
        keep = np.hypot(*res[n_edge:].reshape(-1, 2).T) <= 2.0
        p3, pp = p3[keep], pp[keep]
        if len(p3) < min_matches:  # a match or two always fit what the edges leave free: no check on them
            p3 = pp = None
        fit = _fit_pose(x0, prior_sig, sides, camera, p3, pp)
        if fit is None:
            return None, "edges: pose fit failed"
        x, info, res = fit
    res = res[:n_edge]
    rms = float(np.sqrt(np.mean(res ** 2)))
    if rms > max_rms_px:
        return None, f"edges: residual {rms:.2f} px"
    dev = float(np.max(np.abs((x - x0) / prior_sig)))
    if dev > max_prior_sigmas:
        return None, f"edges: {dev:.1f} sigma from the prediction"
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return None, "edges: pose not constrained"
    # posterior sigma of the centre's pixel and of the depth
    jc = np.zeros((2, 6))
    c0 = project(x, np.zeros((1, 3)), camera)[0]
    for k in range(6):
        dx = np.zeros(6)
        dx[k] = 1e-4
        jc[:, k] = (project(x + dx, np.zeros((1, 3)), camera)[0] - c0) / 1e-4
    c_sig = float(np.sqrt(np.max(np.linalg.eigvalsh(jc @ cov @ jc.T))))
    # depth: z of the centre in the camera frame = tvec z
    d_sig = float(np.sqrt(cov[5, 5]) / max(0.1, x[5]))
    if c_sig > max_center_sigma_px:
        return None, f"edges: centre not constrained (sigma {c_sig:.1f} px)"
    if d_sig > max_depth_sigma:
        return None, f"edges: depth not constrained (sigma {100 * d_sig:.1f} %)"
    corners = project(x, corners3(window), camera)
    if ends and p3 is None:  # no matches on the wall pin which edges are the opening's corners
        four = len(sides) == 4
        for s in sides:
            if (not four or (s.index in (1, 3) and s.gradient >= _FOUR_MIN_GRAD)) \
                    and runs_past(grayf, corners, s, 1.0 if four else 0.5):
                if ran_past is not None:
                    ran_past.append(s.index)
                return None, f"edges: the {_SIDE_NAMES[s.index]} side runs on past a corner"
    if len(sides) == 4:  # the free lines must meet in the image of the W x H rectangle
        lines = [cv2.fitLine(s.edge_px.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).reshape(4) for s in sides]
        free = []
        for k in range(4):
            la, lb = lines[(k - 1) % 4], lines[k]
            qa, qb = np.array([la[2], la[3]]), np.array([lb[2], lb[3]])
            q = Q.line_intersection(qa, qa + la[:2], qb, qb + lb[:2])
            if q is None:
                return None, "edges: parallel sides"
            free.append(q)
        free = np.array(free)
        err = Q.rectangle_error(free, camera, window)
        if err > 0.1 or float(np.max(np.hypot(*(free - corners).T))) > 4.0:
            return None, f"edges: the four sides are not the W x H opening (rectangle error {err:.2f})"
    found = tuple(any(s.index == i for s in sides) for i in range(4))
    return EdgeFit(corners, found, rms, c_sig, d_sig, dev, int(len(res)), 0 if p3 is None else int(len(p3)),
                   tuple(float(v) for v in x)), ""


def _fit_pose(x0: np.ndarray, prior_sig: np.ndarray, sides: list[Side], camera: CameraModel,
              pts3: np.ndarray | None = None, pts_px: np.ndarray | None = None, iters: int = 8):
    """Gauss-Newton on the 6-DoF pose: Huber-weighted point-to-line distances (1 px) and point matches
    (1.5 px) + the prior; the Jacobian analytic (:func:`cv2.projectPoints`' own)."""
    x = x0.copy()
    wp = 1.0 / prior_sig ** 2
    data = _FitData.of(sides, pts3, pts_px)
    res, j = _residuals(x, data, camera)
    info = None
    for _ in range(iters):
        a = np.abs(res)
        w = np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-9))  # Huber, 1 px
        jw = j * w[:, None]
        info = j.T @ jw + np.diag(wp)
        grad = j.T @ (w * res) + wp * (x - x0)
        try:
            step = -np.linalg.solve(info, grad)
        except np.linalg.LinAlgError:
            return None
        x = x + step
        res, j = _residuals(x, data, camera)
        if not np.all(np.isfinite(res)):
            return None
        if np.max(np.abs(step[:3])) < 1e-6 and np.max(np.abs(step[3:])) < 1e-6:
            break
    return x, info, res


def simulated_prior(corners_px: np.ndarray, camera: CameraModel, window: Window, rng: np.random.Generator, *,
                    error_t_m: float = 0.03, error_r_rad: float = math.radians(1.5),
                    sigma_t_m: float = 0.04, sigma_r_rad: float = math.radians(3.0)) -> OpeningPrior:
    """For image sets: the true pose (from the true corners) with the error odometry makes, N(0, error) per
    axis, declared with ``sigma_*`` (larger than the error made, as a prudent mission would)."""
    pose = Q.solve_pose(np.asarray(corners_px, np.float64), camera, window)
    r, _ = cv2.Rodrigues(np.asarray(pose.rvec, np.float64))
    dr, _ = cv2.Rodrigues(rng.normal(0.0, error_r_rad, 3))
    rv, _ = cv2.Rodrigues(dr @ r)
    # a rotation error of the camera (it moves the opening across the image) and a translation error
    t = dr @ np.asarray(pose.center_cam_m, np.float64) + rng.normal(0.0, error_t_m, 3)
    return OpeningPrior(tuple(float(v) for v in rv.reshape(3)), tuple(float(v) for v in t), sigma_t_m, sigma_r_rad)
