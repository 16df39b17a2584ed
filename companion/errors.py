"""The project's error types.

Every error the project raises on purpose derives from :class:`PassageError`, so a caller can catch the
project's failures with one ``except``.  Timeouts also derive from the built-in :class:`TimeoutError`.
The messages say what went wrong and what to do about it.

This module is a leaf: it imports nothing from the project, so ``vehicles`` and ``sitl`` may use it.
"""

from __future__ import annotations


class PassageError(Exception):
    """Root of every error raised by this project."""


class InvalidArgument(PassageError, ValueError):
    """A value handed to the project (an argument, a setpoint) is of the wrong type or out of range."""


class ConfigError(InvalidArgument):
    """A configuration or scenario value is missing, unknown, of the wrong type or impossible."""


class VisionInputError(InvalidArgument):
    """An image handed to the vision code is not a usable BGR frame."""


class StateError(PassageError, RuntimeError):
    """A call made in a state that does not allow it (an action still pending, a closed world)."""


class RenderUnavailable(PassageError, RuntimeError):
    """The simulator cannot render: no headless OpenGL backend (EGL, OSMesa) could be started."""


class PassageTimeout(PassageError, TimeoutError):
    """Something the project waited for did not happen in time."""


class Interrupted(PassageError):
    """The process was asked to stop (SIGINT, SIGTERM) and has brought the vehicle down.

    ``exit_code`` is the shell's convention for a process ended by that signal: 128 + the signal number
    (130 for SIGINT, 143 for SIGTERM).
    """

    def __init__(self, signal_name: str, signal_number: int, message: str | None = None):
        self.signal_name = signal_name
        self.signal_number = signal_number
        self.exit_code = 128 + signal_number
        super().__init__(message or f"stopped by {signal_name}: the vehicle was held and landed")
