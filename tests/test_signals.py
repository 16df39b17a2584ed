"""The signal path (companion.signals) in process: real SIGTERM/SIGINT to this process, real SITL flights.

The subprocess flights of ``companion sim`` under random signals are in tests/test_signal_flights.py.
"""

import asyncio
import json
import logging
import os
import signal

import pytest

from companion import signals
from companion.config import MissionConfig
from companion.errors import Interrupted, PassageError
from companion.flightlog import read_log
from companion.mission import fly
from sitl.dynamics import Mode
from vehicles.sim import SimVehicle


def _kill_at_tick(n: int, sig: int):
    count = {"n": 0}

    def on_tick(row):
        count["n"] += 1
        if count["n"] == n:
            os.kill(os.getpid(), sig)

    return on_tick


def test_sigterm_holds_lands_records_and_exits_143(tmp_path):
    out = tmp_path / "f"
    state = {}

    async def main():
        async with SimVehicle("paper-1") as vehicle:
            state["vehicle"] = vehicle
            await fly(vehicle, MissionConfig(), out_dir=out, video=True,
                      on_tick=_kill_at_tick(30, signal.SIGTERM))

    with pytest.raises(Interrupted) as info:
        signals.run(main())
    assert info.value.exit_code == 143 and info.value.signal_name == "SIGTERM"
    assert isinstance(info.value, PassageError)
    vehicle = state["vehicle"]
    assert not vehicle.flying and -vehicle.true_pose().position_ned_m[2] < 0.1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reason"] == "stopped by SIGTERM" and summary["ended"] == "cancelled"
    assert summary["success"] is False and summary["signal"]["name"] == "SIGTERM"
    rows = read_log(out / "log.jsonl")
    assert [r["phase"] for r in rows[-2:]] == ["HOLD", "LAND"]
    assert all(r["action"]["safe_stop"] == "stopped by SIGTERM" for r in rows[-2:])
    ticks = [r for r in rows if "safe_stop" not in r.get("action", {})]
    assert len(ticks) >= 30
    assert 0.0 <= summary["signal"]["t_s"] - ticks[-1]["t_s"] < 0.5
    assert abs(rows[-1]["t_s"] - summary["signal"]["t_s"]) < 0.5
    # SIGTERM is back to its default once run() has returned
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


class LandingWatched(SimVehicle):
    """The SITL vehicle; the operator signals again 0.4 s into its landing."""

    again = signal.SIGINT

    async def land(self):
        if self.flying and not getattr(self, "_signalled", False):
            self._signalled = True
            await asyncio.sleep(0.4)  # past signals.DUPLICATE_S, well inside the escalation window
            os.kill(os.getpid(), self.again)
        await super().land()


class LandingWatchedUnsafe(LandingWatched):
    emergency_stop_safe = False


@pytest.mark.parametrize("cls", [LandingWatched, LandingWatchedUnsafe])
def test_second_signal_escalates_only_where_safe(cls, caplog):
    state = {}

    async def main():
        async with cls("paper-1") as vehicle:
            state["vehicle"] = vehicle
            await fly(vehicle, MissionConfig(), video=False, on_tick=_kill_at_tick(10, signal.SIGINT))

    caplog.set_level(logging.WARNING, logger="companion.signals")
    with pytest.raises(Interrupted) as info:
        signals.run(main())
    assert info.value.exit_code == 130
    vehicle = state["vehicle"]
    messages = " | ".join(r.getMessage() for r in caplog.records)
    if cls.emergency_stop_safe:
        assert "EMERGENCY STOP" in messages
        assert vehicle.world.autopilot.mode is Mode.ESTOP
    else:
        assert "not safe" in messages and "EMERGENCY" not in messages
        assert vehicle.world.autopilot.mode is not Mode.ESTOP
        assert not vehicle.flying and -vehicle.true_pose().position_ned_m[2] < 0.1  # landed normally


def test_signal_before_anything_flies_still_exits_with_the_code():
    async def main():
        os.kill(os.getpid(), signal.SIGINT)
        await asyncio.sleep(5.0)

    with pytest.raises(Interrupted) as info:
        signals.run(main())
    assert info.value.exit_code == 130
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_no_signal_returns_the_result():
    async def main():
        await asyncio.sleep(0)
        return 42

    assert signals.run(main()) == 42
    assert signals.current() is None


def test_a_signal_before_the_flight_starts_means_no_flight():
    import time

    ran = []

    async def main():
        ran.append(1)

    with signals.early_stop():
        with pytest.raises(SystemExit) as info:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(2.0)  # the handler raises here
        assert info.value.code == 143
        with pytest.raises(Interrupted) as stop:
            signals.run(main())
    assert not ran and stop.value.exit_code == 143 and "before the flight started" in str(stop.value)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # the previous handler is back


def test_sigterm_while_the_command_starts_up_exits_143_without_a_traceback(tmp_path):
    import subprocess
    import sys
    import time
    from pathlib import Path

    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    for delay_s in (0.3, 0.6, 1.0):
        proc = subprocess.Popen([sys.executable, "-m", "companion", "sim", "--no-video", "--out",
                                 str(tmp_path / f"f{delay_s}")], env=env, cwd=tmp_path,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay_s)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode in (143, -signal.SIGTERM), (delay_s, proc.returncode, err[-400:])
        assert "Traceback" not in err, err
