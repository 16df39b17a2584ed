"""One MAVLink 2 link over UDP for the scripted autopilot: pymavlink encoding, signing, fault injection.

The link either sends to a fixed peer (``target=(host, port)``: MAVSDK listens on ``udpin://``) or
listens (``listen=(host, port)``: MAVSDK sends from ``udpout://``) and answers the last address heard
from.  Incoming datagrams are parsed with pymavlink's robust parser; a datagram that does not decode is
counted and dropped, never raised.  With a signing key every outgoing frame is signed and unsigned or
badly signed incoming frames are rejected (counted in :attr:`MavLink.stats`).  :class:`Faults` holds one
:class:`sitl.faults.FaultSpec` per direction (the Tello emulator's faults: loss, delay, jitter, duplicates,
reordering, corruption), each applied by its own seeded :class:`sitl.faults.FaultPlan`.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.errors import InvalidArgument
from sitl.faults import FaultPlan, FaultSpec

log = logging.getLogger(__name__)

#: MAVLink 2 signing timestamps count 10 us ticks since 2015-01-01 00:00 UTC.
_SIGNING_EPOCH_S = 1420070400


@dataclass(frozen=True)
class Faults:
    """Link faults for tests: one :class:`FaultSpec` for the frames the autopilot sends, one for those it
    receives, and the seed of their random streams (``Faults.symmetric(loss=0.3)`` for both ways)."""

    outgoing: FaultSpec = FaultSpec()
    incoming: FaultSpec = FaultSpec()
    seed: int = 0

    @staticmethod
    def symmetric(seed: int = 0, **spec: float) -> "Faults":
        both = FaultSpec(**spec)
        return Faults(outgoing=both, incoming=both, seed=seed)


@dataclass
class LinkStats:
    sent: int = 0
    received: int = 0
    dropped_out: int = 0
    dropped_in: int = 0
    bad_frames: int = 0
    rejected_unsigned: int = 0


class _Writer:
    """The file pymavlink writes packed frames to: hands them to the link."""

    def __init__(self, link: "MavLink") -> None:
        self.link = link

    def write(self, buf: bytes) -> None:
        self.link._emit(bytes(buf))


class MavLink(asyncio.DatagramProtocol):
    """A UDP MAVLink endpoint with sysid/compid of an autopilot (see the module docstring)."""

    def __init__(self, on_message: Callable[[object], None], *, target: tuple[str, int] | None = None,
                 listen: tuple[str, int] | None = None, system_id: int = 1, component_id: int = 1,
                 signing_key: bytes | None = None, faults: Faults | None = None) -> None:
        if (target is None) == (listen is None):
            raise InvalidArgument("give exactly one of target=(host, port) or listen=(host, port)")
        self.on_message = on_message
        self.target = target
        self.listen = listen
        self.peer: tuple[str, int] | None = target
        self.faults = faults or Faults()
        self._out_plan = FaultPlan(self.faults.outgoing, seed=self.faults.seed)
        self._in_plan = FaultPlan(self.faults.incoming, seed=self.faults.seed + 1)
        self.stats = LinkStats()
        self.mav = mavlink.MAVLink(_Writer(self), srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self._rx = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._rx.robust_parsing = True
        if signing_key is not None:
            if len(signing_key) != 32:
                raise InvalidArgument("a MAVLink 2 signing key is 32 bytes")
            stamp = int((time.time() - _SIGNING_EPOCH_S) * 1e5)
            for m in (self.mav, self._rx):
                m.signing.secret_key = signing_key
                m.signing.timestamp = stamp
                m.signing.link_id = 0
                m.signing.allow_unsigned_callback = None
            self.mav.signing.sign_outgoing = True
        self.transport: asyncio.DatagramTransport | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self._loop = loop
        local = self.listen if self.listen is not None else ("127.0.0.1" if self.target[0].startswith("127.")
                                                             else "0.0.0.0", 0)
        await loop.create_datagram_endpoint(lambda: self, local_addr=local)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None

    @property
    def local_port(self) -> int:
        return self.transport.get_extra_info("sockname")[1] if self.transport is not None else 0

    # -- asyncio protocol -------------------------------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable while nobody listens
        log.debug("udp error: %s", exc)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.listen is not None:
            self.peer = addr
        plan = self._in_plan.plan(data)
        if not plan:
            self.stats.dropped_in += 1
        for delay_s, datagram in plan:
            if delay_s > 0 and self._loop is not None:
                self._loop.call_later(delay_s, self._parse, datagram)
            else:
                self._parse(datagram)

    def _parse(self, data: bytes) -> None:
        try:
            msgs = self._rx.parse_buffer(data) or []
        except Exception as exc:  # the robust parser should not raise; a broken datagram must not stop us
            self.stats.bad_frames += 1
            log.debug("undecodable datagram (%s)", exc)
            self._rx.buf, self._rx.buf_index = bytearray(), 0
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                if "signature" in reason.lower() or "unsigned" in reason.lower():
                    self.stats.rejected_unsigned += 1
                else:
                    self.stats.bad_frames += 1
                continue
            self.stats.received += 1
            try:
                self.on_message(msg)
            except Exception:  # a handler bug on one message must not take the link down
                log.exception("handling %s failed", msg.get_type())

    # -- sending --------------------------------------------------------------------------------------
    def send(self, msg: object) -> None:
        """Encode (and sign) ``msg`` and send it to the peer (dropped while no peer is known)."""
        self.mav.send(msg)  # -> _emit

    def _emit(self, buf: bytes) -> None:
        if self.transport is None or self.peer is None:
            return
        plan = self._out_plan.plan(buf)
        if not plan:
            self.stats.dropped_out += 1
        for delay_s, datagram in plan:
            if delay_s > 0 and self._loop is not None:
                self._loop.call_later(delay_s, self._sendto, datagram, self.peer)
            else:
                self._sendto(datagram, self.peer)

    def _sendto(self, buf: bytes, peer: tuple[str, int]) -> None:
        if self.transport is not None:
            self.transport.sendto(buf, peer)
            self.stats.sent += 1
