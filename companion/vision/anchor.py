"""The motion prior of Part 2 re-anchored on the exit's own confident fixes (model-based tracking).

The prediction of the exit from the vehicle's motion (:class:`~companion.vision.track.OpeningPrior`)
carries the odometry's error since the entrance was last seen: a few centimetres, up to a quarter of the
frame at 0.6 m.  It is declared loose (4 cm, 3 deg) for that reason, and the edges' search around it is as
wide, wide enough to hold a rival edge (a print on the wall, the room's floor seen through the opening)
that leaves a side undecided.  Once the exit has been located with confidence, that error is known for the
frames that follow.  :class:`PriorAnchor` keeps it as the rigid correction, in the camera frame, that takes
the prediction to the fix, and applies it to the later predictions, declared tight (``AnchorSettings``:
1 cm, 1 deg) and loosening with the time since the fix (2 cm/s, 2 deg/s: the odometry's drift, and the
camera's turn, which a correction kept in the camera frame does not follow).  Once it is no tighter than the
prediction itself it is dropped.  Pure: times are passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.config import CameraModel, Window
from companion.errors import InvalidArgument
from companion.vision.track import OpeningPrior


@dataclass(frozen=True)
class AnchorSettings:
    """How tight a corrected prediction is declared right after a fix, and how fast it loosens."""

    sigma_t_m: float = 0.01
    sigma_r_rad: float = math.radians(1.0)
    growth_m_s: float = 0.02
    growth_rad_s: float = math.radians(2.0)

    def __post_init__(self) -> None:
        for name in ("sigma_t_m", "sigma_r_rad", "growth_m_s", "growth_rad_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidArgument(f"AnchorSettings.{name} must be a finite number > 0, got {v!r}")


class PriorAnchor:
    """The latest correction from a prediction to a fix; :meth:`apply` it to later predictions."""

    def __init__(self, settings: AnchorSettings = AnchorSettings()) -> None:
        self.settings = settings
        # (rot 3 x 3, shift 3, time of the fix): fix = (rot, shift) o prediction, camera frame
        self._fix: tuple[np.ndarray, np.ndarray, float] | None = None

    @property
    def active(self) -> bool:
        return self._fix is not None

    @property
    def time_s(self) -> float | None:
        """When the fix anchored on was made; None without one."""
        return None if self._fix is None else self._fix[2]

    def reset(self) -> None:
        self._fix = None

    def update(self, fix_corners_px: np.ndarray, prior: OpeningPrior, time_s: float, camera: CameraModel,
               window: Window) -> None:
        """Anchor on a fix (the opening's corners, TL, TR, BR, BL, px) of the frame whose (uncorrected)
        prediction was ``prior``; a fix with no metric pose leaves the anchor as it was."""
        try:
            fix = OpeningPrior.from_corners(np.asarray(fix_corners_px, np.float64), camera, window,
                                            sigma_t_m=self.settings.sigma_t_m, sigma_r_rad=self.settings.sigma_r_rad)
        except InvalidArgument:
            return
        r_fix, r_pred = _rotation(fix.rvec), _rotation(prior.rvec)
        rot = r_fix @ r_pred.T
        shift = np.asarray(fix.tvec_m, np.float64) - rot @ np.asarray(prior.tvec_m, np.float64)
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(shift))):
            return
        self._fix = (rot, shift, float(time_s))

    def apply(self, prior: OpeningPrior, time_s: float) -> OpeningPrior:
        """``prior`` corrected by the anchor, with its sigmas at the fix's grown by the time since (each no
        larger than ``prior``'s); ``prior`` itself when there is no anchor, when it has loosened to
        ``prior``'s sigmas (it is then dropped) or when time ran backwards (a new flight: dropped too)."""
        if self._fix is None:
            return prior
        rot_fix, shift, t_fix = self._fix
        dt = float(time_s) - t_fix
        st = self.settings.sigma_t_m + self.settings.growth_m_s * dt
        sr = self.settings.sigma_r_rad + self.settings.growth_rad_s * dt
        if dt < 0 or (st >= prior.sigma_t_m and sr >= prior.sigma_r_rad):
            self.reset()
            return prior
        rot = rot_fix @ _rotation(prior.rvec)
        t = rot_fix @ np.asarray(prior.tvec_m, np.float64) + shift
        rvec, _ = cv2.Rodrigues(rot)
        try:
            return OpeningPrior(tuple(float(v) for v in rvec.reshape(3)), tuple(float(v) for v in t),
                                min(st, prior.sigma_t_m), min(sr, prior.sigma_r_rad))
        except InvalidArgument:  # corrected to nowhere (not finite): the prediction as it is
            return prior


def _rotation(rvec) -> np.ndarray:
    r, _ = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3, 1))
    return r


__all__ = ["AnchorSettings", "PriorAnchor"]
