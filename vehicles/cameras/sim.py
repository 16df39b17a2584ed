"""The ``sim`` camera source: frames rendered by the SITL world from the vehicle's reported pose.

With it the mission flies against any simulated autopilot (the scripted one of ``sitl.mavlink``, a PX4
or ArduPilot SITL): the scenario's room and box are built here too, and each exposure places the camera
where the autopilot says the vehicle is.  The vehicle's pose when the camera opens (its connection) is
taken to be the scenario's start pose, and its motion from there is the motion in the world: at boot a
PX4/ArduPilot EKF's origin is where the vehicle stands, and a second flight on the same autopilot starts
at the scenario's start again wherever the first one landed, facing the way the scenario faces (it ended
0.5 m out of the exit, facing away from the box: its 180 deg turned the room round, and the search found
no entrance).  Exposure at the scenario's frame rate, delivery after its latency, its sensor
noise and blur; stamps on the vehicle clock.  Each exposed pose is also scored against the box
(:attr:`truth`: clearance, penetrations of the box and room walls as collisions, entered/passed
through; touching the floor is not judged, the autopilot lands by itself), so a flight on an
external autopilot is judged as a simulated one is, at the frame rate while frames are streamed.  Rendering runs in one worker thread (it owns the GL
context), only while a ``frames()`` iterator is open.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import contextlib
import logging
import math
from typing import Any, AsyncIterator

from companion.config import CameraModel
from companion.errors import ConfigError
from vehicles.base import Frame, VehicleConnectionError, VehicleTimeout
from vehicles.cameras import FRAME_TIMEOUT_S, CameraSource

log = logging.getLogger(__name__)


class SimCamera(CameraSource):
    def __init__(self, scenario: Any = "paper-1") -> None:
        from sitl.scenarios import Scenario, resolve

        if not isinstance(scenario, Scenario):
            found = resolve(str(scenario))
            if len(found) != 1:
                raise ConfigError(f"camera sim:{scenario}: names {len(found)} scenarios; pick one")
            scenario = found[0]
        self.scenario = scenario
        self.name = f"sim:{scenario.name}"
        self.model: CameraModel = scenario.camera.model
        self._exec = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="sim-camera")
        self._world = None
        self._start: tuple[tuple[float, float, float], float] = ((0.0, 0.0, 0.0), 0.0)  # the world's
        self._anchor: tuple[tuple[float, float, float], float] = ((0.0, 0.0, 0.0), 0.0)  # the vehicle's
        self._vehicle = None
        self._task: asyncio.Task | None = None
        self._delivered: collections.deque[Frame] = collections.deque(maxlen=4)
        self._event = asyncio.Event()
        self._streams = 0
        self.frames_rendered = 0
        self._closed = False

    def _build(self) -> None:
        from sitl.world import World

        self._world = World(self.scenario, render=True)
        pose = self._world.pose()
        self._start = (tuple(float(v) for v in pose.position_ned_m), float(pose.yaw_rad))
        self._world.render_clean()  # the GL context and textures now, not in the first exposure

    async def open(self, vehicle: Any) -> None:
        if self._closed:
            raise VehicleConnectionError("this camera is closed")
        self._vehicle = vehicle
        await asyncio.get_running_loop().run_in_executor(self._exec, self._build)
        self.anchor(vehicle.telemetry())
        self._task = asyncio.create_task(self._run(), name="sim-camera")

    def anchor(self, tel: Any) -> None:
        """Take the vehicle's pose in ``tel`` (its telemetry) for the scenario's start pose."""
        self._anchor = (tuple(float(v) for v in tel.position_ned_m), float(tel.yaw_rad))

    def world_pose(self, tel: Any) -> tuple[tuple[float, float, float], float]:
        """Where the vehicle reported in ``tel`` is in the world: (NED position, yaw), its motion since
        :meth:`anchor` from the scenario's start pose."""
        (n0, e0, d0), yaw0 = self._anchor
        (sn, se, sd), start_yaw = self._start
        turn = start_yaw - yaw0
        c, s = math.cos(turn), math.sin(turn)
        n, e, d = tel.position_ned_m
        dn, de = n - n0, e - e0
        return (sn + c * dn - s * de, se + s * dn + c * de, sd + d - d0), math.remainder(tel.yaw_rad + turn,
                                                                                           2.0 * math.pi)

    def _render(self, tel: Any, t: float):
        w = self._world
        position, yaw = self.world_pose(tel)
        c, s = math.cos(yaw), math.sin(yaw)
        vf, vr, vd = tel.velocity_body_m_s
        w.set_pose(position, yaw, tel.roll_rad, tel.pitch_rad, (c * vf - s * vr, s * vf + c * vr, vd))
        w.score_pose(t, airborne=False)  # floor contacts not judged: the autopilot lands on its own
        return w.render_frame(t)

    @property
    def truth(self):
        """The :class:`sitl.truth.Truth` of the poses rendered so far (None before the camera opens)."""
        return None if self._world is None else self._world.truth

    async def _run(self) -> None:
        cam = self.scenario.camera
        period = 1.0 / cam.fps
        loop = asyncio.get_running_loop()
        seq = 0
        next_t = self._vehicle.clock()
        pending: collections.deque[tuple[float, Frame]] = collections.deque()
        while True:
            now = self._vehicle.clock()
            if now < next_t:
                await asyncio.sleep(next_t - now)
            t = self._vehicle.clock()
            next_t = max(next_t + period, t)
            if self._streams > 0:
                tel = self._vehicle.telemetry()
                try:
                    img = await loop.run_in_executor(self._exec, self._render, tel, t)
                except Exception as exc:
                    log.error("sim camera render failed: %s", exc)
                    continue
                self.frames_rendered += 1
                if self._vehicle.clock() - t < cam.latency_s + 3 * period:  # else too late: dropped
                    pending.append((t + cam.latency_s, Frame(image=img, time_s=t, seq=seq)))
            seq += 1
            now = self._vehicle.clock()
            while pending and pending[0][0] <= now:
                self._delivered.append(pending.popleft()[1])
                self._event.set()

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        if self._world is not None:
            w = self._world
            await asyncio.get_running_loop().run_in_executor(self._exec, w.close)
        self._exec.shutdown(wait=False)
        self._event.set()

    async def frames(self) -> AsyncIterator[Frame]:  # type: ignore[override]
        if self._task is None:
            raise VehicleConnectionError("the sim camera is not open (connect the vehicle first)")
        self._streams += 1
        try:
            while True:
                if self._closed:
                    raise VehicleConnectionError("the sim camera is closed")
                if self._delivered:
                    f = self._delivered.pop()
                    self._delivered.clear()
                    yield f
                    continue
                self._event.clear()
                try:
                    await asyncio.wait_for(self._event.wait(), FRAME_TIMEOUT_S)
                except asyncio.TimeoutError:
                    raise VehicleTimeout(f"sim camera: no frame for {FRAME_TIMEOUT_S} s") from None
        finally:
            self._streams -= 1
