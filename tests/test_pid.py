"""PID: explicit time, anti-windup, derivative on the measurement with a filter, output limits."""

import pytest

from companion.config import PidGains
from companion.control.pid import Pid


def test_proportional_and_limits():
    pid = Pid(PidGains(kp=0.68), output_limit=0.4)
    assert pid.update(0.1, 0.0) == pytest.approx(0.068)
    assert pid.update(2.0, 0.1) == pytest.approx(0.4)
    assert pid.update(-2.0, 0.2) == pytest.approx(-0.4)


def test_integral_accumulates_with_dt_and_is_clamped():
    pid = Pid(PidGains(kp=0.0, ki=1.0), output_limit=1.0, integral_limit=0.2)
    assert pid.update(0.1, 0.0) == 0.0  # first call only measures
    assert pid.update(0.1, 0.5) == pytest.approx(0.05)
    assert pid.update(0.1, 1.0) == pytest.approx(0.10)
    for k in range(3, 40):
        out = pid.update(0.1, 0.5 * k)
    assert out == pytest.approx(0.2)  # ki * integral never exceeds integral_limit
    pid.reset()
    assert pid.integral == 0.0


def test_no_windup_while_saturated():
    pid = Pid(PidGains(kp=1.0, ki=1.0), output_limit=0.3, integral_limit=10.0)
    pid.update(5.0, 0.0)
    for k in range(1, 50):
        pid.update(5.0, 0.1 * k)  # kp * e alone saturates: the integral must not grow
    assert pid.integral == 0.0
    # Once back in range the output reacts at once instead of unwinding a huge integral.
    assert pid.update(0.1, 5.0) == pytest.approx(0.1 + 0.1 * 0.1)


def test_derivative_on_measurement_filtered():
    pid = Pid(PidGains(kp=0.0, kd=1.0), output_limit=10.0, derivative_tau_s=0.0)
    pid.update(0.0, 0.0)
    assert pid.update(0.1, 0.1) == pytest.approx(1.0)  # d(measurement)/dt = 1 per s
    # A setpoint change alone gives no derivative kick.
    pid2 = Pid(PidGains(kp=0.0, kd=1.0), output_limit=10.0, derivative_tau_s=0.0)
    pid2.update(0.0, 0.0, setpoint=0.0)
    assert pid2.update(0.0, 0.1, setpoint=0.5) == pytest.approx(0.0)
    # With a filter the step is smoothed: alpha = dt / (tau + dt) = 0.5.
    pid3 = Pid(PidGains(kp=0.0, kd=1.0), output_limit=10.0, derivative_tau_s=0.1)
    pid3.update(0.0, 0.0)
    assert pid3.update(0.1, 0.1) == pytest.approx(0.5)


def test_time_gaps_and_bad_input():
    pid = Pid(PidGains(kp=0.0, ki=1.0, kd=1.0), output_limit=10.0, derivative_tau_s=0.0)
    pid.update(0.0, 0.0)
    assert pid.update(1.0, 5.0) == 0.0  # a 5 s gap (> max_dt_s) is not integrated or differentiated
    assert pid.update(1.0, 4.0) == 0.0  # time going backwards neither
    with pytest.raises(ValueError):
        pid.update(float("nan"), 6.0)
    with pytest.raises(ValueError):
        Pid(PidGains(kp=1.0), output_limit=0.0)
