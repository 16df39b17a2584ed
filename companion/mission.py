"""The mission loop: vehicle frames -> vision -> phase machine -> vehicle commands, with failsafes.

``await fly(vehicle, config)`` flies the whole passage on any connected :class:`vehicles.Vehicle`:

* one control tick per camera frame; the newest frame only: frames older than ``max_frame_age_s`` on
  the vehicle clock are dropped and counted (``stale_frames``), as are frames the backend skipped
  because the loop was slower than the camera (gaps in ``Frame.seq``: ``skipped_frames``); a phase that
  flies velocity commands without vision (the moves into and out of the box) still ticks on frames;
* vision runs in a worker thread, off the event loop, so telemetry and command I/O keep flowing;
* timestamps end to end: each tick logs the frame's exposure time, its age when it arrived, the
  vision time and the frame-to-command latency (wall clock, excluding the camera's own latency);
* any exception, cancellation (Ctrl-C, SIGTERM through :mod:`companion.signals`) or vehicle error ends in
  hold and then land: never a vehicle left with its last velocity;
* the flight record (:mod:`companion.flightlog`) survives every end: an action cut short is logged as
  ``interrupted``, the safe stop's hold and landing are logged before they start, and ``summary.json`` is
  written on success, failure, cancellation and crash alike, with ``ended`` and ``reason``;
* the geometry flown with is explicit: the vehicle's camera when it knows it, and the vehicle's entrance
  and box when it knows its world (``geometry="vehicle"``, the default) or the config's
  (``geometry="config"``); the choice is logged and written to the summary (``geometry``).

The Part 2 reference comes from ``reference=`` (an image of the exit and its corners) or, when there is
none, is captured in flight: once turned to face the exit with the whole opening in view, the frame in
which the bright opening is detected becomes the reference and its corners the reference corners.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from companion import signals
from companion.config import Box, CameraModel, CameraMount, MissionConfig, Window
from companion.geometry import LEVEL_MOUNT
from companion.control.passage import (
    Decision,
    Hold,
    Land,
    Move,
    Outcome,
    PassageController,
    Phase,
    Takeoff,
    TickInfo,
    Velocity,
)
from companion.errors import ConfigError, PassageError, VisionInputError
from companion.flightlog import FlightRecorder
from companion.vision.observation import WindowObservation
from vehicles.base import Frame, Telemetry, Vehicle, VehicleError

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class ExitReference:
    """A reference image of the exit for Part 2 and the opening's corners in it (TL, TR, BR, BL)."""

    image: np.ndarray
    corners_px: np.ndarray

    @staticmethod
    def load(image_path: str | Path, corners_px: Any) -> "ExitReference":
        import cv2

        img = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
        if img is None:
            raise PassageError(f"cannot read the reference image {image_path}: give a PNG or JPEG file")
        corners = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
        return ExitReference(img, corners)


class Perception:
    """The vision the current phase needs: Part 1 outside, Part 2 inside (:class:`companion.vision.exit.ExitFinder`:
    the reference given or captured in flight, the homography, the opening predicted from the vehicle's
    motion and refined on its edges, the bright opening).  Where the entrance is in the odometry frame is
    kept from Part 1's poses (:class:`companion.vision.exit.OpeningMemory`) and predicts the exit; the last
    entrance detection, carried over by the vehicle's motion, is the next frames' hint to Part 1 (for up to
    ``hint_max_age_s``: an entrance whose edges show in some frames and not in others, its inside lit about
    as the face, is refined where it must be rather than lost)."""

    #: How long (s) the last entrance detection hints where to look in the frames after it.
    hint_max_age_s = 8.0

    def __init__(self, camera: CameraModel, window: Window, reference: ExitReference | None = None,
                 mount: CameraMount = LEVEL_MOUNT, box: Box = Box()):
        from companion.vision.confirm import EntranceConfirmer
        from companion.vision.detector import WindowDetector
        from companion.vision.exit import ExitFinder, OpeningMemory

        self.camera = camera
        self.window = window
        self.entrance = WindowDetector(camera, window, box=box)  # the face around the opening: this box's
        self.exit = ExitFinder(camera, window, *((reference.image, reference.corners_px) if reference else ()))
        self.opening = OpeningMemory(mount=mount)
        self.confirmer = EntranceConfirmer(mount=mount)
        # the last entrance detection, carried over by the vehicle's motion as the next frames' hint
        self.last_entrance = OpeningMemory(mount=mount)

    @property
    def locator(self):
        return self.exit.locator

    @property
    def reference_captured_at(self) -> float | None:
        return self.exit.reference_captured_at

    @property
    def capture_failures(self) -> int:
        return self.exit.capture_failures

    def observe(self, mode: str, image: np.ndarray, time_s: float, tel: Telemetry | None = None) -> WindowObservation | None:
        """``tel``: the vehicle's pose at the frame, for the exit's prediction (none without it)."""
        if mode == "entrance":
            return self.entrance.detect(image, hint_px=self._entrance_hint(time_s, tel))
        if mode != "exit":
            return None
        prior = None
        if tel is not None:
            prior = self.opening.exit_prior(tel.position_ned_m, tel.roll_rad, tel.pitch_rad, tel.yaw_rad)
        return self.exit.observe(image, time_s, prior)

    def _entrance_hint(self, time_s: float, tel: Telemetry | None) -> np.ndarray | None:
        """Where the last entrance detection (up to ``hint_max_age_s`` old) puts the entrance in this frame."""
        seen = self.last_entrance
        if tel is None or seen.time_s is None or not 0.0 <= time_s - seen.time_s <= self.hint_max_age_s:
            return None
        hint = seen.entrance_corners_px(self.camera, self.window, tel.position_ned_m, tel.roll_rad, tel.pitch_rad,
                                        tel.yaw_rad)
        return hint if hint is not None and np.all(np.isfinite(hint)) else None

    def confirm(self, obs: WindowObservation, time_s: float, tel: Telemetry) -> WindowObservation:
        """The entrance detection with the multi-frame verdict in ``extra`` (``confirmed``, ``contradicted``,
        ``confirm_frames``, ``confirm_spread_m``, ``confirm_baseline_m``; see
        :class:`companion.vision.confirm.EntranceConfirmer`): the same place in the odometry frame while the
        vehicle moves, as a real opening is and a look-alike print is not.  The entrance's place in the
        odometry frame is remembered for the exit's prediction.  Only Part 1's own contour answers are
        confirmed; anything else (no pose, another source) comes back as it is."""
        if obs.pose is None or obs.source != "contour":
            return obs
        v = self.confirmer.update(obs.pose.center_cam_m, time_s, tel.position_ned_m, tel.roll_rad,
                                  tel.pitch_rad, tel.yaw_rad)
        if v.confirmed or (self.opening.center_ned_m is None and not v.contradicted):
            self.opening.update(obs.pose, time_s, tel.position_ned_m, tel.roll_rad, tel.pitch_rad, tel.yaw_rad)
        if not v.contradicted:
            self.last_entrance.update(obs.pose, time_s, tel.position_ned_m, tel.roll_rad, tel.pitch_rad, tel.yaw_rad)
        return replace(obs, extra={**obs.extra, **v.as_extra()})


@dataclass(frozen=True)
class FlightResult:
    """How a flight ended, with the figures the command line reports."""

    success: bool
    phase: str
    reason: str
    duration_s: float
    ticks: int
    stale_frames: int
    skipped_frames: int
    phase_durations_s: dict[str, float]
    latency_ms_p50: float | None
    latency_ms_p99: float | None
    vision_ms_p50: float | None
    reference_captured: bool
    out: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = {
            "success": self.success, "phase": self.phase, "reason": self.reason,
            "duration_s": round(self.duration_s, 3), "ticks": self.ticks, "stale_frames": self.stale_frames,
            "skipped_frames": self.skipped_frames,
            "phase_durations_s": {k: round(v, 3) for k, v in self.phase_durations_s.items()},
            "latency_ms_p50": _round(self.latency_ms_p50), "latency_ms_p99": _round(self.latency_ms_p99),
            "vision_ms_p50": _round(self.vision_ms_p50), "reference_captured": self.reference_captured,
            "out": self.out,
        }
        d.update(self.extra)
        return d


def _round(x: float | None, nd: int = 2) -> float | None:
    return None if x is None else round(x, nd)


def _telemetry_json(tel: Telemetry) -> dict[str, Any]:
    return {
        "roll_deg": round(math.degrees(tel.roll_rad), 2), "pitch_deg": round(math.degrees(tel.pitch_rad), 2),
        "yaw_deg": round(math.degrees(tel.yaw_rad), 2),
        "pos_ned_m": [round(p, 3) for p in tel.position_ned_m],
        "vel_body_m_s": [round(v, 3) for v in tel.velocity_body_m_s],
    }


def flown_geometry(vehicle: Vehicle, config: MissionConfig, source: str) -> tuple[MissionConfig, dict[str, Any]]:
    """The config the mission flies with and a record of where its camera, entrance and box came from."""
    if source not in ("vehicle", "config"):
        raise ConfigError(f"geometry must be 'vehicle' or 'config', got {source!r}")
    camera = vehicle.camera or config.camera
    info: dict[str, Any] = {"camera": "vehicle" if vehicle.camera is not None else "config"}
    if camera != config.camera:
        log.info("flying with the camera of %s (fx %.1f, %dx%d), not the config's", vehicle.name, camera.fx,
                 camera.width, camera.height)
        config = replace(config, camera=camera)
    mount = vehicle.camera_mount
    info["camera_mount"] = "config" if mount is None else "vehicle"
    if mount is not None and mount != config.camera_mount:
        log.info("flying with the camera mount of %s (tilt %.1f deg, offset %s m), not the config's",
                 vehicle.name, math.degrees(mount.tilt_rad), mount.offset_frd_m)
        config = replace(config, camera_mount=mount)
    known = vehicle.passage_geometry
    differs = known is not None and (known.window != config.window or known.box != config.box)
    if known is not None and source == "vehicle":
        info["passage"] = "vehicle"
        if differs:
            log.warning("flying with the entrance (%.3f x %.3f m) and box of %s's world, not the config's "
                        "(%.3f x %.3f m); pass geometry='config' to fly the config's", known.window.width_m,
                        known.window.height_m, vehicle.name, config.window.width_m, config.window.height_m)
            config = replace(config, window=known.window, box=known.box)
    else:
        info["passage"] = "config"
        if differs:
            log.warning("flying with the config's entrance (%.3f x %.3f m) and box although %s's world has "
                        "%.3f x %.3f m (geometry='config')", config.window.width_m, config.window.height_m,
                        vehicle.name, known.window.width_m, known.window.height_m)
    info.update(window_m=[config.window.width_m, config.window.height_m],
                box_m=[config.box.width_m, config.box.height_m, config.box.depth_m],
                vehicle_world_differs=bool(differs))
    log.info("geometry: camera from the %s, entrance and box from the %s", info["camera"], info["passage"])
    return config, info


def _cancel_reason(exc: BaseException) -> str:
    if isinstance(exc, asyncio.CancelledError):
        return exc.args[0] if exc.args and isinstance(exc.args[0], str) else "cancelled"
    return f"{type(exc).__name__}: {exc}"


class _Mission:
    """One flight's state; :func:`fly` is the public entry point."""

    def __init__(self, vehicle: Vehicle, config: MissionConfig, reference: ExitReference | None,
                 out_dir: Path | None, video: bool, max_frame_age_s: float,
                 on_tick: Callable[[dict[str, Any]], None] | None, mcap: bool | None = None,
                 live_port: int | None = None, live_host: str = "127.0.0.1", geometry: str = "vehicle"):
        config, self.geometry = flown_geometry(vehicle, config, geometry)
        camera = config.camera
        self.vehicle = vehicle
        self.config = config
        self.controller = PassageController(config)
        self.perception = Perception(camera, config.window, reference, config.camera_mount, config.box)
        self.recorder = FlightRecorder(out_dir, camera, video=video) if out_dir is not None else None
        self.foxglove = _foxglove_sink(out_dir, camera, mcap, live_port, live_host)
        self.max_frame_age_s = max_frame_age_s
        self.on_tick = on_tick
        self.executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="vision")
        self.ticks = 0
        self.stale = 0
        self.skipped = 0
        self.bad_frames = 0
        self.latencies_ms: list[float] = []
        self.vision_ms: list[float] = []
        self._last_seq: int | None = None
        self._stale_since: float | None = None
        self.started_s = 0.0
        self._vision_mode = "none"
        self.ended: str | None = None  # "cancelled", "error" or "crashed" when an exception ended the flight
        self._in_flight: tuple | None = None  # the tick whose action is being executed, for the log
        self._velocity_sent = False  # the last tick sent a velocity command (not an action)
        self._history_s = -math.inf  # the newest backend telemetry row handed to the controller
        self._history_failed = False

    async def run(self) -> FlightResult:
        frames = self.vehicle.frames().__aiter__()
        self.started_s = self.vehicle.clock()
        try:
            while not self.controller.finished:
                await self._tick(frames)
        except (Exception, asyncio.CancelledError) as exc:
            reason = _cancel_reason(exc)
            handled = isinstance(exc, (PassageError, OSError))
            self.ended = "cancelled" if isinstance(exc, asyncio.CancelledError) else "error" if handled \
                else "crashed"
            log.error("mission stopped (%s): holding and landing", reason)
            self._record_interrupted()
            await asyncio.shield(self._safe_stop(reason))
            if not handled:
                raise
        finally:
            self.executor.shutdown(wait=False, cancel_futures=True)
            with contextlib.suppress(Exception):
                await frames.aclose()  # type: ignore[attr-defined]
        return self._result()

    async def _safe_stop(self, reason: str) -> None:
        """Hold, then land; each step tried even if the one before failed, and logged before it starts."""
        self.controller.abort(reason, self.vehicle.clock())
        for phase, step in ((Phase.HOLD, self.vehicle.hold), (Phase.LAND, self.vehicle.land)):
            self._record_safe_stop(phase, reason)
            try:
                await step()
            except Exception as exc:  # keep going: landing matters more than the error
                log.error("%s failed during the safe stop: %s", step.__name__, exc)
        self.controller.stopped()

    def _hand_history(self) -> None:
        """The backend's telemetry rows since the last ones to the controller, so that a frame is read with
        the attitude it was exposed at (:meth:`Vehicle.telemetry_history`; its ticks alone are a camera
        period apart).  A backend whose history fails is read without it, said once."""
        try:
            rows = self.vehicle.telemetry_history(self._history_s)
        except Exception as exc:  # noqa: BLE001 - an optional extra: the flight goes on without it
            if not self._history_failed:
                self._history_failed = True
                log.warning("the vehicle's telemetry history failed (%s): frames are read with the attitude "
                            "of the controller's ticks", exc)
            return
        if rows:
            self.controller.record_telemetry(rows)
            self._history_s = rows[-1].time_s

    def _record_interrupted(self) -> None:
        """Log the tick whose action (a move, a turn ...) an exception cut short."""
        pending, self._in_flight = self._in_flight, None
        if pending is not None:
            with contextlib.suppress(Exception):
                self._record(*pending, interrupted=True)

    def _record_safe_stop(self, phase: Phase, reason: str) -> None:
        try:
            now = self.vehicle.clock()
            row: dict[str, Any] = {"t_s": round(now - self.started_s, 4), "phase": phase.value,
                                   "action": {"type": phase.value.title(), "safe_stop": reason}}
            with contextlib.suppress(Exception):
                row["tel"] = _telemetry_json(self.vehicle.telemetry())
            if self.recorder is not None:
                self.recorder.record(row)
            if self.foxglove is not None:
                self.foxglove.record(row)
            if self.on_tick is not None:
                self.on_tick(row)
        except Exception as exc:  # the record must never keep the vehicle from landing
            log.error("could not log the safe stop: %s", exc)

    async def _tick(self, frames) -> None:
        ctl = self.controller
        frame: Frame | None = None
        obs: WindowObservation | None = None
        vision_ms = None
        t_frame_wall = time.perf_counter()
        self._vision_mode = ctl.vision  # logged with the tick: replays run the same vision on the frame
        if ctl.vision == "none" and self._velocity_sent:
            # velocity commands without vision (the tracked moves into and out of the box): the next frame is
            # the tick's clock, so that they go out at the camera's rate (without it the loop spun, never
            # letting time pass)
            frame = await frames.__anext__()
            self._count_skips(frame)
        elif ctl.vision != "none":
            frame = await frames.__anext__()
            t_frame_wall = time.perf_counter()
            now = self.vehicle.clock()
            self._count_skips(frame)
            age = now - frame.time_s
            if age > self.max_frame_age_s:
                self.stale += 1
                self._stale_since = self._stale_since if self._stale_since is not None else now
                stale_for = now - self._stale_since
                if stale_for >= self.config.timeouts.lost_abort_after_s:
                    ctl.abort(f"camera frames have arrived {age:.2f} s old (limit {self.max_frame_age_s} s) "
                              f"for {stale_for:.1f} s: check the video link", now)
                elif stale_for < self.config.timeouts.lost_hold_after_s:
                    return  # drop it and take the next one
            else:
                self._stale_since = None
                mode = ctl.vision
                self._hand_history()
                pose = ctl.seen_from(ctl.exposure_pose(frame.time_s, self.vehicle.telemetry()), mode)
                t0 = time.perf_counter()
                try:
                    obs = await asyncio.get_running_loop().run_in_executor(
                        self.executor, self.perception.observe, mode, frame.image, frame.time_s, pose)
                except VisionInputError as exc:  # a corrupt frame is a frame without an observation
                    self.bad_frames += 1
                    log.warning("frame %d unusable: %s", frame.seq, exc)
                vision_ms = (time.perf_counter() - t0) * 1000.0
                self.vision_ms.append(vision_ms)
        tel = self.vehicle.telemetry()
        now = self.vehicle.clock()
        if obs is not None and ctl.vision == "entrance":
            obs = self.perception.confirm(obs, frame.time_s, ctl.exposure_pose(frame.time_s, tel))
        decision = ctl.step(obs, tel, now, frame_time_s=frame.time_s if vision_ms is not None else None)
        info = ctl.info  # what the decision was made on, before an action moves the phase on
        self._in_flight = (frame, obs, tel, now, info, decision, vision_ms, None)
        latency_ms = await self._execute(decision, t_frame_wall if frame is not None and self._vision_mode != "none"
                                         else None)
        self._velocity_sent = isinstance(decision, Velocity)
        self._in_flight = None
        self._record(frame, obs, tel, now, info, decision, vision_ms, latency_ms)

    def _count_skips(self, frame: Frame) -> None:
        if self._last_seq is not None and frame.seq > self._last_seq + 1:
            self.skipped += frame.seq - self._last_seq - 1
        self._last_seq = frame.seq

    async def _execute(self, decision: Decision, t_frame_wall: float | None) -> float | None:
        v, ctl = self.vehicle, self.controller
        if isinstance(decision, Velocity):
            await v.send_velocity(decision.command)
            if t_frame_wall is None:
                return None
            ms = (time.perf_counter() - t_frame_wall) * 1000.0
            self.latencies_ms.append(ms)
            return ms
        try:
            if isinstance(decision, Takeoff):
                await v.takeoff(decision.height_m)
            elif isinstance(decision, Move):
                await v.move_relative(decision.forward_m, decision.right_m, decision.down_m, decision.speed_m_s)
            elif isinstance(decision, Land):
                await v.land()
            elif isinstance(decision, Hold):
                await v.hold()
        except VehicleError as exc:
            log.error("%s failed: %s", type(decision).__name__, exc)
            ctl.action_failed(v.clock(), exc)
            if not isinstance(decision, Land):
                with contextlib.suppress(VehicleError):
                    await v.hold()
            return None
        ctl.action_done(v.clock())
        return None

    def _record(self, frame: Frame | None, obs: WindowObservation | None, tel: Telemetry, now: float,
                info: TickInfo, decision: Decision, vision_ms: float | None, latency_ms: float | None,
                interrupted: bool = False) -> None:
        self.ticks += 1
        row: dict[str, Any] = {
            "t_s": round(now - self.started_s, 4), "phase": info.phase.value,
            "y_error_m": _round(info.y_error_m, 5), "z_error_m": _round(info.z_error_m, 5),
            "yaw_error_px": _round(info.yaw_error_px, 2), "depth_m": _round(info.depth_m, 4),
            "aligned": info.aligned, "lost_s": round(info.lost_s, 3),
        }
        if frame is not None:
            row.update(frame_seq=frame.seq, frame_age_s=round(now - frame.time_s, 4), vision=self._vision_mode)
        if obs is not None:
            row["obs"] = obs.to_json()
        if isinstance(decision, Velocity):
            c = decision.command
            row["cmd"] = {"forward_m_s": round(c.forward_m_s, 4), "right_m_s": round(c.right_m_s, 4),
                          "down_m_s": round(c.down_m_s, 4), "yaw_rate_deg_s": round(math.degrees(c.yaw_rate_rad_s), 3)}
        else:
            row["action"] = {"type": type(decision).__name__, **{k: round(v, 4) if isinstance(v, float) else v
                                                                 for k, v in vars(decision).items()},
                             "took_s": round(self.vehicle.clock() - now, 3)}
        if interrupted:
            row["interrupted"] = True
        row["tel"] = _telemetry_json(tel)
        row["vision_ms"] = _round(vision_ms, 3)
        row["latency_ms"] = _round(latency_ms, 3)
        if self.recorder is not None:
            self.recorder.record(row)
            if frame is not None:
                text = f"{info.phase.value}  t={row['t_s']:.2f}s"
                if info.depth_m is not None:
                    text += f"\nD={info.depth_m:.2f}m Y={info.y_error_m * 100:+.1f}cm Z={info.z_error_m * 100:+.1f}cm"
                self.recorder.frame(frame.image, obs, text)
        if self.foxglove is not None:
            try:
                self.foxglove.record(row)
                if frame is not None:
                    self.foxglove.frame(frame.image, obs)
            except Exception:  # a log must never end a flight: drop the MCAP/live output, keep flying
                log.exception("the MCAP log / live view failed; the flight goes on without it")
                with contextlib.suppress(Exception):
                    self.foxglove.close()
                self.foxglove = None
        if self.on_tick is not None:
            self.on_tick(row)

    def close_logs(self, summary: dict[str, Any] | None = None) -> None:
        """Close the outputs, the flight folder's record first; a failing one does not stop the others."""
        if self.recorder is not None:
            self.recorder.close(summary)
        if self.foxglove is not None:
            try:
                self.foxglove.close()
            except Exception as exc:
                log.error("could not close the MCAP log / live view: %s", exc)
            self.foxglove = None

    def _result(self) -> FlightResult:
        ctl = self.controller
        end = self.vehicle.clock()
        outcome = ctl.outcome or Outcome(False, "mission ended without an outcome")
        durations: dict[str, float] = {}
        log_ = ctl.phase_log
        for i, (phase, t0) in enumerate(log_):
            t1 = log_[i + 1][1] if i + 1 < len(log_) else end
            durations[phase.value] = durations.get(phase.value, 0.0) + (t1 - t0)
        last = [p for p, _ in log_ if p not in (Phase.LAND, Phase.HOLD)]
        reached = last[-1].value if not outcome.success and last else ctl.phase.value

        def pct(xs: list[float], q: float) -> float | None:
            return float(np.percentile(xs, q)) if xs else None

        return FlightResult(
            success=outcome.success, phase=reached, reason=outcome.reason,
            duration_s=end - self.started_s, ticks=self.ticks, stale_frames=self.stale,
            skipped_frames=self.skipped, phase_durations_s=durations,
            latency_ms_p50=pct(self.latencies_ms, 50), latency_ms_p99=pct(self.latencies_ms, 99),
            vision_ms_p50=pct(self.vision_ms, 50),
            reference_captured=self.perception.reference_captured_at is not None,
            out=str(self.recorder.out) if self.recorder is not None else None,
            extra={"bad_frames": self.bad_frames, "exit_by": outcome.exit_by,
                   "frame_rate_hz": round(1.0 / ctl.rates.period_s, 2),
                   "frame_latency_ms": round(1000.0 * ctl.rates.latency_s, 1), "geometry": self.geometry,
                   "ended": self.ended or ("completed" if outcome.success else "failed")},
        )

    def finish(self, summarize: Callable[[dict[str, Any]], dict[str, Any]] | None) -> None:
        """Write the flight record: summary (on every end), log, video, plots and the MCAP log."""
        if self.recorder is None:
            self.close_logs()
            return
        summary: dict[str, Any] | None = None
        try:
            summary = self._result().to_json()
            stop = signals.stop_request()
            if stop is not None:
                summary["signal"] = {**stop.to_json(), "t_s": None if stop.vehicle_time_s is None
                                     else round(stop.vehicle_time_s - self.started_s, 4)}
            if summarize is not None:
                try:
                    summary = summarize(summary)
                except Exception:
                    log.exception("the summary hook failed: writing the mission's own summary")
        except Exception:  # never lose the log and the video over the summary
            log.exception("could not build the flight summary")
        self.close_logs(summary)


def _foxglove_sink(out_dir: Path | None, camera: CameraModel, mcap: bool | None, live_port: int | None,
                   live_host: str):
    """The MCAP log (``mcap``: True, False, or None for "when foxglove-sdk is installed") and live view."""
    from companion import foxglove_sink

    want_mcap = out_dir is not None and (foxglove_sink.available() if mcap is None else mcap)
    if not want_mcap and live_port is None:
        return None
    return foxglove_sink.FoxgloveSink(out_dir, camera, mcap=want_mcap, live_port=live_port, live_host=live_host)


async def fly(vehicle: Vehicle, config: MissionConfig | None = None, *, reference: ExitReference | None = None,
              out_dir: str | Path | None = None, video: bool = True, max_frame_age_s: float = 0.5,
              on_tick: Callable[[dict[str, Any]], None] | None = None, mcap: bool | None = None,
              live_port: int | None = None, live_host: str = "127.0.0.1", geometry: str = "vehicle",
              summarize: Callable[[dict[str, Any]], dict[str, Any]] | None = None) -> FlightResult:
    """Fly the passage mission on a connected ``vehicle`` and return how it ended.

    ``out_dir`` gets the flight log, plots and video (see :mod:`companion.flightlog`); ``on_tick`` is
    called with each tick's log row (for progress display).  ``mcap`` writes ``out_dir/flight.mcap``
    (default: when foxglove-sdk is installed); ``live_port`` serves the same channels over the Foxglove
    WebSocket protocol on ``live_host`` (see :mod:`companion.foxglove_sink`).  Vehicle errors and
    failsafes end the flight in a landing and are reported in the result; cancellation (and a signal,
    under :func:`companion.signals.run`) and unexpected errors land, write the record and re-raise.

    ``geometry``: ``"vehicle"`` flies with the entrance and box of the vehicle's own world when it knows
    one (:attr:`vehicles.base.Vehicle.passage_geometry`, the simulator), ``"config"`` with the config's;
    the camera is the vehicle's whenever it knows it.  ``summarize`` turns the mission's summary into the
    one written to ``summary.json`` (a simulator adds its ground truth); it runs on every end.
    """
    mission = _Mission(vehicle, config or MissionConfig(), reference,
                       Path(out_dir) if out_dir is not None else None, video, max_frame_age_s, on_tick,
                       mcap, live_port, live_host, geometry)
    with signals.flying(vehicle):
        try:
            result = await mission.run()
        except BaseException:
            mission.finish(summarize)
            raise
    mission.finish(summarize)
    return result


__all__ = ["ExitReference", "FlightResult", "Perception", "flown_geometry", "fly"]
