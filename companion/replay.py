"""Replaying a recorded flight: the vision and the controller, open loop, over recorded frames.

Sources (:func:`open_source`):

* a flight folder (``companion sim``/``fly`` output): its ``flight.mcap`` (the camera frames as the
  vision saw them, with each tick's log row: phase, telemetry, the flight's own detection);
* an ``.mcap`` file written by :class:`companion.foxglove_sink.FoxgloveSink`;
* a video file (MP4, MKV, AVI ... anything PyAV decodes), e.g. a Tello recording: no phases and no
  telemetry, so every frame is treated as ``mode`` (``entrance``: Part 1, ``exit``: Part 2 with a
  reference) with the vehicle level.

:func:`replay` runs :class:`companion.mission.Perception` (the flight's own vision, including the
in-flight capture of the Part 2 reference) and a :class:`~companion.control.passage.PassageController`
held in the recorded phase on every frame, and reports each tick like the flight log does, plus, where the
recording has the flight's own detection, how far the replayed centre is from it (``center_diff_px``).
Open loop: the recorded vehicle did what it did; the commands are what this code would have sent.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from companion.config import CameraModel, MissionConfig
from companion.errors import PassageError

log = logging.getLogger(__name__)

#: Recorded phases in which the flight ran a vision, and which one.
VISION_OF_PHASE = {"SEARCH": "entrance", "ALIGN": "entrance", "ALIGN_EXIT": "exit"}


@dataclass(frozen=True, eq=False)
class RecordedTick:
    """One recorded tick: its log row (None for a plain video) and the camera frame (None if none)."""

    t_s: float
    row: dict[str, Any] | None
    image: np.ndarray | None


class ReplaySource:
    """Recorded ticks and the camera they were taken with (``camera`` None: not recorded)."""

    def __init__(self, path: Path, kind: str, camera: CameraModel | None, ticks: Callable[[], Iterator[RecordedTick]],
                 count: int | None):
        self.path, self.kind, self.camera, self._ticks, self.count = path, kind, camera, ticks, count

    def __iter__(self) -> Iterator[RecordedTick]:
        return self._ticks()


def open_source(path: str | Path) -> ReplaySource:
    """A flight folder, an MCAP file or a video file, as recorded ticks."""
    p = Path(path)
    if p.is_dir():
        mcap = p / "flight.mcap"
        if mcap.is_file():
            return _mcap_source(mcap)
        raise PassageError(f"{p} has no flight.mcap (it was flown without foxglove-sdk installed); its "
                           "video.mp4 has the annotations drawn in and cannot be replayed. Install "
                           "'narrow-passage-companion[foxglove]' and fly again, or replay a raw camera video")
    if not p.is_file():
        raise PassageError(f"{p} does not exist: give a flight folder, an .mcap file or a video file")
    if p.suffix.lower() == ".mcap":
        return _mcap_source(p)
    return _video_source(p)


def _mcap_modules():
    try:
        from mcap.reader import make_reader
        from mcap_protobuf.decoder import DecoderFactory
    except ImportError:
        raise PassageError("reading MCAP needs the mcap packages: pip install "
                           "'narrow-passage-companion[foxglove]' (mcap, mcap-protobuf-support)") from None
    return make_reader, DecoderFactory


def mcap_summary(path: str | Path) -> dict[str, dict[str, Any]]:
    """Topic -> {"schema", "encoding", "messages"} of an MCAP file."""
    make_reader, _ = _mcap_modules()
    with Path(path).open("rb") as fh:
        summary = make_reader(fh).get_summary()
        if summary is None:
            raise PassageError(f"{path} has no summary section: the recording was cut off before it was closed")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        return {c.topic: {"schema": summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "",
                          "encoding": c.message_encoding, "messages": int(counts.get(c.id, 0))}
                for c in summary.channels.values()}


def _mcap_source(path: Path) -> ReplaySource:
    import cv2

    make_reader, DecoderFactory = _mcap_modules()
    camera = None
    count = None
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, cal in reader.iter_decoded_messages(topics=["/camera/calibration"]):
            k = list(cal.K)
            camera = CameraModel(k[0], k[4], k[2], k[5], int(cal.width), int(cal.height),
                                 tuple(d for d in cal.D) if any(cal.D) else ())
            break
    try:
        count = mcap_summary(path).get("/tick", {}).get("messages")
    except PassageError:
        count = None

    def ticks() -> Iterator[RecordedTick]:
        with path.open("rb") as fh:
            reader = make_reader(fh)
            factory = DecoderFactory()
            decoders: dict[int, Callable[[bytes], Any]] = {}
            pending: tuple[int, dict[str, Any]] | None = None
            for schema, channel, message in reader.iter_messages(topics=["/tick", "/camera/image"],
                                                                 log_time_order=True):
                if channel.topic == "/tick":
                    if pending is not None:
                        yield RecordedTick(float(pending[1]["t_s"]), pending[1], None)
                    pending = (message.log_time, json.loads(message.data))
                    continue
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                decoded = decoders[channel.id](message.data)
                img = cv2.imdecode(np.frombuffer(decoded.data, np.uint8), cv2.IMREAD_COLOR)
                if img is None:
                    log.warning("undecodable camera frame at %d ns skipped", message.log_time)
                    continue
                if pending is not None and pending[0] == message.log_time:
                    yield RecordedTick(float(pending[1]["t_s"]), pending[1], img)
                    pending = None
                else:
                    yield RecordedTick(message.log_time / 1e9, None, img)
            if pending is not None:
                yield RecordedTick(float(pending[1]["t_s"]), pending[1], None)

    return ReplaySource(path, "mcap", camera, ticks, count)


def _video_source(path: Path) -> ReplaySource:
    import av

    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            count = int(stream.frames) or None
    except (av.error.FFmpegError, IndexError) as exc:
        raise PassageError(f"cannot read {path} as a video ({exc}): give a flight folder, an .mcap file "
                           "or a video file PyAV can decode") from None

    def ticks() -> Iterator[RecordedTick]:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            for i, frame in enumerate(container.decode(stream)):
                t = float(frame.time) if frame.time is not None else i / float(stream.average_rate or 30)
                yield RecordedTick(t, None, frame.to_ndarray(format="bgr24"))

    return ReplaySource(path, "video", None, ticks, count)


def _telemetry(row: dict[str, Any] | None, t_s: float):
    from vehicles.base import Telemetry

    tel = (row or {}).get("tel")
    if not tel:
        return Telemetry(time_s=t_s, flying=True)
    return Telemetry(time_s=t_s, roll_rad=math.radians(tel["roll_deg"]), pitch_rad=math.radians(tel["pitch_deg"]),
                     yaw_rad=math.radians(tel["yaw_deg"]), position_ned_m=tuple(tel["pos_ned_m"]),
                     velocity_body_m_s=tuple(tel["vel_body_m_s"]), flying=True)


def replay(source: ReplaySource, config: MissionConfig | None = None, *, reference=None, mode: str = "entrance",
           recorder=None, on_tick: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run vision and controller over ``source``; returns the summary (rows go to ``recorder``/``on_tick``).

    ``mode`` is the vision for ticks without a recorded phase (plain videos): ``entrance`` or ``exit``.
    """
    from companion.control.passage import Phase, PassageController, Velocity
    from companion.mission import Perception, _round

    if mode not in ("entrance", "exit"):
        raise PassageError(f"mode must be 'entrance' or 'exit', got {mode!r}")
    config = config or MissionConfig()
    camera = source.camera or config.camera
    perception: Perception | None = None
    controller = PassageController(replace(config, camera=camera))
    diffs: list[float] = []
    both = only_flight = only_replay = frames = detections = 0
    for tick in source:
        row = tick.row
        phase = row["phase"] if row is not None else ("ALIGN" if mode == "entrance" else "ALIGN_EXIT")
        vision = (row or {}).get("vision") or VISION_OF_PHASE.get(phase, "none")
        obs = None
        if tick.image is not None:
            frames += 1
            h, w = tick.image.shape[:2]
            if perception is None or perception.camera.size != (w, h):
                cam = camera if camera.size == (w, h) else camera.scaled(w, h)
                if cam is not camera:
                    controller = PassageController(replace(config, camera=cam))
                perception = Perception(cam, config.window, reference, config.camera_mount, config.box)
            if vision != "none":
                # with the recorded pose, as in flight: the entrance's last detection hints the next frames
                # and the exit is predicted from the entrance (a plain video has no pose, and neither)
                tel = _telemetry(row, tick.t_s) if (row or {}).get("tel") else None
                seen_from = None if tel is None else controller.seen_from(tel, vision)
                obs = perception.observe(vision, tick.image, tick.t_s, seen_from)
                if obs is not None and tel is not None and vision == "entrance":
                    obs = perception.confirm(obs, tick.t_s, tel)
                detections += obs is not None
        recorded = (row or {}).get("obs")
        out: dict[str, Any] = {"t_s": round(tick.t_s, 4), "phase": phase}
        if row is not None and row.get("frame_seq") is not None:
            out["frame_seq"] = row["frame_seq"]
        if vision != "none" and tick.image is not None:
            if obs is not None and recorded is not None:
                both += 1
                d = math.dist(obs.center_px, recorded["center_px"])
                diffs.append(d)
                out["center_diff_px"] = round(d, 4)
            elif recorded is not None:
                only_flight += 1
            elif obs is not None and row is not None:
                only_replay += 1
        # the controller, held in the recorded phase
        if controller.phase.value != phase and phase in Phase.__members__:
            controller._enter(Phase(phase), tick.t_s)  # noqa: SLF001 - replay drives the phase itself
            controller.mission_started_s = controller.mission_started_s or tick.t_s
        if controller.mission_started_s is None:
            controller.mission_started_s = tick.t_s
        if phase in ("ALIGN", "ALIGN_EXIT", "SEARCH"):
            decision = controller.step(obs, _telemetry(row, tick.t_s), tick.t_s)
            info = controller.info
            out.update(y_error_m=_round(info.y_error_m, 5), z_error_m=_round(info.z_error_m, 5),
                       yaw_error_px=_round(info.yaw_error_px, 2), depth_m=_round(info.depth_m, 4),
                       aligned=info.aligned)
            if isinstance(decision, Velocity):
                c = decision.command
                out["cmd"] = {"forward_m_s": round(c.forward_m_s, 4), "right_m_s": round(c.right_m_s, 4),
                              "down_m_s": round(c.down_m_s, 4),
                              "yaw_rate_deg_s": round(math.degrees(c.yaw_rate_rad_s), 3)}
            else:
                out["action"] = {"type": type(decision).__name__}
                controller.pending = None  # open loop: the recording says what happened next
        if obs is not None:
            out["obs"] = obs.to_json()
        if row is not None and row.get("tel"):
            out["tel"] = row["tel"]
        if recorder is not None:
            recorder.record(out)
            if tick.image is not None:
                text = f"replay {phase}  t={tick.t_s:.2f}s"
                if out.get("depth_m") is not None:
                    text += f"\nD={out['depth_m']:.2f}m Y={out['y_error_m'] * 100:+.1f}cm Z={out['z_error_m'] * 100:+.1f}cm"
                recorder.frame(tick.image, obs, text)
        if on_tick is not None:
            on_tick(out)
    arr = np.array(diffs)
    return {
        "source": str(source.path), "kind": source.kind, "frames": frames, "detections": detections,
        "compared": both, "only_in_flight": only_flight, "only_in_replay": only_replay,
        "center_diff_px_median": round(float(np.median(arr)), 4) if diffs else None,
        "center_diff_px_max": round(float(arr.max()), 4) if diffs else None,
        "within_0_5_px": round(float((arr <= 0.5).mean()), 4) if diffs else None,
        "reference_captured": bool(perception is not None and perception.reference_captured_at is not None),
    }
