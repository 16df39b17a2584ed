"""The latest telemetry of a MAVLink vehicle, kept up to date by MAVSDK subscriptions.

Each subscription is one task (an ``async for`` over a MAVSDK ``subscribe_*`` generator, cleaned up when
the task is cancelled); :meth:`TelemetryState.snapshot` builds a :class:`vehicles.base.Telemetry` without
waiting.  MAVSDK units (degrees, ``_m_s``) are converted here; positions are the autopilot's local NED.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any, Callable, Coroutine

from vehicles.base import Telemetry, TelemetryLog

log = logging.getLogger(__name__)


class TelemetryState:
    def __init__(self) -> None:
        self.time_s = time.monotonic()
        self.position_ned_m = (0.0, 0.0, 0.0)
        self.velocity_ned_m_s = (0.0, 0.0, 0.0)
        self.roll_rad = self.pitch_rad = self.yaw_rad = 0.0
        self.yaw_rate_rad_s = 0.0
        self.mode_name = "UNKNOWN"
        self.mode_changed_s = -math.inf
        self.armed = False
        self.in_air = False
        self.landed_name = "UNKNOWN"
        self.battery_pct: float | None = None
        self.height_m: float | None = None
        self.connected = True
        self.rates_failed: tuple[str, ...] = ()
        self.counts: dict[str, int] = {}
        self.first_s: dict[str, float] = {}
        self.history = TelemetryLog()  # a snapshot per attitude or position update

    def _count(self, name: str) -> None:
        now = time.monotonic()
        self.time_s = now
        self.counts[name] = self.counts.get(name, 0) + 1
        self.first_s.setdefault(name, now)

    def rates_hz(self) -> dict[str, float]:
        """Measured message rate of each subscription since its first message."""
        now = time.monotonic()
        return {k: round((n - 1) / (now - self.first_s[k]), 1) for k, n in self.counts.items()
                if n > 1 and now > self.first_s[k]}

    # -- updates (one per subscription) -----------------------------------------------------------------
    def _pos(self, pv: Any) -> None:
        p, v = pv.position, pv.velocity
        vals = (p.north_m, p.east_m, p.down_m, v.north_m_s, v.east_m_s, v.down_m_s)
        if all(math.isfinite(x) for x in vals):
            self.position_ned_m = vals[:3]
            self.velocity_ned_m_s = vals[3:]
            self._count("position_velocity_ned")
            self.history.add(self.snapshot())

    def _att(self, e: Any) -> None:
        vals = (e.roll_deg, e.pitch_deg, e.yaw_deg)
        if all(math.isfinite(x) for x in vals):
            self.roll_rad, self.pitch_rad, self.yaw_rad = (math.radians(x) for x in vals)
            self.yaw_rad = (self.yaw_rad + math.pi) % (2 * math.pi) - math.pi
            self._count("attitude_euler")
            self.history.add(self.snapshot())

    def _rates(self, w: Any) -> None:
        if math.isfinite(w.yaw_rad_s):
            self.yaw_rate_rad_s = float(w.yaw_rad_s)

    def _mode(self, m: Any) -> None:
        name = getattr(m, "name", str(m))
        if name != self.mode_name:
            self.mode_name = name
            self.mode_changed_s = time.monotonic()
            log.info("flight mode %s", name)

    def _armed(self, a: bool) -> None:
        self.armed = bool(a)

    def _in_air(self, a: bool) -> None:
        self.in_air = bool(a)

    def _landed(self, s: Any) -> None:
        self.landed_name = getattr(s, "name", str(s))
        self._count("landed_state")

    def _battery(self, b: Any) -> None:
        pct = b.remaining_percent
        self.battery_pct = float(pct) if math.isfinite(pct) and 0 <= pct <= 100 else None

    def _distance(self, d: Any) -> None:
        x = d.current_distance_m
        ok = math.isfinite(x) and d.minimum_distance_m <= x <= d.maximum_distance_m
        self.height_m = float(x) if ok else None
        self._count("distance_sensor")

    def _connection(self, c: bool) -> None:
        if bool(c) != self.connected:
            log.warning("autopilot link %s", "back" if c else "lost (no heartbeat for 3 s)")
        self.connected = bool(c)

    def subscriptions(self, telemetry: Any, system: Any = None) -> list[tuple[str, Coroutine]]:
        """(name, coroutine) for every subscription task to run."""
        table: list[tuple[str, Callable[[], Any], Callable[[Any], None]]] = [
            ("position_velocity_ned", telemetry.subscribe_position_velocity_ned, self._pos),
            ("attitude_euler", telemetry.subscribe_attitude_euler, self._att),
            ("angular_velocity", telemetry.subscribe_attitude_angular_velocity_body, self._rates),
            ("flight_mode", telemetry.subscribe_flight_mode, self._mode),
            ("armed", telemetry.subscribe_armed, self._armed),
            ("in_air", telemetry.subscribe_in_air, self._in_air),
            ("landed_state", telemetry.subscribe_landed_state, self._landed),
            ("battery", telemetry.subscribe_battery, self._battery),
            ("distance_sensor", telemetry.subscribe_distance_sensor, self._distance),
        ]
        if system is not None:
            table.append(("connection", system.is_connected_state, self._connection))
        return [(name, _follow(name, sub, fn)) for name, sub, fn in table]

    def snapshot(self) -> Telemetry:
        n, e, d = self.velocity_ned_m_s
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return Telemetry(time_s=self.time_s, roll_rad=self.roll_rad, pitch_rad=self.pitch_rad,
                         yaw_rad=self.yaw_rad, position_ned_m=self.position_ned_m,
                         velocity_body_m_s=(c * n + s * e, -s * n + c * e, d), height_m=self.height_m,
                         battery_pct=self.battery_pct, flying=self.in_air)


async def _follow(name: str, subscribe: Callable[[], Any], update: Callable[[Any], None]) -> None:
    async for value in subscribe():
        try:
            update(value)
        except Exception:  # one odd value must not end the subscription
            log.exception("telemetry %s: bad value %r", name, value)
