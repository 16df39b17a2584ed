"""The DJI/Ryze Tello backend: :class:`TelloVehicle` over the SDK's UDP text protocol and H.264 video.

Modules: :mod:`~vehicles.tello.protocol` (SI to SDK commands, reply kinds), :mod:`~vehicles.tello.state`
(state datagrams), :mod:`~vehicles.tello.link` (command and state channels on asyncio UDP),
:mod:`~vehicles.tello.video` (PyAV decoder thread), :mod:`~vehicles.tello.vehicle` (the backend).
Imported lazily by ``vehicles.urls`` for ``tello://`` URLs.
"""

from vehicles.tello.vehicle import TelloSettings, TelloVehicle, open_tello

__all__ = ["TelloSettings", "TelloVehicle", "open_tello"]
