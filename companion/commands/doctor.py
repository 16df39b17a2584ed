"""``companion doctor``: is this machine ready to fly?  Dependencies, camera, vehicle link.

    companion doctor [--vehicle URL] [--camera SOURCE] [--json]

Each check says ``ok``/``warn``/``fail``, what it found and, when something is wrong, what to do.  The
camera check opens the SOURCE, reads frames for ``--seconds`` and reports size and frame rate; the link
check connects (no arming, nothing is sent that moves the vehicle), then reports the autopilot, flight
mode, armed state, battery and the telemetry rates it measured.  Exit status 0 when nothing failed.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib
import json
import platform
import struct
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any


@dataclass
class Check:
    name: str
    status: str          # ok | warn | fail
    detail: str
    fix: str = ""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", default=None, help="vehicle URL to test the link to (udpin://..., serial://..., tello)")
    p.add_argument("--camera", default=None, help="camera SOURCE to test (0, /dev/video0, rtsp://..., picamera2, sim)")
    p.add_argument("--seconds", type=float, default=3.0, help="how long to read frames and telemetry (s)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


_DEPENDENCIES = [
    # module, what needs it, required, what to do
    ("numpy", "everything", True, "pip install numpy"),
    ("cv2", "vision, OpenCV cameras", True, "pip install opencv-python-headless"),
    ("mavsdk", "MAVLink vehicles (PX4, ArduPilot)", False,
     "pip install 'narrow-passage-companion[mavlink]' (64-bit OS: mavsdk 4.x has aarch64/x86_64 wheels only)"),
    ("pymavlink", "the scripted autopilot (python -m sitl.mavlink)", False,
     "pip install 'narrow-passage-companion[mavlink]'"),
    ("av", "Tello video", False, "pip install av"),
    ("mujoco", "the SITL world and --camera sim", False, "pip install mujoco"),
    ("picamera2", "--camera picamera2 (Raspberry Pi camera)", False,
     "sudo apt install python3-picamera2 (Raspberry Pi OS, 64-bit), and a venv with --system-site-packages"),
]


def check_dependencies() -> list[Check]:
    out = []
    bits = struct.calcsize("P") * 8
    machine = platform.machine()
    plat = f"Python {platform.python_version()} on {platform.system()} {machine}, {bits}-bit"
    if sys.version_info < (3, 11):
        out.append(Check("python", "fail", plat, "use Python 3.11 or newer"))
    elif bits != 64:
        out.append(Check("python", "warn", plat, "a 32-bit OS has no mavsdk 4.x wheels: install the 64-bit "
                                                 "Raspberry Pi OS (or use mavsdk-grpc)"))
    else:
        out.append(Check("python", "ok", plat))
    for module, used_for, required, fix in _DEPENDENCIES:
        try:
            mod = importlib.import_module(module)
            version = getattr(mod, "__version__", "") or ""
            out.append(Check(f"import {module}", "ok", f"{version} ({used_for})".strip()))
        except Exception as exc:  # ImportError, or a broken native library
            out.append(Check(f"import {module}", "fail" if required else "warn",
                             f"not available for {used_for}: {exc}", fix))
    return out


class _StandingStill:
    """A stand-in vehicle for testing a camera on its own: the clock, and (for ``sim``) a pose on the floor."""

    def clock(self) -> float:
        return time.monotonic()

    def telemetry(self):
        from vehicles.base import Telemetry

        return Telemetry(time_s=time.monotonic(), position_ned_m=(0.0, 0.0, -0.9))


async def check_camera(source: str, seconds: float, config: Any = None) -> list[Check]:
    from vehicles.cameras import open_camera

    try:
        cam = open_camera(source, config=config)
        await cam.open(_StandingStill())
    except Exception as exc:
        return [Check("camera", "fail", f"{source}: {exc}", "check the SOURCE (see companion fly --help)")]
    try:
        n, t0, shape = 0, time.monotonic(), None
        async for f in cam.frames():
            n += 1
            shape = f.image.shape
            if time.monotonic() - t0 >= seconds:
                break
        fps = (n - 1) / (time.monotonic() - t0) if n > 1 else 0.0
    except Exception as exc:
        return [Check("camera", "fail", f"{source}: opened, but {exc}", "check the cable/stream; try another SOURCE")]
    finally:
        await cam.close()
    h, w = shape[:2]
    want = (getattr(getattr(config, "camera", None), "width", 480), getattr(getattr(config, "camera", None), "height", 360))
    out = [Check("camera", "ok" if fps >= 15 else "warn", f"{source}: {w} x {h} at {fps:.1f} fps",
                 "" if fps >= 15 else "below 15 fps the mission reacts late: lower the resolution or check the load")]
    if (w, h) != want:
        out.append(Check("camera size", "warn", f"{w} x {h}, the mission's camera model is {want[0]} x {want[1]}",
                         "calibrate at this size (companion calibrate) or set the capture size"))
    return out


async def check_vehicle(url: str, seconds: float, config: Any = None) -> list[Check]:
    from vehicles.urls import open_vehicle

    try:
        vehicle = open_vehicle(url, config=config)
    except Exception as exc:
        return [Check("vehicle", "fail", f"{url}: {exc}", "check the URL")]
    out = []
    try:
        t0 = time.monotonic()
        await vehicle.connect()
        out.append(Check("link", "ok", f"{vehicle.name}: connected in {time.monotonic() - t0:.1f} s"))
        await asyncio.sleep(seconds)
        tel = vehicle.telemetry()
        state = getattr(vehicle, "state", None)
        if state is not None and hasattr(state, "rates_hz"):
            rates = state.rates_hz()
            detail = f"mode {state.mode_name}, {'armed' if state.armed else 'disarmed'}, " \
                     f"{'in the air' if state.in_air else 'on the ground'}, battery " \
                     f"{'?' if tel.battery_pct is None else f'{tel.battery_pct:.0f} %'}"
            out.append(Check("autopilot", "ok", f"{getattr(vehicle, 'profile').name}: {detail}"))
            slow = [k for k in ("position_velocity_ned", "attitude_euler") if rates.get(k, 0.0) < 20.0]
            text = ", ".join(f"{k} {v:.0f} Hz" for k, v in sorted(rates.items()))
            fix = ""
            if slow or state.rates_failed:
                fix = ("ask for the streams (ArduPilot: SRx_POSITION/SRx_EXTRA1 or SET_MESSAGE_INTERVAL; PX4: "
                       "the link's MAV_x_MODE=Onboard); the link may be too slow (baud rate)")
            out.append(Check("telemetry rates", "warn" if slow or state.rates_failed else "ok",
                             text + (f"; refused: {', '.join(state.rates_failed)}" if state.rates_failed else ""), fix))
        else:
            out.append(Check("telemetry", "ok", f"battery {tel.battery_pct}, flying {tel.flying}"))
    except Exception as exc:
        out.append(Check("link", "fail", f"{url}: {exc}", "see the message; then companion doctor again"))
    finally:
        try:
            await vehicle.close()
        except Exception:
            pass
    return out


def run(args: argparse.Namespace) -> int:
    from companion.config import MissionConfig

    config = MissionConfig()
    checks = check_dependencies()

    async def io() -> list[Check]:
        found: list[Check] = []
        if args.camera:
            found += await check_camera(args.camera, args.seconds, config)
        if args.vehicle:
            found += await check_vehicle(args.vehicle, args.seconds, config)
        return found

    checks += asyncio.run(io())
    failed = any(c.status == "fail" for c in checks)
    if args.json:
        print(json.dumps({"ok": not failed, "checks": [asdict(c) for c in checks]}))
    else:
        for c in checks:
            print(f"[{c.status:>4}] {c.name}: {c.detail}")
            if c.fix:
                print(f"       -> {c.fix}")
        print("ready" if not failed else "not ready: fix the [fail] lines above")
    return 1 if failed else 0
