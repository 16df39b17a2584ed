"""A small PID with explicit time, a clamped integral, derivative on the measurement and output limits.

Error convention: ``update(measurement, time_s, setpoint)`` uses ``error = measurement - setpoint``; the
measurement here is the target's offset from the vehicle (Y_e, Z_e, psi_e of the paper), so a positive
error asks for a positive command towards the target (Eq. 12-14 of the paper).

* The derivative acts on the measurement, not on the error, so a change of setpoint gives no kick, and
  it is low-pass filtered with time constant ``derivative_tau_s`` (pixels and depths are noisy).
* The integral is clamped so that its contribution ``ki * integral`` never exceeds ``integral_limit``
  (anti-windup), and it does not grow while the output is saturated in the same direction.
* Time is passed in; the first update after :meth:`reset`, or after a gap longer than ``max_dt_s``,
  has no derivative or integral term (it only measures).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.config import PidGains
from companion.errors import InvalidArgument


@dataclass
class Pid:
    gains: PidGains
    output_limit: float
    integral_limit: float | None = None
    derivative_tau_s: float = 0.05
    max_dt_s: float = 0.5
    _integral: float = field(default=0.0, init=False)
    _last_measurement: float | None = field(default=None, init=False)
    _last_time_s: float | None = field(default=None, init=False)
    _derivative: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        if not self.output_limit > 0:
            raise InvalidArgument(f"output_limit must be > 0, got {self.output_limit!r}")
        if self.integral_limit is None:
            self.integral_limit = 0.5 * self.output_limit

    def reset(self) -> None:
        """Forget the integral and the derivative history (call on phase changes)."""
        self._integral = 0.0
        self._last_measurement = None
        self._last_time_s = None
        self._derivative = 0.0

    @property
    def integral(self) -> float:
        return self._integral

    def update(self, measurement: float, time_s: float, setpoint: float = 0.0) -> float:
        """The command for ``measurement`` at ``time_s``, limited to +-``output_limit``."""
        if not (math.isfinite(measurement) and math.isfinite(time_s) and math.isfinite(setpoint)):
            raise InvalidArgument("PID inputs must be finite numbers")
        g = self.gains
        error = measurement - setpoint
        dt = None if self._last_time_s is None else time_s - self._last_time_s
        if dt is not None and not (0.0 < dt <= self.max_dt_s):
            dt = None  # time went backwards, stood still, or jumped: measure again
            self._derivative = 0.0
        if dt is not None and self._last_measurement is not None:
            raw = (measurement - self._last_measurement) / dt
            alpha = dt / (self.derivative_tau_s + dt)
            self._derivative += alpha * (raw - self._derivative)
        p = g.kp * error
        d = g.kd * self._derivative
        unclamped = p + g.ki * self._integral + d
        if dt is not None and g.ki > 0:
            saturating = abs(unclamped) >= self.output_limit and math.copysign(1.0, unclamped) == math.copysign(1.0, error)
            if not saturating:
                self._integral += error * dt
                limit = self.integral_limit / g.ki
                self._integral = max(-limit, min(limit, self._integral))
        out = p + g.ki * self._integral + d
        self._last_measurement = measurement
        self._last_time_s = time_s
        return max(-self.output_limit, min(self.output_limit, out))
