"""A flight as Foxglove data: an MCAP file beside ``log.jsonl`` and, optionally, a live WebSocket view.

:class:`FoxgloveSink` is fed by :class:`companion.flightlog.FlightRecorder` one tick at a time (the tick's
log row, then its camera frame and observation) and logs the same messages to every sink of its own
``foxglove.Context``: the MCAP writer (``flight.mcap``) and, with ``live_port``, the Foxglove WebSocket
server (foxglove-sdk's), bound to ``127.0.0.1`` unless another host is given.  Channels:

=========================  ==============================  =============================================
topic                      schema                          what
=========================  ==============================  =============================================
``/camera/image``          ``foxglove.CompressedImage``    the camera frame the vision saw (JPEG)
``/camera/calibration``    ``foxglove.CameraCalibration``  K, distortion and size (with every frame)
``/vision/annotations``    ``foxglove.ImageAnnotations``   the detected opening, its centre, the target
``/vision/detection``      JSON ``companion.Detection``    the observation (centre, corners, depth ...)
``/control/errors``        JSON ``companion.Errors``       Y, Z errors (m), yaw error (px), depth (m)
``/control/command``       JSON ``companion.Command``      body velocity (FRD, m/s, deg/s) or an action
``/vehicle/telemetry``     JSON ``companion.Telemetry``    attitude, odometry, body velocity
``/vehicle/pose``          ``foxglove.PoseInFrame``        odometry pose in frame ``world_ned``
``/tf``                    ``foxglove.FrameTransform``     ``world_ned`` -> ``body_frd``
``/mission/phase``         ``foxglove.Log``                one message per phase change
``/tick``                  JSON ``companion.Tick``         the whole ``log.jsonl`` row (for replay)
=========================  ==============================  =============================================

Message times are the flight's time (``t_s`` of the row) added to the wall-clock time at which the
flight started, in nanoseconds.  foxglove-sdk is an optional dependency (``pip install
'narrow-passage-companion[foxglove]'``); :func:`available` says whether it is installed.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import CameraModel
from companion.errors import PassageError
from companion.vision.observation import WindowObservation

log = logging.getLogger(__name__)

MCAP_NAME = "flight.mcap"
TOPIC_IMAGE = "/camera/image"
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_ANNOTATIONS = "/vision/annotations"
TOPIC_DETECTION = "/vision/detection"
TOPIC_ERRORS = "/control/errors"
TOPIC_COMMAND = "/control/command"
TOPIC_TELEMETRY = "/vehicle/telemetry"
TOPIC_POSE = "/vehicle/pose"
TOPIC_TF = "/tf"
TOPIC_PHASE = "/mission/phase"
TOPIC_TICK = "/tick"

#: Channel topic -> schema name, as a reader finds them in the MCAP file.
SCHEMAS = {
    TOPIC_IMAGE: "foxglove.CompressedImage", TOPIC_CALIBRATION: "foxglove.CameraCalibration",
    TOPIC_ANNOTATIONS: "foxglove.ImageAnnotations", TOPIC_DETECTION: "companion.Detection",
    TOPIC_ERRORS: "companion.Errors", TOPIC_COMMAND: "companion.Command",
    TOPIC_TELEMETRY: "companion.Telemetry", TOPIC_POSE: "foxglove.PoseInFrame",
    TOPIC_TF: "foxglove.FrameTransform", TOPIC_PHASE: "foxglove.Log", TOPIC_TICK: "companion.Tick",
}

_NUM = {"type": ["number", "null"]}


def _object(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props}


_JSON_SCHEMAS = {
    TOPIC_DETECTION: _object("companion.Detection", {
        "phase": {"type": "string"}, "source": {"type": "string"}, "center_px": {"type": "array"},
        "corners_px": {"type": "array"}, "depth_m": _NUM, "yaw_error_px": _NUM, "confidence": _NUM,
        "partial": {"type": "boolean"}}),
    TOPIC_ERRORS: _object("companion.Errors", {
        "phase": {"type": "string"}, "y_error_m": _NUM, "z_error_m": _NUM, "yaw_error_px": _NUM,
        "depth_m": _NUM, "aligned": {"type": ["boolean", "null"]}, "lost_s": _NUM}),
    TOPIC_COMMAND: _object("companion.Command", {
        "forward_m_s": _NUM, "right_m_s": _NUM, "down_m_s": _NUM, "yaw_rate_deg_s": _NUM,
        "action": {"type": ["object", "null"]}}),
    TOPIC_TELEMETRY: _object("companion.Telemetry", {
        "roll_deg": _NUM, "pitch_deg": _NUM, "yaw_deg": _NUM, "pos_ned_m": {"type": "array"},
        "vel_body_m_s": {"type": "array"}}),
    TOPIC_TICK: _object("companion.Tick", {"t_s": {"type": "number"}, "phase": {"type": "string"}}),
}


def available() -> bool:
    """Whether foxglove-sdk is installed."""
    try:
        import foxglove  # noqa: F401
    except ImportError:
        return False
    return True


def _require_sdk():
    try:
        import foxglove
        import foxglove.channels
        import foxglove.messages
    except ImportError:
        raise PassageError("MCAP logs and the live view need foxglove-sdk: "
                           "pip install 'narrow-passage-companion[foxglove]' (or pip install foxglove-sdk)") from None
    return foxglove


def quaternion_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation body FRD -> world NED for Z-Y-X (yaw, pitch, roll) Euler angles."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


class FoxgloveSink:
    """Logs a flight's ticks to ``out_dir/flight.mcap`` and, with ``live_port``, to a live WebSocket view.

    ``live_port=0`` lets the system pick a free port (:attr:`live_port` then says which).
    ``jpeg_quality`` sets the camera frames' compression (95 keeps detections within a tenth of a pixel
    of the live ones on replay).
    """

    def __init__(self, out_dir: str | Path | None, camera: CameraModel, *, mcap: bool = True,
                 live_port: int | None = None, live_host: str = "127.0.0.1", jpeg_quality: int = 95,
                 start_wall_s: float | None = None):
        fg = _require_sdk()
        from foxglove import channels as ch

        if not 1 <= int(jpeg_quality) <= 100:
            raise PassageError(f"jpeg_quality must be 1..100, got {jpeg_quality!r}")
        self.camera = camera
        self.jpeg_quality = int(jpeg_quality)
        self._t0_ns = int((time.time() if start_wall_s is None else start_wall_s) * 1e9)
        self._ctx = fg.Context()
        self._writer = None
        self._server = None
        self.path: Path | None = None
        if mcap and out_dir is not None:
            self.path = Path(out_dir) / MCAP_NAME
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = fg.open_mcap(self.path, allow_overwrite=True, context=self._ctx)
        if live_port is not None:
            try:
                self._server = fg.start_server(name="companion", host=live_host, port=int(live_port),
                                               context=self._ctx)
            except Exception as exc:
                self.close()
                raise PassageError(f"cannot serve the live view on {live_host}:{live_port} ({exc}): "
                                   "pick another port with --live PORT") from None
            log.info("live view on ws://%s:%d (open it in Foxglove: Open connection > Foxglove WebSocket)",
                     live_host, self._server.port)
        c = self._ctx
        self._image = ch.CompressedImageChannel(TOPIC_IMAGE, context=c)
        self._calib = ch.CameraCalibrationChannel(TOPIC_CALIBRATION, context=c)
        self._annot = ch.ImageAnnotationsChannel(TOPIC_ANNOTATIONS, context=c)
        self._pose = ch.PoseInFrameChannel(TOPIC_POSE, context=c)
        self._tf = ch.FrameTransformChannel(TOPIC_TF, context=c)
        self._phase = ch.LogChannel(TOPIC_PHASE, context=c)
        self._json = {topic: fg.Channel(topic, schema=schema, context=c) for topic, schema in _JSON_SCHEMAS.items()}
        self._last_phase: str | None = None
        self._row: dict[str, Any] | None = None
        self.counts: dict[str, int] = {t: 0 for t in SCHEMAS}

    @property
    def live_port(self) -> int | None:
        """The port the live view listens on, or None without one."""
        return None if self._server is None else int(self._server.port)

    # ------------------------------------------------------------------------------------------
    def _stamp(self, t_s: float):
        from foxglove.messages import Timestamp

        ns = self._t0_ns + int(round(t_s * 1e9))
        return ns, Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def _log(self, topic: str, channel, msg, ns: int) -> None:
        channel.log(msg, log_time=ns)
        self.counts[topic] += 1

    def record(self, row: dict[str, Any]) -> None:
        """One tick's log row: errors, command, telemetry, pose, phase, the row itself."""
        from foxglove import messages as m

        self._row = row
        ns, ts = self._stamp(float(row["t_s"]))
        phase = str(row["phase"])
        if phase != self._last_phase:
            self._log(TOPIC_PHASE, self._phase, m.Log(timestamp=ts, level=m.LogLevel.Info, name="mission",
                                                      message=f"phase {phase}"), ns)
            self._last_phase = phase
        errors = {k: row.get(k) for k in ("y_error_m", "z_error_m", "yaw_error_px", "depth_m", "aligned", "lost_s")}
        self._log(TOPIC_ERRORS, self._json[TOPIC_ERRORS], {"phase": phase, **errors}, ns)
        cmd = row.get("cmd") or {"action": row.get("action")}
        self._log(TOPIC_COMMAND, self._json[TOPIC_COMMAND], cmd, ns)
        tel = row.get("tel")
        if tel:
            self._log(TOPIC_TELEMETRY, self._json[TOPIC_TELEMETRY], tel, ns)
            q = quaternion_from_euler(*(math.radians(tel[k]) for k in ("roll_deg", "pitch_deg", "yaw_deg")))
            x, y, z = (float(v) for v in tel["pos_ned_m"])
            self._log(TOPIC_POSE, self._pose, m.PoseInFrame(
                timestamp=ts, frame_id="world_ned",
                pose=m.Pose(position=m.Vector3(x=x, y=y, z=z), orientation=m.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))),
                ns)
            self._log(TOPIC_TF, self._tf, m.FrameTransform(
                timestamp=ts, parent_frame_id="world_ned", child_frame_id="body_frd",
                translation=m.Vector3(x=x, y=y, z=z), rotation=m.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])), ns)
        if row.get("obs") is not None:
            self._log(TOPIC_DETECTION, self._json[TOPIC_DETECTION], {"phase": phase, **row["obs"]}, ns)
        self._log(TOPIC_TICK, self._json[TOPIC_TICK], row, ns)

    def frame(self, image: np.ndarray, obs: WindowObservation | None) -> None:
        """The tick's camera frame (as the vision saw it, unannotated) and the detection drawn over it."""
        import cv2
        from foxglove import messages as m

        row = self._row or {"t_s": 0.0}
        ns, ts = self._stamp(float(row["t_s"]))
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:  # pragma: no cover - OpenCV encodes any uint8 BGR image
            log.warning("could not encode a camera frame for the MCAP log")
            return
        self._log(TOPIC_IMAGE, self._image, m.CompressedImage(timestamp=ts, frame_id="camera", format="jpeg",
                                                              data=jpeg.tobytes()), ns)
        cam = self.camera
        k = [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0]
        self._log(TOPIC_CALIBRATION, self._calib, m.CameraCalibration(
            timestamp=ts, frame_id="camera", width=cam.width, height=cam.height, distortion_model="plumb_bob",
            D=list(cam.dist_coeffs[:5]) + [0.0] * max(0, 5 - len(cam.dist_coeffs)), K=k,
            R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], P=[cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
            ns)
        self._log(TOPIC_ANNOTATIONS, self._annot, self._annotations(obs, ts, str(row.get("phase", ""))), ns)

    def _annotations(self, obs: WindowObservation | None, ts, phase: str):
        from foxglove import messages as m

        cam = self.camera
        red = m.Color(r=1.0, g=0.0, b=0.0, a=1.0)
        yellow = m.Color(r=1.0, g=1.0, b=0.0, a=1.0)
        circles = [m.CircleAnnotation(timestamp=ts, position=m.Point2(x=cam.cx, y=cam.cy), diameter=8.0,
                                      thickness=2.0, outline_color=red, fill_color=red)]
        points = []
        text = phase
        if obs is not None:
            colour = m.Color(r=1.0, g=0.8, b=0.0, a=1.0) if obs.source == "homography" else m.Color(r=0.0, g=1.0, b=0.0, a=1.0)
            points.append(m.PointsAnnotation(
                timestamp=ts, type=m.PointsAnnotationType.LineLoop, thickness=2.0, outline_color=colour,
                points=[m.Point2(x=float(x), y=float(y)) for x, y in np.asarray(obs.corners_px)]))
            cx, cy = (float(c) for c in obs.center_px)
            circles.append(m.CircleAnnotation(timestamp=ts, position=m.Point2(x=cx, y=cy), diameter=14.0,
                                              thickness=2.0, outline_color=yellow))
            points.append(m.PointsAnnotation(timestamp=ts, type=m.PointsAnnotationType.LineList, thickness=1.0,
                                             outline_color=yellow,
                                             points=[m.Point2(x=cam.cx, y=cam.cy), m.Point2(x=cx, y=cy)]))
            text += f"  D={obs.depth_m:.2f} m ({obs.source})"
        texts = [m.TextAnnotation(timestamp=ts, position=m.Point2(x=6.0, y=16.0), text=text, font_size=14.0,
                                  text_color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                                  background_color=m.Color(r=0.0, g=0.0, b=0.0, a=0.6))]
        return m.ImageAnnotations(timestamp=ts, circles=circles, points=points, texts=texts)

    def close(self) -> None:
        """Finish the MCAP file and stop the live server (safe to call twice)."""
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception:  # pragma: no cover - a log must never hide the flight's result
                log.exception("could not finish %s", self.path)
            self._writer = None
        if self._server is not None:
            self._server.stop()
            self._server = None
