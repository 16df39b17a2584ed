"""What the vision code reports about the entrance in one frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class WindowPose:
    """Metric pose of the entrance from its four corners (solvePnP), camera frame (x right, y down, z fwd).

    ``center_cam_m`` is the entrance centre; ``normal_yaw_rad`` is the angle, about the camera's y axis,
    between the optical axis and the entrance's normal pointing away from the camera (0 when the camera
    looks straight through the opening, positive when the vehicle must yaw right, clockwise seen from
    above, to face it squarely); ``reprojection_px`` is the RMS corner residual.
    """

    center_cam_m: tuple[float, float, float]
    normal_yaw_rad: float
    rvec: tuple[float, float, float]
    reprojection_px: float


@dataclass(frozen=True, eq=False)
class WindowObservation:
    """The entrance as seen in one image.

    * ``center_px``: the projection of the entrance centre, the intersection of the quad's diagonals (the
      paper's moments centre is in ``moments_center_px``; it is biased under perspective);
    * ``corners_px``: 4 x 2 float array, TL, TR, BR, BL in the image;
    * ``depth_m``: distance along the optical axis to the entrance centre; the metric pose from the four
      corners (solvePnP IPPE) where it could be computed, else Eq. 7 (D = f_x W_r / W_i with the mean of
      the top and bottom edge lengths).  The paper's Eq. 7 value is always in ``extra["depth_width_m"]``;
      it reads a few percent long when the entrance is seen obliquely;
    * ``yaw_error_px``: Eq. 8, right edge height minus left edge height; positive means yaw right;
    * ``confidence``: 0..1, how well the quad fits the known entrance;
    * ``partial``: some corners lie outside the image (Part 2 projects them from the homography);
    * ``source``: ``"contour"`` (Part 1) or ``"homography"`` (Part 2);
    * ``inliers``: homography inliers (Part 2 only);
    * ``pose``: metric pose from the four corners where it could be computed.
    """

    center_px: tuple[float, float]
    corners_px: np.ndarray
    depth_m: float
    yaw_error_px: float
    confidence: float = 1.0
    partial: bool = False
    source: str = "contour"
    moments_center_px: tuple[float, float] | None = None
    inliers: int | None = None
    pose: WindowPose | None = None
    extra: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        """Plain data for logs and the command line."""
        out: dict[str, object] = {
            "center_px": [round(float(c), 2) for c in self.center_px],
            "corners_px": [[round(float(x), 2), round(float(y), 2)] for x, y in self.corners_px],
            "depth_m": round(float(self.depth_m), 4),
            "yaw_error_px": round(float(self.yaw_error_px), 2),
            "confidence": round(float(self.confidence), 3),
            "partial": bool(self.partial),
            "source": self.source,
        }
        if self.moments_center_px is not None:
            out["moments_center_px"] = [round(float(c), 2) for c in self.moments_center_px]
        if self.inliers is not None:
            out["inliers"] = int(self.inliers)
        if self.pose is not None:
            out["pose"] = {
                "center_cam_m": [round(float(c), 4) for c in self.pose.center_cam_m],
                "normal_yaw_deg": round(float(np.degrees(self.pose.normal_yaw_rad)), 2),
                "reprojection_px": round(float(self.pose.reprojection_px), 3),
            }
        out.update({k: round(float(v), 4) for k, v in self.extra.items()})
        return out
