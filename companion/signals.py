"""The one signal path for every command that flies: SIGINT and SIGTERM hold and land, then exit.

    from companion import signals

    summary = signals.run(fly_something())        # instead of asyncio.run(fly_something())

* The first SIGINT (Ctrl-C) or SIGTERM (``systemctl stop``, ``kill``) cancels the main task with the reason
  ``"stopped by SIGTERM"``.  :func:`companion.mission.fly` catches the cancellation, holds, lands, writes
  the flight record (the reason in ``summary.json``) and re-raises; :func:`run` then raises
  :class:`~companion.errors.Interrupted`, whose ``exit_code`` is the shell's convention (130, 143).
* Another signal within :data:`ESCALATE_WINDOW_S` of the one before escalates: a vehicle whose backend says
  :attr:`vehicles.base.Vehicle.emergency_stop_safe` gets :meth:`~vehicles.base.Vehicle.emergency_stop`
  (motors cut); any other keeps landing, and the log says which it was.
* A later signal outside the window only says that the landing is under way and how to escalate.
* Before :func:`run` takes over (imports, building a simulated world), :func:`early_stop` (the command line
  installs it first thing) remembers a signal and ends the command at once: SIGINT as KeyboardInterrupt,
  SIGTERM as ``SystemExit(143)``; should a library swallow that exception, :func:`run` still refuses to
  start what would fly.

:func:`flying` is how a flight makes its vehicle known to the guard of the current :func:`run` (a context
variable, so it needs no plumbing through the commands); ``fly()`` does it, so every command that flies
through ``fly()`` gets this path.  Outside :func:`run` it does nothing and the caller's own cancellation
still lands the vehicle.
"""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import logging
import multiprocessing
import os
import signal
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Coroutine, Iterator, TypeVar

from companion.errors import Interrupted

if TYPE_CHECKING:  # pragma: no cover
    from vehicles.base import Vehicle

log = logging.getLogger(__name__)

T = TypeVar("T")

#: Signals that stop a flight.
SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
#: A second signal this soon (seconds) after the one before escalates.
ESCALATE_WINDOW_S = 3.0
#: A repeat sooner than this (seconds) is the same signal delivered twice (to the process group and
#: forwarded by a sweep's parent), not an operator asking twice.
DUPLICATE_S = 0.25


@dataclass(frozen=True)
class StopRequest:
    """The signal that stopped the flight: its name, when it arrived (UTC seconds) and the vehicle clock."""

    signal_name: str
    signal_number: int
    received_utc_s: float
    vehicle_time_s: float | None

    def to_json(self) -> dict[str, Any]:
        return {"name": self.signal_name, "received_utc_s": round(self.received_utc_s, 3),
                "vehicle_time_s": None if self.vehicle_time_s is None else round(self.vehicle_time_s, 4)}


class SignalGuard:
    """Signal handling for one :func:`run`: cancels the main task, then escalates on a quick repeat."""

    def __init__(self, window_s: float = ESCALATE_WINDOW_S, forward: bool = False):
        self.window_s = float(window_s)
        self.forward = forward
        self.vehicles: list[Vehicle] = []
        self.request: StopRequest | None = None
        self.escalated = False
        self._task: asyncio.Task | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._last_mono: float | None = None
        self._installed: list[signal.Signals] = []
        self._fallback: dict[signal.Signals, Any] = {}
        self._escalations: set[asyncio.Task] = set()

    # -- installation -------------------------------------------------------------------------------
    def install(self, loop: asyncio.AbstractEventLoop, task: asyncio.Task) -> None:
        self._loop, self._task = loop, task
        if threading.current_thread() is not threading.main_thread():
            log.debug("not in the main thread: signals are left to the caller")
            return
        for sig in SIGNALS:
            try:
                loop.add_signal_handler(sig, self._on_signal, sig)
                self._installed.append(sig)
            except NotImplementedError:  # pragma: no cover - event loops without add_signal_handler
                self._fallback[sig] = signal.signal(
                    sig, lambda n, _f: loop.call_soon_threadsafe(self._on_signal, signal.Signals(n)))

    def uninstall(self) -> None:
        if self._loop is not None:
            for sig in self._installed:
                self._loop.remove_signal_handler(sig)
        for sig, old in self._fallback.items():  # pragma: no cover - see install
            signal.signal(sig, old)
        self._installed.clear()
        self._fallback.clear()

    # -- what a signal does ------------------------------------------------------------------------------
    def _on_signal(self, sig: signal.Signals) -> None:
        now = time.monotonic()
        since = None if self._last_mono is None else now - self._last_mono
        if since is not None and since < DUPLICATE_S:
            log.debug("%s again after %.3f s: taken as the same signal", sig.name, since)
            return
        quick = since is not None and since <= self.window_s
        self._last_mono = now
        if self.forward:
            forward_to_children(sig)
        if self.request is None:
            clock = None
            for v in self.vehicles:
                with contextlib.suppress(Exception):
                    clock = v.clock()
                    break
            self.request = StopRequest(sig.name, int(sig), time.time(), clock)
            if self.vehicles:
                log.warning("%s received: holding and landing (send it again within %.0f s to escalate)",
                            sig.name, self.window_s)
            else:
                log.warning("%s received: stopping", sig.name)
            if self._task is not None and not self._task.done():
                self._task.cancel(f"stopped by {sig.name}")
        elif quick:
            task = asyncio.ensure_future(self._escalate(sig))
            self._escalations.add(task)
            task.add_done_callback(self._escalations.discard)
        else:
            log.warning("%s received: already stopping after %s; send it twice within %.0f s to escalate",
                        sig.name, self.request.signal_name, self.window_s)

    async def _escalate(self, sig: signal.Signals) -> None:
        self.escalated = True
        if not self.vehicles:
            log.warning("second %s: nothing is flying; stopping", sig.name)
        for v in list(self.vehicles):
            if getattr(v, "emergency_stop_safe", False):
                log.critical("second %s within %.0f s: EMERGENCY STOP on %s (motors cut)", sig.name,
                             self.window_s, v.name)
                try:
                    await v.emergency_stop()
                except Exception as exc:
                    log.critical("emergency stop on %s failed: %s", v.name, exc)
            else:
                log.critical("second %s within %.0f s: an emergency stop is not safe on %s (it would fall); "
                             "the landing goes on. SIGKILL leaves the vehicle to its own failsafe",
                             sig.name, self.window_s, v.name)

    async def settle(self, timeout_s: float = 5.0) -> None:
        """Wait (bounded) for escalations still under way."""
        if self._escalations:
            await asyncio.wait(set(self._escalations), timeout=timeout_s)


#: A signal that arrived under :func:`early_stop`, before :func:`run` took over.
_early: StopRequest | None = None


@contextlib.contextmanager
def early_stop() -> Iterator[None]:
    """While the block runs, SIGINT/SIGTERM are remembered and end the command (see the module docstring);
    the previous handlers come back afterwards."""
    global _early
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(number: int, _frame: Any) -> None:
        global _early
        sig = signal.Signals(number)
        _early = StopRequest(sig.name, number, time.time(), None)
        if sig is signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + number)

    previous = {sig: signal.signal(sig, handler) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        _early = None


_current: contextvars.ContextVar[SignalGuard | None] = contextvars.ContextVar("companion_signal_guard",
                                                                              default=None)


def current() -> SignalGuard | None:
    """The guard of the :func:`run` this code runs under, or None."""
    return _current.get()


def stop_request() -> StopRequest | None:
    """The signal that stopped the current :func:`run`, or None."""
    guard = _current.get()
    return guard.request if guard is not None else None


@contextlib.contextmanager
def flying(vehicle: "Vehicle") -> Iterator[None]:
    """Make ``vehicle`` known to the current guard (for escalation) while the block runs."""
    guard = _current.get()
    if guard is None:
        yield
        return
    guard.vehicles.append(vehicle)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            guard.vehicles.remove(vehicle)


def forward_to_children(sig: signal.Signals) -> None:
    """Pass the signal on to this process's worker processes (a sweep's flights), so each lands its own."""
    for child in multiprocessing.active_children():
        with contextlib.suppress(OSError):
            if child.pid is not None:
                os.kill(child.pid, sig)


async def _guarded(main: Coroutine[Any, Any, T], window_s: float, forward: bool) -> T:
    if _early is not None:  # a signal came before anything could fly: fly nothing
        main.close()
        raise Interrupted(_early.signal_name, _early.signal_number,
                          f"stopped by {_early.signal_name} before the flight started")
    guard = SignalGuard(window_s, forward)
    token = _current.set(guard)
    try:
        task = asyncio.ensure_future(main)  # copies the context: the task sees the guard
        guard.install(asyncio.get_running_loop(), task)
        try:
            result = await task
        except asyncio.CancelledError:
            if guard.request is None:
                raise
            result = None
        except Interrupted:
            raise
        finally:
            guard.uninstall()
            await guard.settle()
        if guard.request is not None:
            r = guard.request
            raise Interrupted(r.signal_name, r.signal_number)
        return result  # type: ignore[return-value]
    finally:
        _current.reset(token)


def run(main: Coroutine[Any, Any, T], *, window_s: float = ESCALATE_WINDOW_S,
        forward_to_workers: bool = False) -> T:
    """``asyncio.run(main)`` with the signal path of this module.

    Returns what ``main`` returns; raises :class:`~companion.errors.Interrupted` once ``main`` has finished
    after a SIGINT or SIGTERM (the vehicle is then down: ``fly()`` lands it before it lets go).
    ``forward_to_workers``: pass each signal on to this process's multiprocessing children (a sweep whose
    workers fly under their own :func:`run`), so that ``kill PARENT`` lands every flight.
    """
    return asyncio.run(_guarded(main, window_s, forward_to_workers))


__all__ = ["DUPLICATE_S", "ESCALATE_WINDOW_S", "SIGNALS", "SignalGuard", "StopRequest", "current", "early_stop",
           "flying",
           "forward_to_children", "run", "stop_request"]
