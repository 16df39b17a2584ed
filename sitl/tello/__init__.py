"""The Tello emulator: :class:`TelloEmulator` (protocol, state, motions) and its H.264 camera stream."""

from sitl.tello.emulator import AUTO_LAND_S, TelloEmulator, format_state

__all__ = ["AUTO_LAND_S", "TelloEmulator", "format_state"]
