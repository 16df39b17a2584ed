"""Vehicle URLs: the scheme picks the backend, imported only when it is used.

    open_vehicle("sim")                        # the embedded SITL world, scenario paper-1
    open_vehicle("sim:paper-3?realtime=1")     # a scenario name or TOML path; options as a query
    open_vehicle("tello")                      # a Tello on its own Wi-Fi: 192.168.10.1, port 8889
    open_vehicle("tello://127.0.0.2:18889?state_port=18890&video_port=11112")   # e.g. the emulator

:data:`SCHEMES` is the table of schemes: each maps to ``"module:function"``, a factory called as
``factory(url, camera=..., config=..., **options)`` that returns an unconnected :class:`Vehicle`.  A
backend adds its schemes with :func:`register_scheme` (or one line in the table); the MAVLink backend
adds ``udpin``, ``udpout``, ``tcpout`` and ``serial``.  Query parameters (``?key=value&...``) are passed
to the factory as keyword options next to the caller's ``**options`` (which win), values as strings.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Callable
from urllib.parse import parse_qsl

from companion.errors import ConfigError
from vehicles.base import Vehicle


@dataclass(frozen=True)
class Scheme:
    """One URL scheme: the factory (``module:function``, imported lazily) and a line of help."""

    factory: str
    usage: str


#: Scheme name -> backend factory.  Extend with :func:`register_scheme`.
SCHEMES: dict[str, Scheme] = {
    "sim": Scheme("vehicles.urls:open_sim",
                  "sim[:SCENARIO][?realtime=1]  the embedded SITL world (SCENARIO: a name or a TOML file)"),
    "tello": Scheme("vehicles.tello.vehicle:open_tello",
                    "tello[://HOST[:PORT]][?state_port=P&video_port=P&local_host=H]  a DJI/Ryze Tello "
                    "(default 192.168.10.1:8889)"),
    # MAVLink (PX4, ArduPilot) through MAVSDK: the URL is MAVSDK's; --camera SOURCE gives the frames
    "udpin": Scheme("vehicles.mavlink:open_udpin", "udpin://0.0.0.0:PORT  MAVLink over UDP, listening "
                    "(PX4 SITL sends to 14540)"),
    "udpout": Scheme("vehicles.mavlink:open_udpout", "udpout://HOST:PORT  MAVLink over UDP to HOST "
                     "(e.g. mavlink-router's server endpoint)"),
    "tcpout": Scheme("vehicles.mavlink:open_tcpout", "tcpout://HOST:PORT  MAVLink over TCP "
                     "(e.g. ArduPilot SITL on 5760)"),
    "serial": Scheme("vehicles.mavlink:open_serial", "serial:///dev/serial0:921600  MAVLink on a serial port "
                     "(the flight controller's TELEM2)"),
}


def register_scheme(name: str, factory: str, usage: str) -> None:
    """Add (or replace) a scheme: ``factory`` is ``"module:function"``."""
    if not name.isidentifier() or ":" not in factory:
        raise ConfigError(f"bad scheme registration {name!r} -> {factory!r}")
    SCHEMES[name.lower()] = Scheme(factory, usage)


def split_url(url: str) -> tuple[str, str, dict[str, str]]:
    """``"tello://h:1?a=b"`` -> ``("tello", "h:1", {"a": "b"})``; ``"sim:paper-2"`` -> ``("sim", "paper-2", {})``.

    The rest keeps everything after ``scheme:`` (and after ``//`` if present) up to the query.
    """
    if not isinstance(url, str) or not url.strip():
        raise ConfigError(f"a vehicle URL must be a non-empty string, got {url!r}; known: {known_schemes()}")
    text, _, qs = url.strip().partition("?")
    scheme, sep, rest = text.partition(":")
    if not sep:
        rest = ""
    if rest.startswith("//"):
        rest = rest[2:]
    query: dict[str, str] = {}
    if qs:
        try:
            query = dict(parse_qsl(qs, keep_blank_values=True, strict_parsing=True))
        except ValueError as exc:
            raise ConfigError(f"vehicle URL {url!r}: bad query {qs!r} ({exc}); write ?key=value&key=value") from None
    return scheme.lower(), rest, query


def known_schemes() -> str:
    return ", ".join(f"{name}:" for name in SCHEMES)


def resolve_factory(scheme: str) -> Callable[..., Vehicle]:
    entry = SCHEMES.get(scheme)
    if entry is None:
        lines = "\n  ".join(s.usage for s in SCHEMES.values())
        raise ConfigError(f"unknown vehicle URL scheme {scheme!r}; known schemes: {known_schemes()}\n  {lines}")
    module_name, _, func = entry.factory.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"the {scheme!r} backend cannot be loaded ({exc}); install its dependencies "
                          f"(see the README)") from exc
    return getattr(module, func)


def open_vehicle(url: str, *, camera: str | None = None, config: Any = None, **options: Any) -> Vehicle:
    """An unconnected :class:`Vehicle` for ``url`` (use ``async with``).

    ``camera`` is a camera SOURCE for backends whose autopilot has no camera of its own (MAVLink);
    ``config`` is the :class:`companion.config.MissionConfig` the backend may read (camera model,
    setpoint timeout).  Unknown schemes and bad URLs raise :class:`ConfigError` naming the known schemes.
    """
    scheme, rest, query = split_url(url)
    factory = resolve_factory(scheme)
    merged: dict[str, Any] = {**query, **options}
    return factory(rest, camera=camera, config=config, **merged)


def parse_bool(name: str, value: Any) -> bool:
    """A URL option as a bool: ``1/0``, ``true/false``, ``yes/no``, ``on/off`` (or a real bool)."""
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise ConfigError(f"option {name}={value!r} must be 1/0, true/false, yes/no or on/off")


def parse_number(name: str, value: Any, kind: type = float, lo: float | None = None,
                 hi: float | None = None) -> Any:
    """A URL option as a number in ``[lo, hi]``; a clear :class:`ConfigError` otherwise."""
    try:
        x = kind(value)
    except (TypeError, ValueError):
        raise ConfigError(f"option {name}={value!r} must be a {kind.__name__}") from None
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise ConfigError(f"option {name}={value!r} must be in [{lo}, {hi}]")
    return x


def open_sim(rest: str, *, camera: str | None = None, config: Any = None, realtime: Any = False,
             **options: Any) -> Vehicle:
    """``sim[:SCENARIO]``: a :class:`vehicles.sim.SimVehicle` (scenario ``paper-1`` by default)."""
    if camera is not None:
        raise ConfigError(f"the sim vehicle renders its own camera; --camera {camera!r} is for vehicles "
                          f"without one (MAVLink)")
    from vehicles.sim import SimVehicle

    kwargs: dict[str, Any] = {"realtime": parse_bool("realtime", realtime)}
    if options:
        raise ConfigError(f"unknown option(s) for sim: {', '.join(sorted(options))}; known: realtime")
    return SimVehicle(rest or "paper-1", **kwargs)


__all__ = ["SCHEMES", "Scheme", "open_sim", "open_vehicle", "parse_bool", "parse_number", "register_scheme", "split_url"]
