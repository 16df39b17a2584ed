"""Opt-in: ``companion fly`` against a real ArduCopter SITL (not run in CI; it needs a 15-minute build).

    bash /work/shared/tools/ardupilot_sitl.sh MIRROR BUILD        # or any ArduCopter SITL build
    ARDUPILOT_SITL=BUILD/ardupilot/build/sitl/bin/arducopter python -m pytest tests/test_ardupilot_sitl.py

The real autopilot flies its own dynamics and EKF; the ``sim`` camera renders the paper's box from the
poses it reports and scores them (clearance, penetrations, passed through).
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
from pathlib import Path

import pytest

from tests.mavlink_helpers import companion_fly

BINARY = os.environ.get("ARDUPILOT_SITL", "")
INSTANCE = 7  # serves MAVLink on tcp 5760 + 10 * INSTANCE

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not BINARY, reason="set ARDUPILOT_SITL to an arducopter SITL binary to run")]


def _defaults(binary: Path) -> Path:
    """Tools/autotest/default_params/copter.parm of the tree the binary was built in."""
    for parent in binary.resolve().parents:
        p = parent / "Tools" / "autotest" / "default_params" / "copter.parm"
        if p.is_file():
            return p
    pytest.fail(f"no Tools/autotest/default_params/copter.parm above {binary}")


async def test_companion_fly_passes_through_twice_on_one_real_arducopter_sitl(tmp_path):
    """Two flights on one autopilot, one after the other: the second arms from where the first left it
    (LAND or BRAKE, which ArduCopter does not arm in) and starts at its scenario's start."""
    binary = Path(BINARY)
    port = 5760 + 10 * INSTANCE
    with socket.socket() as s:
        if s.connect_ex(("127.0.0.1", port)) == 0:
            pytest.fail(f"tcp {port} is taken: stop the other SITL instance")
    ap = await asyncio.create_subprocess_exec(
        str(binary), "--model", "quad", "--home", "35.363261,149.165230,584,0", "-w", "-I", str(INSTANCE),
        "--defaults", str(_defaults(binary)), cwd=tmp_path, stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.DEVNULL)
    reports = []
    try:
        await asyncio.sleep(2.0)
        for scenario in ("paper-1", "paper-5"):
            rc, out, err = await companion_fly("--vehicle", f"tcpout://127.0.0.1:{port}", "--camera",
                                               f"sim:{scenario}", "--json", "--no-video", "--out",
                                               str(tmp_path / scenario), timeout_s=400)
            assert rc == 0, err.decode()[-2000:]
            reports.append(json.loads(out.decode().strip().splitlines()[-1]))
    finally:
        ap.terminate()
        await ap.wait()
    for report in reports:
        assert report["vehicle"].startswith("mavlink ardupilot")
        assert report["success"] and report["passed_through"] and report["collisions"] == 0, report
        assert report["min_clearance_m"] > 0.03, report
