"""The Tello's two text channels on asyncio UDP: commands with paired replies (8889) and state (8890).

:class:`CommandLink` keeps one command in flight.  The SDK's replies carry no id, so pairing is by order
and plausibility: replies that arrive while nothing waits are stale (a late answer or a duplicate) and are
drained before the next command is sent; a reply that comes sooner than the command can have finished
(``min_delay_s``, for motions) or is of the wrong type (``accept``) is dropped as stale too.  Only replies
from the drone's address count.  ``request`` raises :class:`VehicleTimeout` when no acceptable reply
comes; repeating is the caller's choice (:mod:`vehicles.tello.vehicle` repeats only harmless commands).

:class:`StateReceiver` parses every datagram on the state port into the latest
:class:`~vehicles.tello.state.TelloState`; malformed ones are counted and skipped, never fatal.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import time
from dataclasses import dataclass
from typing import Callable

from vehicles.base import VehicleConnectionError, VehicleTimeout
from vehicles.tello.state import StateParseError, TelloState, parse_state

log = logging.getLogger(__name__)


@dataclass
class LinkStats:
    sent: int = 0
    replies: int = 0
    stale_replies: int = 0
    foreign_datagrams: int = 0
    timeouts: int = 0


class _Inbox(asyncio.DatagramProtocol):
    """Datagrams from one peer host into a callback; others counted as foreign."""

    def __init__(self, peer_host: str, on_datagram: Callable[[bytes, float], None], on_foreign: Callable[[], None]):
        self.peer_host = peer_host
        self.on_datagram = on_datagram
        self.on_foreign = on_foreign
        self.transport: asyncio.DatagramTransport | None = None
        self.error: Exception | None = None

    def connection_made(self, transport) -> None:  # type: ignore[override]
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:  # type: ignore[override]
        if addr[0] != self.peer_host:
            self.on_foreign()
            return
        self.on_datagram(data, time.monotonic())

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable and the like
        self.error = exc
        log.debug("UDP error: %s", exc)


async def _bind(local: tuple[str, int], protocol: _Inbox, what: str) -> asyncio.DatagramTransport:
    loop = asyncio.get_running_loop()
    try:
        transport, _ = await loop.create_datagram_endpoint(lambda: protocol, local_addr=local)
    except OSError as exc:
        raise VehicleConnectionError(
            f"cannot bind the Tello {what} port {local[0]}:{local[1]} ({exc}); another program (a second "
            f"client, DJITelloPy) may hold it: close it or choose other ports") from exc
    return transport


class CommandLink:
    """UDP command channel to ``(host, port)`` from ``(local_host, local_port)`` (0: an ephemeral port)."""

    def __init__(self, host: str, port: int, local_host: str = "0.0.0.0", local_port: int = 0):
        self.remote = (host, port)
        self.local = (local_host, local_port)
        self.stats = LinkStats()
        self._replies: collections.deque[tuple[float, str]] = collections.deque(maxlen=64)
        self._arrived = asyncio.Event()
        self._lock = asyncio.Lock()
        self._transport: asyncio.DatagramTransport | None = None
        self.last_sent_s = 0.0

    async def open(self) -> None:
        proto = _Inbox(self.remote[0], self._on_reply, self._on_foreign)
        self._transport = await _bind(self.local, proto, "command")

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    @property
    def is_open(self) -> bool:
        return self._transport is not None

    def _on_foreign(self) -> None:
        self.stats.foreign_datagrams += 1

    def _on_reply(self, data: bytes, t: float) -> None:
        text = data.decode("ascii", errors="replace").strip()
        self._replies.append((t, text))
        self._arrived.set()

    def send(self, text: str) -> None:
        """Send without waiting for a reply (``rc``, ``emergency``)."""
        if self._transport is None:
            raise VehicleConnectionError("the Tello command link is closed")
        self._transport.sendto(text.encode("ascii"), self.remote)
        self.stats.sent += 1
        self.last_sent_s = time.monotonic()

    def drain(self) -> int:
        """Drop replies nobody waited for; how many."""
        n = len(self._replies)
        if n:
            log.debug("dropping %d stale replies: %s", n, [r for _, r in self._replies])
        self.stats.stale_replies += n
        self._replies.clear()
        self._arrived.clear()
        return n

    @property
    def busy(self) -> bool:
        return self._lock.locked()

    async def request(self, text: str, timeout_s: float, *, accept: Callable[[str], bool] | None = None,
                      min_delay_s: float = 0.0,
                      on_wait: Callable[[float], bool] | None = None) -> str:
        """Send ``text`` and return its reply.

        ``accept(reply)`` filters replies of the wrong type (they count as stale).  ``on_wait(elapsed)`` is
        called about every 0.1 s while waiting; if it returns True the wait ends early with the reply
        ``""`` (the caller decided from the state that the command finished or was lost).
        """
        async with self._lock:
            self.drain()
            self.send(text)
            t0 = time.monotonic()
            deadline = t0 + timeout_s
            while True:
                while self._replies:
                    t, reply = self._replies.popleft()
                    if t < t0 + min_delay_s or (accept is not None and not accept(reply)):
                        log.debug("reply %r to %r dropped as stale", reply, text)
                        self.stats.stale_replies += 1
                        continue
                    self.stats.replies += 1
                    return reply
                now = time.monotonic()
                if now >= deadline:
                    self.stats.timeouts += 1
                    raise VehicleTimeout(f"the Tello did not answer {text!r} within {timeout_s:.1f} s; check "
                                         f"the Wi-Fi link and that nothing else talks to the drone")
                self._arrived.clear()
                try:
                    await asyncio.wait_for(self._arrived.wait(), min(0.1, deadline - now))
                except asyncio.TimeoutError:
                    pass
                if on_wait is not None and not self._replies and on_wait(time.monotonic() - t0):
                    return ""


class StateReceiver:
    """The newest state from the drone's state datagrams on ``local`` (``host`` filters the sender)."""

    def __init__(self, host: str, local_host: str, local_port: int):
        self.host = host
        self.local = (local_host, local_port)
        self.latest: TelloState | None = None
        self.received_s: float | None = None
        self.history: collections.deque[tuple[float, TelloState]] = collections.deque(maxlen=100)
        self.good = 0
        self.malformed = 0
        self.foreign = 0
        self._first = asyncio.Event()
        self._transport: asyncio.DatagramTransport | None = None
        self.listeners: list[Callable[[float, TelloState], None]] = []

    async def open(self) -> None:
        self._transport = await _bind(self.local, _Inbox(self.host, self._on_datagram, self._on_foreign), "state")

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def _on_foreign(self) -> None:
        self.foreign += 1

    def _on_datagram(self, data: bytes, t: float) -> None:
        try:
            state = parse_state(data)
        except StateParseError as exc:
            self.malformed += 1
            if self.malformed <= 5 or self.malformed % 1000 == 0:
                log.warning("skipping a malformed Tello state datagram (%d so far): %s", self.malformed, exc)
            return
        self.good += 1
        self.latest = state
        self.received_s = t
        self.history.append((t, state))
        self._first.set()
        for listener in self.listeners:
            listener(t, state)

    def age_s(self) -> float:
        """Seconds since the last good state (infinite before the first)."""
        return float("inf") if self.received_s is None else time.monotonic() - self.received_s

    async def wait_first(self, timeout_s: float) -> TelloState:
        try:
            await asyncio.wait_for(self._first.wait(), timeout_s)
        except asyncio.TimeoutError:
            raise VehicleTimeout(
                f"no Tello state arrived on {self.local[0]}:{self.local[1]} within {timeout_s:.0f} s; the firewall "
                f"may block UDP {self.local[1]}, or the drone sends it elsewhere") from None
        assert self.latest is not None
        return self.latest


__all__ = ["CommandLink", "LinkStats", "StateReceiver"]
