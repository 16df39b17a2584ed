"""Flight outputs: one folder per flight with the tick log, the paper's plots and an annotated video.

* ``log.jsonl``: one JSON object per control tick (phase, observation, errors, command, telemetry,
  timings), written as the flight goes: each row is flushed to the operating system when it is written
  (a crash or a kill of the process loses nothing) and the file is fsynced at every phase change and at
  the end (a power cut loses at most the current phase);
* ``plots.png``: Y error, Z error, yaw error and depth against time with the phases marked (the paper's
  Fig. 11-14), drawn with matplotlib;
* ``video.mp4``: the camera frames with the detection, the reference point and the phase drawn on them,
  encoded H.264 with PyAV as a fragmented MP4 (a fragment per key frame, every :data:`VIDEO_GOP` frames,
  flushed as it is written), so that a video cut short by a crash still decodes up to its last fragment;
* ``summary.json``: the flight's summary (the same object ``companion sim --json`` prints), written on
  every end of a flight, success, failure, cancellation or crash, by :func:`write_summary` alone
  (atomically: a reader sees the old file or the new one, never half of one).
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import CameraModel
from companion.vision.observation import WindowObservation

log = logging.getLogger(__name__)

PHASE_COLOURS = {
    "TAKEOFF": "#999999", "SEARCH": "#c49c00", "ALIGN": "#1f77b4", "ENTER": "#2ca02c", "TURN": "#9467bd",
    "ALIGN_EXIT": "#d62728", "EXIT": "#17becf", "LAND": "#555555", "HOLD": "#555555",
}


#: Video frames per key frame (and per MP4 fragment): what a crash can cost of the video.
VIDEO_GOP = 15


def write_summary(out_dir: str | Path, summary: dict[str, Any]) -> Path:
    """Write ``summary.json`` in ``out_dir`` atomically (temporary file, fsync, rename); the one writer."""
    out = Path(out_dir)
    path = out / "summary.json"
    tmp = out / ".summary.json.tmp"
    with tmp.open("w", encoding="utf-8") as fh:
        fh.write(json.dumps(summary, indent=2) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


class FlightRecorder:
    """Writes one flight's folder.  Use as a context manager or call :meth:`close`."""

    def __init__(self, out_dir: str | Path, camera: CameraModel, *, video: bool = True, fps: float = 30.0):
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.camera = camera
        self._log = (self.out / "log.jsonl").open("w", encoding="utf-8")
        self._rows: list[dict[str, Any]] = []
        self._phase: str | None = None
        self.summary: dict[str, Any] | None = None
        self._video = None
        self._stream = None
        self._fps = fps
        if video:
            self._open_video()

    def _open_video(self) -> None:
        try:
            import av
        except ImportError:  # pragma: no cover - av is a base dependency
            log.warning("PyAV is not installed: no video")
            return
        self._video = av.open(str(self.out / "video.mp4"), "w", options={
            "movflags": "frag_keyframe+empty_moov+default_base_moof", "flush_packets": "1"})
        codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        options = {"preset": "ultrafast", "crf": "26", "tune": "zerolatency"} if codec == "libx264" else {}
        options["g"] = str(VIDEO_GOP)
        self._stream = self._video.add_stream(codec, rate=int(round(self._fps)), options=options)
        self._stream.width = self.camera.width - self.camera.width % 2
        self._stream.height = self.camera.height - self.camera.height % 2
        self._stream.pix_fmt = "yuv420p"
        self._stream.codec_context.thread_count = 1

    def record(self, row: dict[str, Any]) -> None:
        """Append one tick to the log: flushed at once, fsynced when the phase changes."""
        self._rows.append(row)
        if self._log.closed:
            return
        try:
            self._log.write(json.dumps(row, separators=(",", ":")) + "\n")
            self._log.flush()
            phase = row.get("phase")
            if phase != self._phase:
                self._phase = phase
                self.sync()
        except OSError as exc:  # a full disk must not end the flight: keep flying, keep the rows in memory
            log.error("cannot write %s (%s): the rest of this flight's log is lost", self.out / "log.jsonl", exc)
            with _suppress_logged("could not close the log"):
                self._log.close()

    def sync(self) -> None:
        """Push the log to the disk (fsync)."""
        if not self._log.closed:
            self._log.flush()
            os.fsync(self._log.fileno())

    def frame(self, image: np.ndarray, obs: WindowObservation | None, text: str) -> None:
        """Annotate and encode one camera frame."""
        if self._stream is None:
            return
        import av
        import cv2

        shape = getattr(image, "shape", ())
        if (len(shape) != 3 or shape[2] != 3 or getattr(image, "dtype", None) != np.uint8
                or shape[0] < self._stream.height or shape[1] < self._stream.width):
            log.debug("frame of shape %s not written to the video", shape)
            return
        img = image.copy()
        ref = (int(round(self.camera.cx)), int(round(self.camera.cy)))
        if obs is not None:
            quad = np.round(obs.corners_px).astype(np.int32).reshape(-1, 1, 2)
            colour = (0, 200, 255) if obs.source == "homography" else (0, 255, 0)
            cv2.polylines(img, [quad], True, colour, 2, cv2.LINE_AA)
            c = (int(round(obs.center_px[0])), int(round(obs.center_px[1])))
            cv2.circle(img, c, 7, (0, 255, 255), 2, cv2.LINE_AA)
            cv2.line(img, ref, c, (0, 255, 255), 1, cv2.LINE_AA)
        cv2.circle(img, ref, 4, (0, 0, 255), -1, cv2.LINE_AA)
        for i, line in enumerate(text.split("\n")):
            y = 16 + 16 * i
            cv2.putText(img, line, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(img, line, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        img = img[: self._stream.height, : self._stream.width]
        try:
            for packet in self._stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img),
                                                                         format="bgr24")):
                self._video.mux(packet)
        except Exception as exc:  # the video must not end the flight; what was written stays decodable
            log.error("video encoding failed (%s): no more video for this flight", exc)
            self._stream = None
            with _suppress_logged("could not close the video"):
                self._video.close()

    def close(self, summary: dict[str, Any] | None = None) -> None:
        """Write the summary, close the log and the video, draw the plots.  Safe to call twice.

        The summary goes first (the step that must not be lost); each later step is tried even if the
        one before failed.
        """
        if summary is not None:
            try:
                write_summary(self.out, summary)
                self.summary = summary
            except OSError:
                log.exception("could not write %s", self.out / "summary.json")
        if self._log.closed:
            return
        try:
            self.sync()
        except OSError:
            log.exception("could not sync %s", self.out / "log.jsonl")
        self._log.close()
        if self._stream is not None:
            try:
                for packet in self._stream.encode():
                    self._video.mux(packet)
            except Exception:  # the fragments already written stay decodable
                log.exception("could not finish the video")
            finally:
                self._stream = None
                with _suppress_logged("could not close the video"):
                    self._video.close()
        with _suppress_logged("could not draw the flight plots"):  # a plot must never hide the result
            plot_flight(self._rows, self.out / "plots.png")

    def __enter__(self) -> "FlightRecorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _suppress_logged:
    """``with _suppress_logged(msg):`` logs an exception with ``msg`` and goes on."""

    def __init__(self, message: str):
        self.message = message

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None and issubclass(exc_type, Exception):
            log.error("%s: %s", self.message, exc)
            return True
        return False


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``log.jsonl``."""
    with Path(path).open(encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]


def plot_flight(rows: list[dict[str, Any]], path: str | Path) -> None:
    """The paper's plots: Y error, Z error, yaw error and depth against time, phases shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["t_s"] for r in rows], dtype=float) if rows else np.zeros(0)

    def series(key: str) -> np.ndarray:
        return np.array([r.get(key) if r.get(key) is not None else math.nan for r in rows], dtype=float)

    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    panels = [("y_error_m", "Y error [m]"), ("z_error_m", "Z error [m]"), ("yaw_error_px", "yaw error [px]"),
              ("depth_m", "depth D [m]")]
    # A phase lasts from its first row to the next row of another phase (an action's row spans the action).
    spans: list[tuple[str, float, float]] = []
    for i, r in enumerate(rows):
        end = rows[i + 1]["t_s"] if i + 1 < len(rows) else r["t_s"] + r.get("action", {}).get("took_s", 0.0)
        if spans and spans[-1][0] == r["phase"]:
            spans[-1] = (r["phase"], spans[-1][1], end)
        else:
            spans.append((r["phase"], r["t_s"], end))
    for ax, (key, label) in zip(axes, panels):
        ax.plot(t, series(key), ".-", ms=2, lw=0.8, color="black")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        for phase, t0, t1 in spans:
            ax.axvspan(t0, max(t1, t0 + 1e-3), color=PHASE_COLOURS.get(phase, "#cccccc"), alpha=0.12, lw=0)
    top = axes[0]
    for phase, t0, _ in spans:
        top.annotate(phase, (t0, 1.0), xycoords=("data", "axes fraction"), fontsize=7, rotation=90,
                     va="top", ha="left", color=PHASE_COLOURS.get(phase, "black"))
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Passage flight: errors and depth against time")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
