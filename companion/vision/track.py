"""Part 2 from the vehicle's own motion: the opening predicted from odometry, refined on its edges.

After ENTER and the half turn the vehicle knows, from Part 1 and its odometry, where the opening is to a
few centimetres and degrees.  :class:`OpeningPrior` holds that prediction: the opening's pose in the
camera frame (OpenCV: x right, y down, z forward; the opening's own frame x right, y down as the camera
sees it, z through it) and its 1-sigma uncertainty.  :func:`prior_from_odometry` makes one from the
opening's place in the odometry frame (world NED) and the vehicle's pose.

:func:`refine_on_edges` is model-based tracking (RAPiD-style): each side of the predicted opening is
searched for along its normals (first as a whole: the offset at which the mean gradient across all of its
profiles peaks, weighted by the prior; then profile by profile near that offset), a line is fitted to the
edge points of each side found, and the opening's 6-DoF pose is fitted to those points (point-to-line
distances, Huber-weighted) with the prior as a regulariser, so that sides out of view are held by the
prediction and sides in view by the image.  An answer is given only when it is validated:

* at least one near-horizontal and one near-vertical side found, each a straight edge along most of its
  visible length (RMS distance to its line <= ``max_side_rms_px``), all of one polarity;
* the fit's residuals small, the correction from the prior plausible (Mahalanobis per parameter
  <= ``max_prior_sigmas``), and the centre and depth well constrained by the measurements (their
  posterior 1-sigma <= ``max_center_sigma_px`` and ``max_depth_sigma``);
* with all four sides found, their free lines meet in a quad that is the image of the W x H rectangle
  (:func:`~companion.vision.quad.rectangle_error` <= 0.1) within a few pixels of the fitted one.

Everything here is a pure function of (image, camera, window, prior): no state, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.config import CameraModel, Window
from companion.errors import InvalidArgument
from companion.geometry import LEVEL_MOUNT, CameraMount
from companion.vision import quad as Q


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
        return _project(self.params, _corners3(window), camera)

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


def _corners3(window: Window) -> np.ndarray:
    c = np.zeros((4, 3), np.float64)
    c[:, :2] = window.corners_m()
    return c


def _project(x: np.ndarray, pts3: np.ndarray, camera: CameraModel) -> np.ndarray:
    p, _ = cv2.projectPoints(pts3.reshape(-1, 1, 3), x[:3], x[3:], camera.K, camera.dist_coeffs)
    return p.reshape(-1, 2)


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


@dataclass(frozen=True)
class _Side:
    index: int
    pts3: np.ndarray      # 3D sample points on the side (window frame)
    edge_px: np.ndarray   # measured edge points (image)
    rms_px: float
    sign: int
    agree: float = 1.0
    gradient: float = 0.0
    purity: float = 1.0   # of its edge points, the fraction of its polarity
    rival_out: float = 0.0  # the strongest other edge of its polarity beyond it (outward), relative to it
    rival_out_px: float = 0.0  # the outward rival's offset from the prediction (px, along the outward normal)


_T = np.linspace(0.06, 0.94, 28)
_BORDER_PX = 5.0  # edge points this close to the frame's border are not used


def _find_side(grayf: np.ndarray, x0: np.ndarray, i: int, window: Window, camera: CameraModel, search_px: float,
               sigma_px: float, min_grad: float, max_side_rms_px: float, min_fraction: float,
               at_px: float | None = None) -> tuple[_Side | None, str]:
    """Side ``i`` of the opening predicted at ``x0``, searched along its normals within ``search_px``; with
    ``at_px``, the edge at that offset from the prediction (the rival of a first search) instead of the
    one the prior's weight prefers."""
    c3 = _corners3(window)
    a3, b3 = c3[i], c3[(i + 1) % 4]
    pts3 = a3[None, :] + _T[:, None] * (b3 - a3)[None, :]
    p = _project(x0, np.vstack([pts3, a3, b3]), camera)  # the samples and the ends, each on its own
    p, ends = p[:-2], p[-2:]
    d = ends[1] - ends[0]
    ln = float(np.hypot(*d))
    if ln < 20 or not np.all(np.isfinite(p)):
        return None, "too short"
    d /= ln
    n = np.array([d[1], -d[0]])  # outward for a clockwise quad (v down)
    h, w = grayf.shape
    r = int(math.ceil(search_px)) + 4
    offs = np.arange(-r, r + 1, dtype=np.float64)
    # a profile counts where the side itself is in view (3 px either side of it); the part of its search
    # range beyond the frame samples the border replicated, flat, so no edge is found there
    inside = np.ones(len(p), bool)
    for e in (p + 3 * n, p - 3 * n):
        inside &= (e[:, 0] >= 1) & (e[:, 0] <= w - 2) & (e[:, 1] >= 1) & (e[:, 1] <= h - 2)
    if inside.sum() < 8 or inside.sum() * ln / len(p) < 25:
        return None, "out of view"
    p, pts3 = p[inside], pts3[inside]
    mx = (p[:, 0, None] + offs[None, :] * n[0]).astype(np.float32)
    my = (p[:, 1, None] + offs[None, :] * n[1]).astype(np.float32)
    prof = cv2.remap(grayf, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    g = (prof[:, 2:] - prof[:, :-2]) * 0.5                     # signed gradient along the outward normal
    o = offs[1:-1]
    gm = g.mean(axis=0)
    keep = np.abs(o) <= search_px
    weight = np.exp(-0.5 * (o / max(sigma_px, 1.0)) ** 2) * keep
    # agreement: per profile, is there an edge within 2 px of each offset?  Either polarity, profile by
    # profile: the room's floor across the opening makes it brighter than the wall above the horizon and
    # darker below, so one side can change polarity along its length
    ag = np.abs(g)
    am = ag.mean(axis=0)
    wrap = np.concatenate([ag[:, -2:], ag, ag[:, :2]], axis=1)  # local[:, j]: max of ag[:, j-2 .. j+2], cyclic
    local = np.maximum(np.maximum(np.maximum(wrap[:, :-4], wrap[:, 1:-3]), np.maximum(wrap[:, 2:-2], wrap[:, 3:-1])),
                       wrap[:, 4:])
    frac_all = (local >= np.maximum(min_grad, 0.3 * am)[None, :]).mean(axis=0)
    score = am * frac_all * weight
    k = int(np.argmax(score)) if at_px is None else int(np.argmin(np.abs(o - at_px)))
    if score[k] <= 0:
        return None, "no edge"
    frac, peak = float(frac_all[k]), float(am[k])
    if peak < min_grad or frac < min_fraction:
        return None, f"weak edge (gradient {peak:.1f}, {100 * frac:.0f} % of profiles)"
    # per profile: the strongest gradient within 3 px of the side's offset, sub-pixel
    lo, hi = max(1, k - 3), min(len(o) - 2, k + 3)
    j = np.argmax(ag[:, lo:hi + 1], axis=1)
    jj = np.clip(j + lo, 1, len(o) - 2)
    rows = np.arange(len(g))
    val = ag[rows, jj]
    ok = val >= max(min_grad * 0.6, 0.3 * peak)
    sg = np.sign(g[rows, jj])
    gl, gc, gr = sg * g[rows, jj - 1], sg * g[rows, jj], sg * g[rows, jj + 1]
    den = gl - 2 * gc + gr
    sub = np.where(np.abs(den) > 1e-6, 0.5 * (gl - gr) / np.where(np.abs(den) > 1e-6, den, 1.0), 0.0)
    off = o[jj] + np.clip(sub, -1, 1)
    sign = int(np.sign(np.sum(sg[ok]))) or 1
    purity = float(np.mean(sg[ok] == sign)) if ok.any() else 0.0
    # rivals: edges of the same polarity more than 3 px from the chosen one, unweighted by the prior
    ss = np.maximum(0.0, sign * gm) * frac_all * keep
    base = max(float(ss[k]), 1e-9)
    peak_at = np.zeros(len(ss), bool)
    peak_at[1:-1] = (ss[1:-1] >= ss[:-2]) & (ss[1:-1] >= ss[2:])
    far_out = peak_at & (o > o[k] + 3)
    rival_out = float(ss[far_out].max()) / base if far_out.any() else 0.0
    rival_out_px = float(o[far_out][np.argmax(ss[far_out])]) if far_out.any() else 0.0
    e = p + off[:, None] * n[None, :]
    # an edge at the frame's own border (its last columns or rows) is not the opening's
    ok &= (e[:, 0] >= _BORDER_PX) & (e[:, 0] <= w - 1 - _BORDER_PX) & (e[:, 1] >= _BORDER_PX) & (e[:, 1] <= h - 1 - _BORDER_PX)
    if ok.sum() < max(6, min_fraction * len(p)):
        return None, f"edge on {ok.sum()} of {len(p)} profiles"
    e, pts3 = e[ok], pts3[ok]
    for _ in range(2):  # a line through the edge points, outliers dropped
        vx, vy, x, y = cv2.fitLine(e.astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).reshape(4)
        dist = np.abs((e[:, 0] - x) * vy - (e[:, 1] - y) * vx)
        good = dist <= max(1.5, 2.5 * float(np.median(dist)))
        e, pts3 = e[good], pts3[good]
        if len(e) < max(6, min_fraction * inside.sum()):
            return None, "edge points not on a line"
    vx, vy, x, y = cv2.fitLine(e.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).reshape(4)
    rms = float(np.sqrt(np.mean(((e[:, 0] - x) * vy - (e[:, 1] - y) * vx) ** 2)))
    if rms > max_side_rms_px:
        return None, f"edge not straight (RMS {rms:.2f} px)"
    return _Side(i, pts3, e, rms, sign, frac, peak, purity, rival_out, rival_out_px), ""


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
    def of(sides: list[_Side], pts3: np.ndarray | None, pts_px: np.ndarray | None) -> "_FitData":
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
                    rival_px: float = 3.0, rival_depth: float = 0.03) -> tuple[EdgeFit | None, str]:
    """The opening refined on the edges of ``gray`` (H x W, uint8 or float32) from ``prior``; (fit, '') or
    (None, why not).

    ``points3`` / ``points_px``: optional point matches (wall points in the opening's frame, see
    :func:`wall_points`, and where they were matched in ``gray``), e.g. the few SIFT matches of a frame
    too plain for a homography: those the prediction puts within the search range take part in the fit
    (1.5 px, Huber) and pin what two sides leave free (the range); at least ``min_matches`` of them
    must agree with the fit, else none is used.

    A side with a rival, another edge of its polarity beyond it (outward) at least ``rival_ratio`` as strong
    (a horizon seen through the opening near a side makes one, inside it, of the same polarity), is tried
    there as well: when the opening fitted on the rival is validated too and puts the centre more than
    ``rival_px`` or the depth more than ``rival_depth`` elsewhere, the image does not decide which is the
    opening and no answer is given."""
    grayf = gray.astype(np.float32) if gray.dtype != np.float32 else gray
    grayf = cv2.GaussianBlur(grayf, (0, 0), 1.0)
    settings = dict(search_sigmas=search_sigmas, max_search_px=max_search_px, min_grad=min_grad,
                    max_side_rms_px=max_side_rms_px, min_fraction=min_fraction, max_prior_sigmas=max_prior_sigmas,
                    max_center_sigma_px=max_center_sigma_px, max_depth_sigma=max_depth_sigma, max_rms_px=max_rms_px,
                    points3=points3, points_px=points_px, min_matches=min_matches)
    fit, why, sides = _refine(grayf, prior, camera, window, None, **settings)
    if fit is None:
        return fit, why
    c0 = Q.diagonal_center(fit.corners_px)
    d0 = Q.width_depth_m(fit.corners_px, camera, window)
    unpinned = fit.matches == 0 and len(sides) < 4
    for s in sides:
        if s.rival_out < rival_ratio:
            continue
        name = ("top", "right", "bottom", "left")[s.index]
        if unpinned:
            # no match and no fourth side to tell which of the two edges is the opening's (the looser rule of
            # 599e1c0, which let a fit stand when beyond the rival looked less like the wall than between the
            # two edges, steered hard-7-5 along a wrong exit into the box's front wall)
            return None, (f"edges: the {name} side has a rival edge {s.rival_out_px:.0f} px out, and no match or "
                          f"fourth side decides")
        alt, _why, _sides = _refine(grayf, prior, camera, window, {s.index: s.rival_out_px}, **settings)
        if alt is None:
            continue
        c1 = Q.diagonal_center(alt.corners_px)
        d1 = Q.width_depth_m(alt.corners_px, camera, window)
        moved = math.hypot(c1[0] - c0[0], c1[1] - c0[1])
        if moved > rival_px or abs(d1 - d0) > rival_depth * d0:
            return None, (f"edges: the {name} side has a rival edge {s.rival_out_px:.0f} px out that fits as well "
                          f"(centre {moved:.1f} px, depth {100 * abs(d1 - d0) / d0:.1f} % apart)")
    return fit, ""


def _refine(grayf: np.ndarray, prior: OpeningPrior, camera: CameraModel, window: Window,
            forced: dict[int, float] | None, *, search_sigmas: float, max_search_px: float, min_grad: float,
            max_side_rms_px: float, min_fraction: float, max_prior_sigmas: float, max_center_sigma_px: float,
            max_depth_sigma: float, max_rms_px: float, points3: np.ndarray | None, points_px: np.ndarray | None,
            min_matches: int) -> tuple[EdgeFit | None, str, list[_Side]]:
    """:func:`refine_on_edges` on the blurred image, without the rivals' check; ``forced``: side index ->
    the offset (px from the prediction) at which its edge is taken.  (fit, why, the sides used)."""
    x0 = prior.params
    sigma_px = prior.sigma_px(camera)
    search = min(max_search_px, search_sigmas * sigma_px)
    sides, why = [], []
    for i in range(4):
        s, reason = _find_side(grayf, x0, i, window, camera, search, sigma_px, min_grad, max_side_rms_px,
                               min_fraction, None if forced is None else forced.get(i))
        if s is None:
            why.append(f"{('top', 'right', 'bottom', 'left')[i]}: {reason}")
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
        gate = np.hypot(*(_project(x0, p3, camera) - pp).T) <= search
        p3, pp = p3[gate], pp[gate]
    fit = _fit_pose(x0, prior_sig, sides, camera, p3, pp)
    if fit is None:
        return None, "edges: pose fit failed", sides
    x, info, res = fit
    n_edge = sum(len(s.edge_px) for s in sides)
    if p3 is not None and len(p3):  # matches the fit does not explain are dropped, and the fit redone
        keep = np.hypot(*res[n_edge:].reshape(-1, 2).T) <= 2.0
        p3, pp = p3[keep], pp[keep]
        if len(p3) < min_matches:  # a match or two always fit what the edges leave free: no check on them
            p3 = pp = None
        fit = _fit_pose(x0, prior_sig, sides, camera, p3, pp)
        if fit is None:
            return None, "edges: pose fit failed", sides
        x, info, res = fit
    res = res[:n_edge]
    rms = float(np.sqrt(np.mean(res ** 2)))
    if rms > max_rms_px:
        return None, f"edges: residual {rms:.2f} px", sides
    dev = float(np.max(np.abs((x - x0) / prior_sig)))
    if dev > max_prior_sigmas:
        return None, f"edges: {dev:.1f} sigma from the prediction", sides
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return None, "edges: pose not constrained", sides
    # posterior sigma of the centre's pixel and of the depth
    jc = np.zeros((2, 6))
    c0 = _project(x, np.zeros((1, 3)), camera)[0]
    for k in range(6):
        dx = np.zeros(6)
        dx[k] = 1e-4
        jc[:, k] = (_project(x + dx, np.zeros((1, 3)), camera)[0] - c0) / 1e-4
    c_sig = float(np.sqrt(np.max(np.linalg.eigvalsh(jc @ cov @ jc.T))))
    # depth: z of the centre in the camera frame = tvec z
    d_sig = float(np.sqrt(cov[5, 5]) / max(0.1, x[5]))
    if c_sig > max_center_sigma_px:
        return None, f"edges: centre not constrained (sigma {c_sig:.1f} px)", sides
    if d_sig > max_depth_sigma:
        return None, f"edges: depth not constrained (sigma {100 * d_sig:.1f} %)", sides
    corners = _project(x, _corners3(window), camera)
    if len(sides) == 4:  # the free lines must meet in the image of the W x H rectangle
        lines = [cv2.fitLine(s.edge_px.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).reshape(4) for s in sides]
        free = []
        for k in range(4):
            la, lb = lines[(k - 1) % 4], lines[k]
            qa, qb = np.array([la[2], la[3]]), np.array([lb[2], lb[3]])
            q = Q.line_intersection(qa, qa + la[:2], qb, qb + lb[:2])
            if q is None:
                return None, "edges: parallel sides", sides
            free.append(q)
        free = np.array(free)
        err = Q.rectangle_error(free, camera, window)
        if err > 0.1 or float(np.max(np.hypot(*(free - corners).T))) > 4.0:
            return None, f"edges: the four sides are not the W x H opening (rectangle error {err:.2f})", sides
    found = tuple(any(s.index == i for s in sides) for i in range(4))
    return EdgeFit(corners, found, rms, c_sig, d_sig, dev, int(len(res)), 0 if p3 is None else int(len(p3))), "", sides


def _fit_pose(x0: np.ndarray, prior_sig: np.ndarray, sides: list[_Side], camera: CameraModel,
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
