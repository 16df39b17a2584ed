"""10,000 fuzzed MAVLink frames into the backend (MAVSDK) while it flies: no crash, telemetry stays sane,
the vehicle still lands; and the same fuzz into the scripted autopilot's parser."""

from __future__ import annotations

import asyncio
import math
import random

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink import AutopilotServer
from tests.mavlink_helpers import free_udp_port
from vehicles.base import BodyVelocity
from vehicles.mavlink import MavlinkVehicle

N_FRAMES = 10_000
_SPECIAL = [math.nan, math.inf, -math.inf, 1e38, -1e38, 0.0, -0.0, 1e-45]


def _value(rng: random.Random, ftype: str):
    if ftype in ("float", "double"):
        return rng.choice(_SPECIAL) if rng.random() < 0.4 else rng.uniform(-1e4, 1e4)
    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 8)))
    bits = {"int8_t": 8, "uint8_t": 8, "int16_t": 16, "uint16_t": 16, "int32_t": 32, "uint32_t": 32,
            "int64_t": 64, "uint64_t": 64, "uint8_t_mavlink_version": 8}.get(ftype, 8)
    if ftype.startswith("u") or ftype == "uint8_t_mavlink_version":
        return rng.choice([0, 2 ** bits - 1, rng.randrange(2 ** bits)])
    return rng.choice([-(2 ** (bits - 1)), 2 ** (bits - 1) - 1, rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))])


def random_message(rng: random.Random, classes: list) -> object:
    cls = rng.choice(classes)
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        n = cls.array_lengths[cls.fieldnames.index(name)] if hasattr(cls, "array_lengths") else 0
        if ftype == "char":
            length = n or 16
            args.append(bytes(rng.randrange(32, 127) for _ in range(rng.randrange(0, length + 1))))
        elif n:
            args.append([_value(rng, ftype) for _ in range(n)])
        else:
            args.append(_value(rng, ftype))
    return cls(*args)


def fuzz_frames(n: int, seed: int = 0) -> list[bytes]:
    """Valid-CRC frames of random messages with hostile values (from the autopilot's ids and others), bit
    flips, truncations, bad lengths and plain noise."""
    rng = random.Random(seed)
    classes = [c for c in mavlink.mavlink_map.values() if c.id not in (mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL,)]
    encoders = {ids: mavlink.MAVLink(None, *ids) for ids in ((1, 1), (1, 0), (2, 1), (255, 190), (0, 0))}
    frames: list[bytes] = []
    while len(frames) < n:
        kind = rng.random()
        ids = (1, 1) if rng.random() < 0.7 else rng.choice(list(encoders))
        mav = encoders[ids]
        try:
            buf = bytearray(random_message(rng, classes).pack(mav))
        except Exception:  # a value pymavlink refuses to encode: skip it
            continue
        mav.seq = (mav.seq + 1) % 256
        if kind < 0.45:
            pass                                                    # well-formed, hostile content
        elif kind < 0.7:
            for _ in range(rng.randrange(1, 4)):                    # bit flips
                i = rng.randrange(len(buf))
                buf[i] ^= 1 << rng.randrange(8)
        elif kind < 0.82:
            buf = buf[: rng.randrange(1, len(buf))]                 # truncated
        elif kind < 0.9:
            buf[1] = rng.randrange(256)                             # wrong payload length
        else:
            buf = bytearray([0xFD] if rng.random() < 0.5 else []) + bytearray(
                rng.randrange(256) for _ in range(rng.randrange(1, 280)))  # noise
        frames.append(bytes(buf))
    return frames


def test_fuzz_frames_are_varied():
    frames = fuzz_frames(2000, seed=1)
    assert len(frames) == 2000 and len(set(frames)) > 1900
    parsed = mavlink.MAVLink(None)
    parsed.robust_parsing = True
    good = sum(1 for f in frames for m in (parsed.parse_buffer(f) or []) if m.get_type() != "BAD_DATA")
    assert 500 < good < 1500  # a real share decodes (and reaches the handlers), the rest is broken


async def test_backend_survives_10000_fuzzed_frames_in_flight():
    port = free_udp_port()
    frames = fuzz_frames(N_FRAMES, seed=7)
    async with AutopilotServer("px4", "paper-1", target=("127.0.0.1", port)) as server:
        async with MavlinkVehicle(f"udpin://127.0.0.1:{port}", connect_timeout_s=5) as v:
            await v.takeoff(1.0)
            await v.send_velocity(BodyVelocity())
            sock, peer = server.link.transport, server.link.peer  # the autopilot's own address
            for i in range(0, len(frames), 50):
                for f in frames[i:i + 50]:
                    sock.sendto(f, peer)
                await v.send_velocity(BodyVelocity())
                await asyncio.sleep(0.01)
            await asyncio.sleep(1.5)  # real heartbeats and state again
            tel = v.telemetry()
            assert all(math.isfinite(x) for x in (*tel.position_ned_m, tel.roll_rad, tel.pitch_rad, tel.yaw_rad))
            assert tel.flying and abs(-tel.position_ned_m[2] - 1.0) < 0.25
            assert tel.battery_pct is None or 0 <= tel.battery_pct <= 100
            await v.land()
            assert not v.telemetry().flying
        assert server.runner.state().collisions == 0


async def test_autopilot_parser_survives_the_same_fuzz():
    port = free_udp_port()
    async with AutopilotServer("ardupilot", "paper-1", listen=("127.0.0.1", port)) as server:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, remote_addr=("127.0.0.1", port))
        try:
            for i, f in enumerate(fuzz_frames(N_FRAMES, seed=11)):
                transport.sendto(f)
                if i % 100 == 0:
                    await asyncio.sleep(0.005)
            await asyncio.sleep(0.5)
        finally:
            transport.close()
        st = server.link.stats
        assert st.received > 1000 and st.bad_frames > 1000
        assert server.autopilot.now() > 0 and server._task is not None and not server._task.done()
