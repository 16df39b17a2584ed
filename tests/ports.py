"""A free loopback UDP port, for the tests that fly protocol code against real sockets (Tello, MAVLink)."""

from __future__ import annotations

import contextlib
import socket


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on ``host`` that nobody uses right now (the OS picks it; not 14540, so a test never meets
    a real SITL).  Another process may take it before the caller binds it: callers that can, retry."""
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) as s:
        s.bind((host, 0))
        return s.getsockname()[1]
