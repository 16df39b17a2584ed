"""vehicles.base.TelemetryLog: the rows a backend keeps for Vehicle.telemetry_history."""

import math
import threading

import pytest

from companion.errors import InvalidArgument
from vehicles.base import Telemetry, TelemetryLog


def test_rows_newer_than_asked_oldest_first_within_the_horizon():
    log = TelemetryLog(horizon_s=1.0)
    for k in range(300):  # 3 s at 100 Hz
        log.add(Telemetry(time_s=0.01 * k))
    rows = log.since(-math.inf)
    assert len(rows) in (100, 101) and 1.99 - 1e-9 <= rows[0].time_s <= 2.0 + 1e-9  # the last second
    assert rows[-1].time_s == pytest.approx(2.99)
    assert [r.time_s for r in log.since(2.955)] == pytest.approx([2.96, 2.97, 2.98, 2.99])
    assert log.since(2.99) == ()
    for t in (2.5, 2.99, math.nan):  # not newer than the last: a late or a malformed row is left out
        log.add(Telemetry(time_s=t))
    assert len(log.since(-math.inf)) == len(rows)
    with pytest.raises(InvalidArgument):
        TelemetryLog(horizon_s=0.0)
    first = TelemetryLog()
    first.add(Telemetry(time_s=math.nan))  # a malformed first row does not block the ones after it
    first.add(Telemetry(time_s=0.5))
    assert [r.time_s for r in first.since(-math.inf)] == [0.5]


def test_a_receiver_thread_appends_while_the_mission_reads():
    log = TelemetryLog(horizon_s=0.5)
    done = threading.Event()

    def receive():
        for k in range(20_000):
            log.add(Telemetry(time_s=0.001 * k))
        done.set()

    th = threading.Thread(target=receive)
    th.start()
    while not done.is_set():
        times = [r.time_s for r in log.since(-math.inf)]
        assert times == sorted(times)
    th.join()
    assert log.since(-math.inf)[-1].time_s == pytest.approx(19.999)
